"""One simulated vehicle: plant, actuators, faults, disturbance and sensors — no sockets, no clock.

`World.step` advances one control period with the actuator commands held (zero-order
hold), in RK4 sub-steps (4 per 2 ms = 2 kHz by default).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from autopilot.control.model import euler_to_quat, quat_to_euler, quat_to_rotation
from autopilot.control.profiles import Airframe

from .disturbances import Disturbance
from .dynamics import DERIVATIVES, GRAVITY_M_S2, PLANTS, PlantParams, plant_wrench
from .faults import FaultSet
from .integrate import rk4_step
from .sensors import Imu, SensorNoise, SensorReading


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

    def __post_init__(self):
        if self.plant not in PLANTS:
            raise ValueError(f"unknown plant '{self.plant}' (choose from {', '.join(PLANTS)})")
        if self.dt_s <= 0 or self.substeps < 1:
            raise ValueError("dt_s must be positive and substeps at least 1")


class World:
    def __init__(self, airframe: Airframe, config: WorldConfig | None = None,
                 disturbance: Disturbance | None = None, faults: FaultSet | None = None):
        self.airframe = airframe
        self.config = config or WorldConfig()
        self.params = PlantParams.from_airframe(airframe, self.config.inertia_scale)
        self.disturbance = disturbance or Disturbance()
        self.faults = faults or FaultSet()
        self.imu = Imu(self.config.noise, self.config.seed)
        self._deriv = DERIVATIVES[self.config.plant]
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
        wrench, actuators = None, None
        for k in range(cfg.substeps):
            t = self.t_s + k * h
            self._actuate(forces_cmd_n, tilt_cmd_rad, h, t)
            now = (self.motor_force_n[0], self.motor_force_n[1], self.motor_force_n[2], self.servo_rad)
            if now != actuators:  # ideal actuators hold still within a period: one wrench serves all
                wrench, actuators = plant_wrench(cfg.plant, self.motor_force_n, self.servo_rad, self.params), now
            self.state = rk4_step(self._deriv, self.state, h, wrench, self.rho, self.params)
            if cfg.plant == "free":
                self._ground_and_normalise()
        self.steps += 1
        self.t_s = self.steps * cfg.dt_s

    def _ground_and_normalise(self) -> None:
        s = self.state
        norm = math.sqrt(s[6] ** 2 + s[7] ** 2 + s[8] ** 2 + s[9] ** 2)
        for i in range(6, 10):
            s[i] /= norm
        if s[2] >= 0.0:  # NED down: the ground is at pd = 0 and the vehicle cannot go through it
            s[2] = 0.0
            if s[5] > 0.0:
                s[3] = s[4] = s[5] = 0.0
                s[10] = s[11] = s[12] = 0.0

    def specific_force_ned(self):
        """What an accelerometer measures, in NED: a − g (stationary: (0, 0, −g))."""
        if self.config.plant != "free":
            return (0.0, 0.0, -GRAVITY_M_S2)
        wrench = plant_wrench("free", self.motor_force_n, self.servo_rad, self.params)
        d = DERIVATIVES["free"](self.state, wrench, (0.0, 0.0, 0.0), self.params)
        on_ground = self.state[2] >= 0.0 and d[5] >= 0.0
        if on_ground:
            return (0.0, 0.0, -GRAVITY_M_S2)
        return (d[3], d[4], d[5] - GRAVITY_M_S2)

    def read_sensors(self) -> SensorReading:
        return self.imu.read(int(round(self.t_s * 1e6)), quat_to_rotation(self.quaternion()), self.omega(),
                             self.specific_force_ned())
