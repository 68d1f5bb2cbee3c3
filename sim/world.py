"""One simulated vehicle: plant, actuators, faults, disturbance, wind, battery and sensors — no
sockets, no clock.

`World.step` advances one control period with the actuator commands held (zero-order
hold), in RK4 sub-steps (4 per 2 ms = 2 kHz by default). The free plant stands on flat ground
at pd = 0 about a geodetic home point.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from autopilot.control.model import euler_to_quat, quat_to_euler, quat_to_rotation
from autopilot.control.profiles import Airframe
from autopilot.geo import DEFAULT_HOME, GeoPoint

from .battery import BatteryModel, rotor_power_w
from .disturbances import Disturbance
from .dynamics import DERIVATIVES, GRAVITY_M_S2, PLANTS, PlantParams, plant_wrench
from .faults import FaultSet, check_servo_angle
from .integrate import rk4_step
from .sensors import BARO_RATE_HZ, GPS_RATE_HZ, Baro, BaroReading, Gps, GpsReading, Imu, SensorNoise, SensorReading
from .wind import Wind, WindSpec

AIRBORNE_M = 0.05  # above this height a return to the ground counts as a touchdown


@dataclass
class WorldConfig:
    plant: str = "ideal"
    dt_s: float = 0.002
    substeps: int = 4
    inertia_scale: tuple[float, float, float] = (1.0, 1.0, 1.0)
    initial_eta_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    noise: SensorNoise = field(default_factory=SensorNoise)
    seed: int = 0
    stuck_angle_deg: float | None = None  # SIM_SRV_STK_DEG; None = stick where it is
    home: GeoPoint = field(default_factory=lambda: GeoPoint(*DEFAULT_HOME))  # where pn = pe = pd = 0 is
    wind: WindSpec = field(default_factory=WindSpec)
    hard_landing_m_s: float = 1.5  # touchdowns faster than this are reported as hard landings

    def __post_init__(self):
        if self.plant not in PLANTS:
            raise ValueError(f"unknown plant '{self.plant}' (choose from {', '.join(PLANTS)})")
        if self.dt_s <= 0 or self.substeps < 1:
            raise ValueError("dt_s must be positive and substeps at least 1")
        if not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {self.seed!r}")


class World:
    def __init__(self, airframe: Airframe, config: WorldConfig | None = None,
                 disturbance: Disturbance | None = None, faults: FaultSet | None = None):
        self.airframe = airframe
        self.config = config or WorldConfig()
        self.params = PlantParams.from_airframe(airframe, self.config.inertia_scale)
        self.disturbance = disturbance or Disturbance()
        self.faults = faults or FaultSet()
        for fault in self.faults.faults:
            fault.check_servo_range(airframe.tilt_max_deg)
        if self.config.stuck_angle_deg is not None:
            check_servo_angle(self.config.stuck_angle_deg, airframe.tilt_max_deg, "--stuck-angle / SIM_SRV_STK_DEG")
        if self.config.plant == "free" and len(self.params.rotors) != 3:
            raise ValueError(f"the free plant needs the airframe's [[rotors]] table ({airframe.name} has none)")
        cfg = self.config
        self.imu = Imu(cfg.noise, cfg.seed)
        self.baro = Baro(cfg.noise, cfg.seed)
        self.gps = Gps(cfg.noise, cfg.home, cfg.seed)
        self.wind = Wind(cfg.wind, cfg.seed)
        self._baro_every = max(1, round(1.0 / (BARO_RATE_HZ * cfg.dt_s)))
        self._gps_every = max(1, round(1.0 / (GPS_RATE_HZ * cfg.dt_s)))
        self._deriv = DERIVATIVES[cfg.plant]
        self.reset()

    def reset(self) -> None:
        eta = tuple(math.radians(a) for a in self.config.initial_eta_deg)
        if self.config.plant == "free":
            self.state = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, *euler_to_quat(eta), 0.0, 0.0, 0.0]
        else:
            self.state = [*eta, 0.0, 0.0, 0.0]
        self.t_s = 0.0
        self.steps = 0
        self.motor_force_n = [0.0, 0.0, 0.0]
        self.servo_rad = 0.0
        self.rho = (0.0, 0.0, 0.0)
        self.last_touchdown_speed_m_s: float | None = None
        self._touchdown_unreported = False
        self._airborne = False
        self._baro_last: BaroReading | None = None
        self._baro_step = -1
        af = self.airframe
        self.battery = BatteryModel(af.battery) if af.battery is not None and af.rotors else None
        self.gps.record(self.position_ned(), self.velocity_ned())

    # --- state accessors -------------------------------------------------------------
    def eta(self) -> tuple[float, float, float]:
        if self.config.plant == "free":
            return quat_to_euler(self.state[6:10])
        return self.state[0], self.state[1], self.state[2]

    def omega(self) -> tuple[float, float, float]:
        s = self.state[10:13] if self.config.plant == "free" else self.state[3:6]
        return s[0], s[1], s[2]

    def quaternion(self):
        if self.config.plant == "free":
            return tuple(self.state[6:10])
        return euler_to_quat(self.eta())

    def position_ned(self):
        return tuple(self.state[0:3]) if self.config.plant == "free" else (0.0, 0.0, 0.0)

    def velocity_ned(self):
        return tuple(self.state[3:6]) if self.config.plant == "free" else (0.0, 0.0, 0.0)

    # --- stepping ---------------------------------------------------------------------
    def _actuate(self, forces_cmd_n, tilt_cmd_rad, dt_s: float, t_s: float) -> None:
        af, ideal = self.airframe, self.config.plant == "ideal"
        f_max, tilt_max = af.f_max_n, math.radians(af.tilt_max_deg)
        for i in range(3):
            lo = -f_max if ideal else 0.0
            target = min(max(forces_cmd_n[i], lo), f_max) * self.faults.motor_factor(i, t_s)
            if ideal or af.motor_tau_s <= 0.0:
                self.motor_force_n[i] = target
            else:
                self.motor_force_n[i] += (target - self.motor_force_n[i]) * (1.0 - math.exp(-dt_s / af.motor_tau_s))
        held = self.faults.servo_angle(t_s, self.servo_rad)
        if held is not None:
            self.servo_rad = held
            return
        target = min(max(tilt_cmd_rad, -tilt_max), tilt_max)
        if ideal:
            self.servo_rad = target
        else:
            max_step = math.radians(af.tilt_rate_deg_s) * dt_s
            self.servo_rad += min(max(target - self.servo_rad, -max_step), max_step)

    def step(self, forces_cmd_n, tilt_cmd_rad: float) -> None:
        """Advance one control period with these commands (N, rad)."""
        cfg = self.config
        h = cfg.dt_s / cfg.substeps
        self.rho = self.disturbance.advance(self.t_s, cfg.dt_s)
        free = cfg.plant == "free"
        wind = (self.wind.advance(cfg.dt_s),) if free else ()
        inputs, actuators = None, None
        for k in range(cfg.substeps):
            t = self.t_s + k * h
            self._actuate(forces_cmd_n, tilt_cmd_rad, h, t)
            now = (self.motor_force_n[0], self.motor_force_n[1], self.motor_force_n[2], self.servo_rad)
            if now != actuators:  # ideal actuators hold still within a period: one wrench serves all
                inputs = plant_wrench(cfg.plant, self.motor_force_n, self.servo_rad, self.params) + wind
                actuators = now
            before = self.state
            self.state = rk4_step(self._deriv, before, h, inputs, self.rho, self.params)
            if free:
                self._ground_and_normalise(before, h)
        if self.battery is not None:
            rho_air = self.airframe.aero.air_density_kg_m3
            power = sum(rotor_power_w(f, r.disk_area_m2, rho_air)
                        for f, r in zip(self.motor_force_n, self.airframe.rotors))
            self.battery.step(cfg.dt_s, power)
        self.steps += 1
        self.t_s = self.steps * cfg.dt_s
        self.gps.record(self.position_ned(), self.velocity_ned())

    def _ground_and_normalise(self, before, h: float) -> None:
        s = self.state
        norm = math.sqrt(s[6] ** 2 + s[7] ** 2 + s[8] ** 2 + s[9] ** 2)
        for i in range(6, 10):
            s[i] /= norm
        if s[2] < -AIRBORNE_M:
            self._airborne = True
        if s[2] >= 0.0:  # NED down: the ground is at pd = 0 and the vehicle cannot go through it
            if s[5] > 0.0:  # resting or landing: the ground stops the body and holds its place and attitude
                if self._airborne:  # back-extrapolate the sub-step's overshoot to the speed at pd = 0
                    accel = (s[5] - before[5]) / h
                    self.last_touchdown_speed_m_s = math.sqrt(max(0.0, s[5] * s[5] - 2.0 * accel * s[2]))
                    self._touchdown_unreported = True
                    self._airborne = False
                s[0], s[1], s[3], s[4], s[5] = before[0], before[1], 0.0, 0.0, 0.0
                s[6], s[7], s[8], s[9] = before[6], before[7], before[8], before[9]
                s[10] = s[11] = s[12] = 0.0
            s[2] = 0.0

    def take_touchdown(self) -> float | None:
        """The vertical speed of a touchdown not yet reported (once per touchdown), else None."""
        if not self._touchdown_unreported:
            return None
        self._touchdown_unreported = False
        return self.last_touchdown_speed_m_s

    @property
    def hard_landing(self) -> bool:
        v = self.last_touchdown_speed_m_s
        return v is not None and v > self.config.hard_landing_m_s

    def specific_force_ned(self):
        """What an accelerometer measures, in NED: a − g (stationary: (0, 0, −g))."""
        if self.config.plant != "free":
            return (0.0, 0.0, -GRAVITY_M_S2)
        inputs = plant_wrench("free", self.motor_force_n, self.servo_rad, self.params) + (self.wind.velocity_ned_m_s,)
        d = DERIVATIVES["free"](self.state, inputs, (0.0, 0.0, 0.0), self.params)
        on_ground = self.state[2] >= 0.0 and d[5] >= 0.0
        if on_ground:
            return (0.0, 0.0, -GRAVITY_M_S2)
        return (d[3], d[4], d[5] - GRAVITY_M_S2)

    def read_sensors(self) -> SensorReading:
        return self.imu.read(int(round(self.t_s * 1e6)), quat_to_rotation(self.quaternion()), self.omega(),
                             self.specific_force_ned())

    def altitude_amsl_m(self) -> float:
        return self.config.home.alt_m - self.position_ned()[2]

    def read_baro(self) -> tuple[BaroReading, bool]:
        """The barometer sample and whether it is new this period: sampled at BARO_RATE_HZ, held between."""
        due = self.steps % self._baro_every == 0 and self._baro_step != self.steps
        if due or self._baro_last is None:
            self._baro_last, self._baro_step = self.baro.read(self.altitude_amsl_m()), self.steps
            return self._baro_last, True
        return self._baro_last, False

    def gps_due(self) -> bool:
        """Whether this period carries a GPS fix (GPS_RATE_HZ: every 50th 2 ms period)."""
        return self.steps % self._gps_every == 0

    def read_gps(self) -> GpsReading:
        """The fix of this period: delayed, noisy, and none while a gps_loss fault is active."""
        return self.gps.read(self._gps_every * self.config.dt_s, self.faults.gps_lost(self.t_s))
