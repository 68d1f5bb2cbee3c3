"""One simulated vehicle: plant, actuators, faults, disturbance, wind, battery and sensors — no
sockets, no clock.

`World.step` advances one control period with the actuator commands held (zero-order
hold), in RK4 sub-steps (4 per 2 ms = 2 kHz by default), all in one call of the compiled
`physics.physics_step`; faults are resolved before it, in Python. The free plant stands on flat
ground at pd = 0 about a geodetic home point.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from autopilot.control.model import euler_to_quat, quat_to_euler
from autopilot.control.profiles import Airframe
from autopilot.geo import DEFAULT_HOME, GeoPoint
from autopilot.kernel_call import DirectCall, entry_point

from . import physics
from .battery import BatteryModel
from .disturbances import Disturbance
from .dynamics import PLANTS, PlantParams, plant_code
from .faults import FaultSet, check_servo_angle
from .sensors import BARO_RATE_HZ, GPS_RATE_HZ, Baro, BaroReading, Gps, GpsReading, Imu, SensorNoise, SensorReading
from .wind import Wind, WindSpec

_physics_step = entry_point(physics.physics_step)  # once per 2 ms period: without the dispatcher's type checks
_imu_delivered = DirectCall(physics.imu_delivered)  # compiled on first use

ZERO3 = (0.0, 0.0, 0.0)
PERIODS_AHEAD_MAX = 1000  # periods `periods_ahead` gives at most (2 s)
NO_NORMALS = (np.zeros((1, 9)), 0)  # normals for a call that draws none (the IMU not read)


@dataclass
class WorldConfig:
    plant: str = "ideal"
    dt_s: float = 0.002
    substeps: int = 4
    inertia_scale: tuple[float, float, float] = (1.0, 1.0, 1.0)
    mass_scale: float = 1.0  # the vehicle's mass against the profile's (model mismatch; the controller never knows)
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
        if not (math.isfinite(self.mass_scale) and self.mass_scale > 0.0):
            raise ValueError(f"mass_scale must be a positive number, got {self.mass_scale!r}")
        if self.dt_s <= 0 or self.substeps < 1:
            raise ValueError("dt_s must be positive and substeps at least 1")
        if not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {self.seed!r}")


class World:
    def __init__(self, airframe: Airframe, config: WorldConfig | None = None,
                 disturbance: Disturbance | None = None, faults: FaultSet | None = None):
        self.airframe = airframe
        self.config = config or WorldConfig()
        self.params = PlantParams.from_airframe(airframe, self.config.inertia_scale, self.config.mass_scale)
        self.disturbance = disturbance or Disturbance()
        self._rho_zero = self.disturbance.is_zero()  # then no call per step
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
        self.gps_every = max(1, round(1.0 / (GPS_RATE_HZ * cfg.dt_s)))  # periods from one GPS fix to the next
        self._plant = plant_code(cfg.plant)
        # the period and its sub-steps, as the step reads them (`config` is not changed after the World is made)
        self._dt, self._substeps = cfg.dt_s, cfg.substeps
        self._last_substep_s = (cfg.substeps - 1) * (cfg.dt_s / cfg.substeps)  # when the period's last starts
        self._healthy = physics.healthy_schedule(cfg.substeps)  # no actuator fault: the kernel's fast path
        self._schedule = self._healthy.copy()  # faults resolved per sub-step (FaultSet.schedule)
        self._no_battery = np.zeros(0)
        self._draws = np.zeros((PERIODS_AHEAD_MAX, 3))  # `periods_ahead`'s ρ
        self._winds = np.zeros((PERIODS_AHEAD_MAX + 1, 3))  # and the free plant's wind: now, then each period's
        self.reset()

    def reset(self) -> None:
        eta = tuple(math.radians(a) for a in self.config.initial_eta_deg)
        if self.config.plant == "free":
            state = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, *euler_to_quat(eta), 0.0, 0.0, 0.0]
        else:
            state = [*eta, 0.0, 0.0, 0.0]
        # What the compiled step changes, in one array (physics.B_*): motors, servo, ground contact, state.
        self._buf = np.zeros(physics.B_STATE + len(state))
        self._buf[physics.B_TOUCHDOWN] = math.nan
        self._x = self._buf[physics.B_STATE:]
        self._x[:] = state
        self._xv = memoryview(self._x)  # its items as Python floats, faster than numpy's indexing
        self.t_s = 0.0
        self.steps = 0
        self._rows, self._rows_until, self._rows_revision = None, -math.inf, -1  # none kept (`_keep_rows`)
        self.rho = (0.0, 0.0, 0.0)
        self._begun = None  # (ρ, wind) of the period begun (`begin_period`)
        self._baro_last: BaroReading | None = None
        self._baro_step = -1
        af = self.airframe
        self.battery = BatteryModel(af.battery) if af.battery is not None and af.rotors else None
        self._battery_array = self._no_battery if self.battery is None else self.battery.state
        self.gps.record(self.position_ned(), self.velocity_ned())

    # --- state ---------------------------------------------------------------------------
    @property
    def state(self) -> np.ndarray:
        """The plant state (`sim.dynamics`' layout) as a float array: item and slice assignment change it."""
        return self._x

    @state.setter
    def state(self, value) -> None:
        self._x[:] = value

    @property
    def motor_force_n(self) -> list[float]:
        """The motors' thrusts now, N (a copy: assign the whole list to change them)."""
        return self._buf[physics.B_MOTOR:physics.B_MOTOR + 3].tolist()

    @motor_force_n.setter
    def motor_force_n(self, value) -> None:
        self._buf[physics.B_MOTOR:physics.B_MOTOR + 3] = value

    @property
    def servo_rad(self) -> float:
        return self._buf.item(physics.B_SERVO)

    @servo_rad.setter
    def servo_rad(self, value: float) -> None:
        self._buf[physics.B_SERVO] = value

    @property
    def last_touchdown_speed_m_s(self) -> float | None:
        """The vertical speed of the last touchdown, m/s (None: none yet)."""
        v = self._buf.item(physics.B_TOUCHDOWN)
        return None if math.isnan(v) else v

    def eta(self) -> tuple[float, float, float]:
        x = self._xv
        if self._plant == physics.FREE:
            return quat_to_euler((x[6], x[7], x[8], x[9]))
        return (x[0], x[1], x[2])

    def omega(self) -> tuple[float, float, float]:
        x = self._xv
        return (x[10], x[11], x[12]) if self._plant == physics.FREE else (x[3], x[4], x[5])

    def quaternion(self):
        x = self._xv
        return (x[6], x[7], x[8], x[9]) if self._plant == physics.FREE else euler_to_quat(self.eta())

    def position_ned(self):
        x = self._xv
        return (x[0], x[1], x[2]) if self._plant == physics.FREE else (0.0, 0.0, 0.0)

    def velocity_ned(self):
        x = self._xv
        return (x[3], x[4], x[5]) if self._plant == physics.FREE else (0.0, 0.0, 0.0)

    # --- stepping ---------------------------------------------------------------------
    def step(self, forces_cmd_n, tilt_cmd_rad: float) -> None:
        """Advance one control period with these commands (N, rad): `physics.physics_step`."""
        rho, wind = self._begun or self.begin_period()
        rows = self.standing_rows()
        f1, f2, f3 = forces_cmd_n
        plant, buf, battery, p, rotors = self._plant, self._buf, self._battery_array, self.params.packed(), \
            self.params.rotors
        dt, n = self._dt, self._substeps
        if rows is not None:
            _physics_step(plant, buf, battery, rows, p, rotors, f1, f2, f3, tilt_cmd_rad, dt, 0, n, *rho, *wind)
        else:  # resolve the faults in Python, pausing where a servo fault takes the servo's position as anchor
            k = 0
            while k < n:
                stop = self.faults.schedule(self.t_s, dt / n, k, n, self.servo_rad, self._schedule)
                _physics_step(plant, buf, battery, self._schedule, p, rotors, f1, f2, f3, tilt_cmd_rad, dt, k, stop,
                              *rho, *wind)
                k = stop
            self._keep_rows(self._schedule, self.faults.standing_until(self._schedule, n))
        self.end_period()

    def begin_period(self) -> tuple:
        """(ρ, wind) held over the coming period, drawn once per period however often asked: a lockstep sim
        draws them while it waits for the answer, the step takes them."""
        if self._begun is None:
            self.rho = ZERO3 if self._rho_zero else self.disturbance.advance(self.t_s, self._dt)
            self._begun = (self.rho, self.wind.advance(self._dt) if self._plant == physics.FREE else ZERO3)
        return self._begun

    def standing_rows(self) -> np.ndarray | None:
        """The coming period's fault rows per sub-step (`physics.S_*`) when they need no resolving inside it,
        else None (a servo fault that acts within it takes the servo's position there)."""
        t_last = self.t_s + self._last_substep_s
        if t_last < self._rows_until and self.faults.revision == self._rows_revision:
            return self._rows  # the sub-step rows of the last period stand
        if not self.faults.affects_actuators(self.t_s, t_last):
            self._keep_rows(self._healthy, self.faults.quiet_until(t_last))
            return self._healthy
        return None

    def periods_ahead(self, limit: int, imu: bool) -> tuple | None:
        """Up to `limit` coming periods for a caller that steps them in compiled code (`sim.inprocess_kernels`,
        `sim.flight_kernels`): (count, (plant, buf, battery, fault rows, plant parameters, period s), (ρ of each
        period, a row each; the wind; the IMU's normals block and first row), (IMU noise, ring, calls)). The
        wind is the one the IMU sees (the last period's) on the ideal and stand plants, where it does not
        change; on the free plant it is an array whose first count + 1 rows are the wind now (what the first
        period's IMU sees) and then each period's, as `begin_period` draws it (the caller records each period's
        GPS truth, `Gps.truth_ring`). The periods are those the fault rows of `standing_rows` stand over, as far as the
        IMU's normals block goes when `imu` (the caller reads the IMU each period); ρ is drawn for each as the
        period would draw it. None when the coming period is begun already or its faults need resolving in
        Python. `end_periods` ends them."""
        if self._begun is not None or limit < 1:
            return None
        rows = self.standing_rows()
        if rows is None:
            return None
        count, limit, until = 1, min(limit, len(self._draws)), self._rows_until
        if until == math.inf:
            count = limit
        else:  # the periods whose last sub-step starts before `until`: a guess, then the exact test
            steps, dt, last = self.steps, self._dt, self._last_substep_s
            count = max(1, min(limit, int((until - last) / dt) - steps - 1))
            while count > 1 and (steps + count - 1) * dt + last >= until:
                count -= 1
            while count < limit and (steps + count) * dt + last < until:
                count += 1
        z, row = NO_NORMALS
        if imu:
            z, row, count = self.imu.next_rows(count)
        draws = self._draws[:count]
        if not self._rho_zero:
            self.disturbance.advance_periods(self.steps, self._dt, draws)
            self.rho = tuple(draws[count - 1].tolist())
        wind = self.wind.velocity_ned_m_s
        if self._plant == physics.FREE:
            wind = self._winds
            self.wind.advance_periods(self._dt, wind, count)
        world = (self._plant, self._buf, self._battery_array, rows, self.params.packed(), self.params.rotors, self._dt)
        return count, world, (draws, wind, z, row), (self.imu.noise_array(), self.imu.ring, self.imu.calls)

    def end_periods(self, count: int) -> None:
        """`end_period` for `count` periods stepped elsewhere (`periods_ahead`), their GPS truth recorded there."""
        self.steps += count
        self.t_s = self.steps * self._dt

    def end_period(self) -> None:
        """The period's step is done (by `step`, or by the lockstep's one compiled call on `standing_rows`)."""
        self._begun = None
        self.steps += 1
        self.t_s = self.steps * self._dt
        if self._plant == physics.FREE:  # the stand and the ideal model stay at the origin (GPS truth: reset()'s)
            x = self._xv
            self.gps.record((x[0], x[1], x[2]), (x[3], x[4], x[5]))

    def battery_state(self) -> np.ndarray:
        """The battery's `physics.BAT_*` array (empty: no battery)."""
        return self._battery_array

    def _keep_rows(self, rows, until_s: float) -> None:
        """Let the next periods whose sub-steps all come before until_s reuse `rows` without asking the faults
        again, while the fault set is not changed (time only moves on: `reset` forgets them)."""
        self._rows, self._rows_until = rows, until_s
        self._rows_revision = self.faults.revision

    def touchdown_unreported(self) -> bool:
        """Whether `take_touchdown` has one to report (it is not taken)."""
        return self._buf.item(physics.B_UNREPORTED) != 0.0

    def take_touchdown(self) -> float | None:
        """The vertical speed of a touchdown not yet reported (once per touchdown), else None."""
        if not self.touchdown_unreported():
            return None
        self._buf[physics.B_UNREPORTED] = 0.0
        return self.last_touchdown_speed_m_s

    @property
    def hard_landing(self) -> bool:
        v = self.last_touchdown_speed_m_s
        return v is not None and v > self.config.hard_landing_m_s

    def specific_force_ned(self):
        """What an accelerometer measures, in NED: a − g (stationary: (0, 0, −g))."""
        return physics.specific_force_ned(self._plant, self._buf, self.params.packed(), self.params.rotors,
                                          *self.wind.velocity_ned_m_s)

    def imu_args(self, normals: tuple | None = None) -> tuple:
        """`physics.imu_delivered`'s arguments for this period (its normals drawn, unless given as drawn by
        `imu.next_normals`): the plant's state, the wind, the IMU's noise and latency. The sim's sensor datagram
        (`sim.hil_frames`) takes them too."""
        imu = self.imu
        return (self._plant, self._buf, self.params.packed(), self.params.rotors, *self.wind.velocity_ned_m_s,
                *(normals or imu.next_normals()), imu.noise_array(), imu.ring, imu.calls)

    def read_sensors(self) -> SensorReading:
        """What the IMU delivers now: one `physics.imu_delivered` call on the plant's own state, stamped now
        (its values are `delay_steps` periods old)."""
        return SensorReading(int(round(self.t_s * 1e6)), *_imu_delivered.call(*self.imu_args()))

    def altitude_amsl_m(self) -> float:
        return self.config.home.alt_m - self.position_ned()[2]

    def read_baro(self) -> tuple[BaroReading, bool]:
        """The barometer sample and whether it is new this period: sampled at BARO_RATE_HZ, held between."""
        if self._baro_fresh_at(self.steps):
            self._baro_last, self._baro_step = self.baro.read(self.altitude_amsl_m()), self.steps
            return self._baro_last, True
        return self._baro_last, False

    def baro_fresh_within(self, count: int) -> tuple[int, int]:
        """For a caller that steps the coming `count` periods in compiled code: (the first of them whose
        `read_baro` would take a fresh sample, 0 for this one, −1 none; how many of them it may step, as far as
        the second). `baro_sample_args` draws the sample's normals, `baro_taken` keeps the sample."""
        steps, every = self.steps, self._baro_every
        k = -steps % every  # as `_baro_fresh_at`, for steps, steps + 1, …
        if k == 0 and self._baro_step == steps:
            k = every
        second = k + every
        if self._baro_last is None:  # the first sample now, the next one on the grid
            k, second = 0, k if k > 0 else every
        return (k, min(count, second)) if k < count else (-1, count)

    def baro_sample_args(self) -> tuple:
        """`sensors.baro_sample`'s arguments but the plant's height: the home's altitude AMSL (the sample's
        altitude is it minus the plant's pd), the noise σ and the next reading's normals (drawn)."""
        return (float(self.config.home.alt_m), *self.baro.sample_args())

    def baro_taken(self, at_step: int, reading: BaroReading) -> None:
        """The sample `baro_fresh_within`'s caller read at that step count, as `read_baro` would keep it."""
        self._baro_last, self._baro_step = reading, at_step

    def baro_held_next(self) -> BaroReading | None:
        """The sample the next period's `read_baro` holds (None: it takes a new one), asked before its step."""
        return None if self._baro_fresh_at(self.steps + 1) else self._baro_last

    def _baro_fresh_at(self, steps: int) -> bool:
        """Whether `read_baro` takes a new sample at this step count (BARO_RATE_HZ; none taken yet: now)."""
        return self._baro_last is None or (steps % self._baro_every == 0 and self._baro_step != steps)

    def gps_due(self, steps: int | None = None) -> bool:
        """Whether this period (or the one at that step count) carries a GPS fix (GPS_RATE_HZ: every 50th 2 ms
        period)."""
        return (self.steps if steps is None else steps) % self.gps_every == 0

    def read_gps(self, ahead: int = 0) -> GpsReading:
        """The fix of this period: delayed, noisy, and none while a gps_loss fault is active. Or of the period
        `ahead` from now (at most the GPS delay's periods), as it will be read then, for a caller that steps
        the periods in between in compiled code."""
        return self.gps.read(self.gps_every * self.config.dt_s, self.faults.gps_lost((self.steps + ahead) * self._dt),
                             ahead)
