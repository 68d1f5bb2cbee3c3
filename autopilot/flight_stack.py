"""The autopilot's flight stack with no I/O: estimators -> commander/navigator -> trajectory -> position
control -> attitude control -> allocation, wired as PX4's modules are by their topics.

The MAVLink loop (`loop.py`) feeds it the sim link's messages and sends what it returns; the in-process
runner (`gcs_tools/flight_inprocess.py`) feeds it a `sim.World`. Rates: attitude 500 Hz (every step), position
control and trajectory 100 Hz, commander and navigator 50 Hz, as PX4 runs them slower than the rate loop.
Each 2 ms step is `step` (the attitude estimate and attitude control on the set-point the outer loops
left: what the actuators need now) and then `step_outer` (the rest, for the next step), as PX4's rate
loop takes the latest set-point its slower modules published: the answer to the sim does not wait for them.

Which set-point flies depends on the commander's mode: STABILIZED (and MANUAL, with no sticks) holds
the attitude set-point of the SP_* parameters with THR_HOVER_N, as the paper's experiment does; ALTCTL,
POSCTL and the AUTO modes fly the trajectory generator's set-points through the position cascade;
OFFBOARD flies the latest SET_POSITION_TARGET_* or SET_ATTITUDE_TARGET. Whatever fails in the plant
reaches this code only through the sensor messages (no diagnosis, DESIGN §1).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from .control import AttitudeSetpoint, CONTROLLERS, make_controller, warm_up
from .answer_kernels import (A_ACCEL, A_BARO_ALT, A_ETA, A_GYRO, A_HAS_Q, A_MAG, A_OMEGA, A_POSITION, A_PREDICTED, A_Q,
                             A_TIME_USEC, A_VELOCITY, ANSWERS)
from .answer_kernels import warm_up as warm_up_answers
from .control.output import ControlOutput
from .control.position import PositionController, PositionGains, PositionSetpoint
from .control.profiles import Profile
from .control.setpoint import feed_forward
from .control.trajectory import Trajectory, TrajectoryLimits
from .estimator import MahonyEstimator, TruthEstimator
from .flight.commander import Commander, CommanderOutput, VehicleStatus
from .flight.modes import FlightMode
from .flight.navigator import NavTarget, StatusText, TargetKind
from .flight.params import FlightParams
from .geo import GeoPoint, ned_from_geodetic
from .kernel_call import DirectCall
from .params import ParamRegistry, Settings
from .estimator_kernels import V_CONVERGED, V_HORIZONTAL, V_VERTICAL
from .position_estimator import PositionEstimator, PositionEstimatorParams

STEADY_SINK_M_S2 = 0.05  # a landing's sink rate counts as steady below this vertical acceleration set-point
POSITION_DIVIDER = 5  # position control and trajectory every 5th 2 ms step: 100 Hz
COMMANDER_DIVIDER = 10  # commander and navigator: 50 Hz
POSITION_STEPS_A_CALL = -(-COMMANDER_DIVIDER // POSITION_DIVIDER)  # the most a run between commander steps holds
# Which step of its period each runs on, counting the first step as 1. In lockstep every step's work after
# the answer must fit in the time the sim takes for its own step, or the sim waits for it: the commander and
# the position loop stay off the steps whose datagrams bring the barometer and GPS (sim steps 0 of 10 and
# of 50: ours 1) and the servo angle (5 of 10: ours 6), where they all used to fall together.
POSITION_PHASE = 3
COMMANDER_PHASE = 4
ATTITUDE_MODES = (FlightMode.STABILIZED, FlightMode.MANUAL)
PYTHON_POSITION_MODES = (FlightMode.OFFBOARD, FlightMode.ALTCTL)  # their set-points: `_position_step`'s Python
NAN3 = (math.nan, math.nan, math.nan)
POSITION_VALID = V_HORIZONTAL | V_VERTICAL  # `PositionEstimator.validity`: a horizontal and a vertical aid
ATTITUDE_SETTLE_S = 3.0  # the attitude filter's alignment (1 s) and gyro-bias settling before arming is allowed
FLIGHT_ACCEL_WEIGHT = 0.1  # in position flight the accelerometer's 'up' is trusted less (PX4: ATT_W_ACC 0.2)
NO_ACCEL, NO_QUATERNION = (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0)  # the answer kernel's unused estimator inputs
GPS_ACCEL_TAU_S = 0.3  # low-pass of the GPS-velocity derivative that compensates the attitude filter
FEED_FORWARD = DirectCall(feed_forward)


@dataclass(frozen=True)
class GpsFix:
    """One HIL_GPS sample, in SI units."""

    time_s: float
    point: GeoPoint
    velocity_ned_m_s: tuple[float, float, float]
    eph_m: float
    epv_m: float
    fix_type: int
    satellites: int


@dataclass(frozen=True)
class BatteryReading:
    voltage_v: float
    current_a: float
    remaining_pct: float
    consumed_mah: float


@dataclass
class Outbox:
    """What happened since the loop last looked: STATUSTEXTs, mission events to send."""

    texts: list[StatusText] = field(default_factory=list)
    items_reached: list[int] = field(default_factory=list)
    mission_current_changed: bool = False
    state_changed: bool = False  # mode or arming: the heartbeat should go out now
    home_changed: bool = False  # HOME_POSITION should go out now


class FlightStack:
    def __init__(self, profile: Profile, settings: Settings, flight_params: FlightParams | None = None,
                 position_gains: PositionGains | None = None, limits: TrajectoryLimits | None = None,
                 estimator_params: PositionEstimatorParams | None = None):
        warm_up()  # every controller's kernels ready before the first step (a parameter may switch them)
        warm_up_answers()
        self.profile = profile
        self.settings = settings
        self.flight_params = flight_params or FlightParams()
        self.commander = Commander(self.flight_params)
        self.position_gains = position_gains or PositionGains()
        self.limits = limits or TrajectoryLimits()
        self.estimator_params = estimator_params or PositionEstimatorParams()
        self.position_controller = PositionController(profile.airframe, self.position_gains)
        self.mahony = MahonyEstimator()
        self.truth = TruthEstimator()
        self.outbox = Outbox()
        self._controller_index = None
        self.controller = None
        self.reset()

    def make_registry(self) -> ParamRegistry:
        """The MAVLink parameter registry bound to this stack's live objects (profile, settings, flight)."""
        registry = ParamRegistry(self.profile, self.settings)
        registry.bind_flight(self.flight_params, self.position_gains, self.limits)
        return registry

    def reset(self) -> None:
        """A fresh start (sim time jumped back): estimators and loops, not the commander's mission."""
        self.mahony.reset()
        self.truth.reset()
        self.position_estimator = PositionEstimator(self.estimator_params)
        self.trajectory = Trajectory(self.limits)
        self.position_controller.reset()
        self._select_controller(force=True)
        self.home: GeoPoint | None = None  # the local NED origin, set at the first 3D fix
        self.gps: GpsFix | None = None
        self.gps_accel_ned = (0.0, 0.0, 0.0)  # low-passed from GPS velocity: the attitude filter's compensation
        self._gps_pending: GpsFix | None = None
        self.battery: BatteryReading | None = None
        self.truth_position_ned: tuple | None = None
        self._truth_ned_of = (None, None)  # the (point, home) truth_position_ned was computed from
        self.truth_velocity_ned = (0.0, 0.0, 0.0)
        self.eta = (0.0, 0.0, 0.0)
        self.omega = (0.0, 0.0, 0.0)
        self.position_ned = (0.0, 0.0, 0.0)
        self.velocity_ned = (0.0, 0.0, 0.0)
        self.attitude_setpoint = AttitudeSetpoint()
        self._attitude_key, self._attitude_sp = None, self.attitude_setpoint
        self.position_setpoint = PositionSetpoint()
        self.output: ControlOutput | None = None
        self.status: CommanderOutput | None = None
        self.offboard_position: PositionSetpoint | None = None
        self.offboard_attitude: AttitudeSetpoint | None = None
        self.last_offboard_s: float | None = None
        self.last_gcs_heartbeat_s: float | None = None
        self.sensors_ok = True
        self.time_s = 0.0
        self._steps = 0
        self._predicted_step = -1  # the step whose position prediction the compiled answer ran (`take_answer`)
        self._reading = None
        self._baro_alt_m = math.nan
        self._target: NavTarget | None = None
        self._was_armed = False
        self._last_armed = False
        self._mode = None

    # --- inputs -------------------------------------------------------------------------------------
    def on_sensors(self, time_s: float, gyro, accel, mag, baro_alt_m: float = math.nan) -> None:
        """One HIL_SENSOR sample; `baro_alt_m` only when its field is fresh (else NaN)."""
        self.time_s = time_s
        self._reading = (gyro, accel, mag)
        self._baro_alt_m = baro_alt_m

    def on_gps(self, fix: GpsFix) -> None:
        previous = self.gps
        if previous is not None and fix.fix_type >= 3 and previous.fix_type >= 3 and fix.time_s > previous.time_s:
            dt = fix.time_s - previous.time_s
            k = min(1.0, dt / GPS_ACCEL_TAU_S)
            self.gps_accel_ned = tuple(a + k * ((v1 - v0) / dt - a) for a, v0, v1 in
                                       zip(self.gps_accel_ned, previous.velocity_ned_m_s, fix.velocity_ned_m_s))
        elif fix.fix_type < 3:
            self.gps_accel_ned = (0.0, 0.0, 0.0)
        self._gps_pending = fix
        self.gps = fix
        if self.home is None and fix.fix_type >= 3:
            self.home = fix.point

    def on_truth(self, quaternion, omega, point: GeoPoint | None = None, velocity_ned=(0.0, 0.0, 0.0)) -> None:
        """The sim's HIL_STATE_QUATERNION: the truth estimator's attitude, and position about the origin."""
        self.truth.set_truth(quaternion, omega)
        if point is not None:
            if self.home is None and self.settings.estimator == 0:  # else home comes from the GPS, a sensor
                self.home = point
            if self.home is not None and (self._truth_ned_of[0] is not point or self._truth_ned_of[1] is not self.home):
                self.truth_position_ned = ned_from_geodetic(point, self.home)  # again only when either moved (the
                self._truth_ned_of = (point, self.home)  # loop hands the same point while the plant stands still)
            self.truth_velocity_ned = tuple(velocity_ned)

    def on_battery(self, reading: BatteryReading) -> None:
        self.battery = reading

    @property
    def steps(self) -> int:
        """The attitude steps taken since the last `reset`."""
        return self._steps

    @property
    def mode(self) -> FlightMode:
        return self.commander.mode

    @property
    def armed(self) -> bool:
        return self.commander.armed

    # --- the step -----------------------------------------------------------------------------------
    def step(self, dt_s: float) -> ControlOutput | None:
        """One 2 ms attitude step on the latest sample: the attitude estimate and the attitude controller on
        the set-point the outer loops left; None while the motors must stay idle. The caller sends its output,
        then runs `step_outer` (as PX4's rate loop runs on the gyro sample and its slower modules publish
        set-points the next iteration takes): in lockstep the reply does not wait for them."""
        if self._reading is None:
            return None
        self._steps += 1
        self._select_controller()
        self._estimate_attitude(dt_s)
        if not self.armed:
            self._was_armed = False
            self.output = None
            return None
        if not self._was_armed:  # just armed: every loop starts from rest where the vehicle is
            self._was_armed = True
            self._restart_loops()
        sp = self._attitude_setpoint()
        self.output = self.controller.step(self.eta, self.omega, sp, dt_s)
        return self.output

    def answer_inputs(self) -> tuple | None:
        """What the lockstep's compiled answer (`answer_kernels`) needs to run this step as `step` would:
        (the law's answer kernel, the estimator's part of its arguments, the law's); None when the step must
        take `step` (no sample yet, disarmed or just armed, a controller switch pending, no truth yet). It makes
        the attitude set-point as `step` does, which the step the kernel may still refuse makes again alike."""
        if self._reading is None or not self.armed or not self._was_armed:
            return None
        if self._controller_index != self.settings.controller:
            return None
        kernel = ANSWERS.get(self.controller.name)
        if kernel is None:
            return None
        if self.settings.estimator == 0:
            if self.truth.q is None:
                return None
            estimate = (True, self.truth.q, self.truth.omega, self.mahony.state_array, NO_ACCEL, 1.0,
                        self.position_estimator.prediction_args(False))
        else:  # the prediction in the call too, unless a home move must come first (`step_outer`)
            prediction = self.position_estimator.prediction_args(self.commander.home_request is None)
            estimate = (False, NO_QUATERNION, NO_ACCEL, self.mahony.state_array, self.gps_accel_ned,
                        self._accel_weight(), prediction)
        return kernel, estimate, self.controller.answer_args(self._attitude_setpoint())

    def take_answer(self, sample: list, result: tuple) -> ControlOutput:
        """The compiled answer's step (`answer_inputs`): its sample, estimate and position prediction
        (`answer_kernels.A_*`) and the law's result, kept as `on_sensors`, `step` and `step_outer` keep theirs."""
        self.on_sensors(sample[A_TIME_USEC] * 1e-6, tuple(sample[A_GYRO:A_GYRO + 3]),
                        tuple(sample[A_ACCEL:A_ACCEL + 3]), tuple(sample[A_MAG:A_MAG + 3]), sample[A_BARO_ALT])
        self._steps += 1
        self.eta, self.omega = tuple(sample[A_ETA:A_ETA + 3]), tuple(sample[A_OMEGA:A_OMEGA + 3])
        if self.settings.estimator != 0:
            self.mahony.updated(tuple(sample[A_Q:A_Q + 4]) if sample[A_HAS_Q] else None)
        if sample[A_PREDICTED]:
            self.position_estimator.predicted(tuple(sample[A_POSITION:A_POSITION + 3]),
                                              tuple(sample[A_VELOCITY:A_VELOCITY + 3]))
            self._predicted_step = self._steps
        self.output = self.controller.take(result)
        return self.output

    def flight_inputs(self) -> tuple | None:
        """What the in-process flight's compiled steps (`sim.flight_kernels`) need to run the coming steps as
        `step` and `step_outer` would: ((the attitude filter's state, its accelerometer weight, the position
        estimate's `prediction_args`, armed, the set-point moves at its feed-forward rates; the filter's GPS
        acceleration is `gps_accel_ned` once the step's samples are in), (the position estimate and velocity),
        the attitude set-point (η, η̇, η̈, thrust direction, its rate, thrust), the law's `answer_args`); None
        when the next step must take `step` (no sample yet, the truth estimator, a controller switch or a home
        move pending, just armed or just disarmed). Between the steps whose outer loops need Python
        (`steps_to_outer_python`) nothing else changes these."""
        if self._reading is None or self.settings.estimator == 0 or self.commander.home_request is not None:
            return None
        armed = self.armed
        if self._controller_index != self.settings.controller or armed != self._was_armed:
            return None
        sp = self._attitude_setpoint() if armed else self.attitude_setpoint
        pe = self.position_estimator
        return ((self.mahony.state_array, self._accel_weight(), pe.prediction_args(True), armed,
                 armed and self.mode not in ATTITUDE_MODES), (pe.position_ned, pe.velocity_ned),
                (sp.eta_rad, sp.eta_dot_rad_s, sp.eta_ddot_rad_s2, sp.body_z_ned, sp.body_z_rate_ned, sp.thrust_n),
                self.controller.answer_args(sp))

    def position_inputs(self, dt_s: float) -> tuple | None:
        """What the in-process flight's compiled steps need to run the coming position-loop steps as
        `_position_step` would: (the position loop's period s, the trajectory's `kernel_args`, the position
        controller's); None when they need Python (not flying a position mode, OFFBOARD or ALTCTL, on the ground,
        a new navigator target to follow, a queued leg or landing that starts). Between commander
        steps nothing else changes these; `take_position` keeps what the steps leave."""
        if not (self.armed and self._was_armed) or self.mode in ATTITUDE_MODES or self.mode in PYTHON_POSITION_MODES:
            return None
        status = self.status
        if status is None or status.ground_contact or (
                status.target is not self._target and status.target != self._target):
            return None
        period_s, trajectory = dt_s * POSITION_DIVIDER, self.trajectory
        if trajectory.queued and trajectory.arrives_within(period_s, POSITION_STEPS_A_CALL):
            return None  # the queued leg or landing starts at that step: Python's
        return period_s, trajectory.kernel_args(), self.position_controller.kernel_args()

    def gps_fused(self) -> None:
        """The fix `on_gps` gave was fused by compiled code (`sim.flight_kernels`): `step_outer` does not again."""
        self._gps_pending = None

    def take_position(self, trajectory_state: tuple, controller_state: tuple, position_sp: tuple) -> None:
        """The compiled position steps' end (`position_inputs`): the trajectory's and the controller's state, the
        last position set-point (position, velocity, acceleration, yaw, jerk, yaw rate)."""
        self.trajectory.take_kernel_state(trajectory_state)
        self.position_controller.take_kernel_state(controller_state)
        self.position_setpoint = PositionSetpoint(*position_sp)

    def steps_to_outer_python(self, position: bool = False) -> int:
        """The coming steps up to the first whose outer loops run Python (the commander's, and the position
        loop's unless `position`: they run compiled), counting it: 1 when it is the next."""
        s = self._steps + 1
        steps = (COMMANDER_PHASE - s) % COMMANDER_DIVIDER
        if not position and self.armed and self._was_armed and self.mode not in ATTITUDE_MODES:
            steps = min(steps, (POSITION_PHASE - s) % POSITION_DIVIDER)
        return steps + 1

    def take_flight(self, ran: int, time_s: float, result: tuple, state_before: tuple, setpoint: tuple, sample: tuple,
                    eta, omega, q, position_ned, velocity_ned, baro_alt_m: float,
                    positioned: bool = False) -> ControlOutput | None:
        """The compiled steps' end (`flight_inputs`), kept as `on_sensors`, `step` and `step_outer` keep theirs:
        the last step's sample (its barometer `baro_alt_m`, NaN when not fresh), estimate and law result (its
        state before that step: the output reports it), the attitude set-point as the steps left it (η, η̇, η̈,
        thrust direction, its rate, thrust; a new one when a position-loop step made it, `positioned`). Its output,
        as `step`'s."""
        self._steps += ran
        self.time_s, self._reading, self._baro_alt_m = time_s, sample, baro_alt_m
        self.eta, self.omega = eta, omega
        self.mahony.updated(q)
        self.position_estimator.predicted(position_ned, velocity_ned)
        if q is not None:
            self._predicted_step = self._steps
        self.position_ned, self.velocity_ned = position_ned, velocity_ned
        if not self.armed:
            self.output = None
            return None
        if positioned:  # as `_position_step`: a new object (the one before may be the SP_* parameters' own)
            eta_d, eta_dot_d, eta_ddot_d, body_z, body_z_rate, thrust_n = setpoint
            self.attitude_setpoint = AttitudeSetpoint.of_floats(eta_d, eta_dot_d, eta_ddot_d, thrust_n, body_z,
                                                                body_z_rate)
        elif self.mode not in ATTITUDE_MODES:  # in place, as the feed-forward: OFFBOARD's moves on as itself
            sp = self.attitude_setpoint
            sp.eta_rad, sp.eta_dot_rad_s, sp.eta_ddot_rad_s2, sp.body_z_ned, sp.body_z_rate_ned, sp.thrust_n = setpoint
        self.controller.take_state(state_before)
        self.output = self.controller.take(result)
        return self.output

    def step_outer(self, dt_s: float) -> None:
        """The outer loops on this step's sample, for the next step's attitude set-point: the position
        estimate, the commander and navigator (50 Hz), the trajectory and position control (100 Hz)."""
        if self._reading is None:
            return
        if self.commander.home_request is not None:
            self._move_home(self.commander.home_request)
            self.commander.home_request = None
        self._estimate_position(dt_s)
        # and on the first step: an arm command judges by the commander's last snapshot
        if self._steps % COMMANDER_DIVIDER == COMMANDER_PHASE or self._steps == 1:
            self._command()
        if not self.armed or not self._was_armed or self.mode in ATTITUDE_MODES:
            return
        if self._steps % POSITION_DIVIDER == POSITION_PHASE:
            self._position_step(dt_s * POSITION_DIVIDER)
        else:  # between position steps the set-point moves on at its feed-forward rate
            sp = self.attitude_setpoint
            sp.eta_rad, sp.body_z_ned = FEED_FORWARD.call(sp.eta_rad, sp.eta_dot_rad_s, sp.body_z_ned,
                                                          sp.body_z_rate_ned, dt_s)

    def _select_controller(self, force: bool = False) -> None:
        if force or self._controller_index != self.settings.controller:
            self._controller_index = self.settings.controller
            self.controller = make_controller(CONTROLLERS[self.settings.controller], self.profile)

    def _estimate_attitude(self, dt_s: float) -> None:
        gyro, accel, mag = self._reading
        if self.settings.estimator == 0:
            self.eta, self.omega = self.truth.update(gyro, accel, mag, dt_s)
            return
        self.eta, self.omega = self.mahony.update(gyro, accel, mag, dt_s, self.gps_accel_ned, self._accel_weight())

    def _accel_weight(self) -> float:
        """The attitude filter's trust in the accelerometer's 'up': less while the position loops fly."""
        return FLIGHT_ACCEL_WEIGHT if self.armed and self.mode not in ATTITUDE_MODES else 1.0

    def _estimate_position(self, dt_s: float) -> None:
        if self.settings.estimator == 0:
            if self.truth_position_ned is not None:
                self.position_ned, self.velocity_ned = self.truth_position_ned, self.truth_velocity_ned
            return
        pe = self.position_estimator
        if self.mahony.q is not None and self._predicted_step != self._steps:  # else the compiled answer did it
            pe.predict_attitude(self.mahony.q, self._reading[1], dt_s)
        if math.isfinite(self._baro_alt_m):
            pe.update_baro(self.time_s, self._baro_alt_m)
        fix, self._gps_pending = self._gps_pending, None
        if fix is not None and self.home is not None:
            pe.update_gps(fix.time_s, ned_from_geodetic(fix.point, self.home), fix.velocity_ned_m_s, fix.eph_m,
                          fix.epv_m, fix.fix_type)
        self.position_ned, self.velocity_ned = pe.position_ned, pe.velocity_ned

    def _move_home(self, point: GeoPoint) -> None:
        """DO_SET_HOME (the commander accepts it disarmed): home is the local frame's origin, so the
        estimate moves with it."""
        if self.home is None:
            self.home = point
            return
        delta = ned_from_geodetic(point, self.home)
        self.position_estimator.move_origin(delta)
        self.home = point
        if self.truth_position_ned is not None:
            self.truth_position_ned = tuple(p - d for p, d in zip(self.truth_position_ned, delta))
        self.position_ned = tuple(p - d for p, d in zip(self.position_ned, delta))
        self.outbox.home_changed = True

    def set_sensors_ok(self, ok: bool) -> None:
        """The loop's sensor timeout (motors idled) or its end: the commander judges by it at once, since
        no step runs without sensor data (its failsafe text, the pre-arm check)."""
        if ok != self.sensors_ok:
            self.sensors_ok = ok
            if self._reading is not None:
                self._command()

    def position_valid(self) -> bool:
        if self.settings.estimator == 0:
            return self.truth_position_ned is not None
        return self.position_estimator.validity & POSITION_VALID == POSITION_VALID

    def _vehicle_status(self) -> VehicleStatus:
        truth = self.settings.estimator == 0
        if truth:
            position_valid, vertical_valid = self.truth_position_ned is not None, True
            converged = self.truth.q is not None
        else:  # the position estimate's flags in one call
            bits = self.position_estimator.validity
            position_valid, vertical_valid = bits & POSITION_VALID == POSITION_VALID, bool(bits & V_VERTICAL)
            converged = self._estimator_converged(bool(bits & V_CONVERGED))
        hover_n = self.profile.airframe.hover_thrust_n
        thrust = self.attitude_setpoint.thrust_n if self.armed else 0.0
        return VehicleStatus(
            self.time_s, self.position_ned, self.velocity_ned, position_valid, vertical_valid,
            self.gps.fix_type if self.gps else (3 if truth and self.home else 0),
            self.home, self.battery.remaining_pct if self.battery else -1.0,
            self.battery.voltage_v if self.battery else math.nan, self.last_gcs_heartbeat_s, self.last_offboard_s,
            converged, self.sensors_ok, thrust / hover_n, descent_sp_m_s=self._descent_sp_m_s(),
            yaw_rate_rad_s=self.omega[2], yaw_rate_sp_rad_s=self.attitude_setpoint.eta_dot_rad_s[2],
            tilt_rad=math.acos(max(-1.0, min(1.0, math.cos(self.eta[0]) * math.cos(self.eta[1])))))

    def _descent_sp_m_s(self) -> float:
        """The trajectory's sink rate while it lands at a steady rate (vertical position free, no vertical
        acceleration asked), for the land detector: while the sink ramps up the vehicle lags it by design."""
        sp = self.position_setpoint
        landing = self.armed and self.mode not in ATTITUDE_MODES and math.isnan(sp.position_ned[2])
        if landing and math.isfinite(sp.velocity_ned[2]) and abs(sp.acceleration_ned[2]) < STEADY_SINK_M_S2:
            return sp.velocity_ned[2]
        return math.nan

    def _estimator_converged(self, position_converged: bool) -> bool:
        """Mahony's side of the check (`position_converged`: the position estimate's): an attitude estimate for
        every mode (the attitude experiments arm at once, as the paper's do); where the mode needs a position, a
        settled attitude filter and a converged position estimate."""
        if self.mahony.q is None:
            return False
        if not self.mode.needs_position:
            return True
        return self.mahony.elapsed_s >= ATTITUDE_SETTLE_S and position_converged

    def _command(self) -> None:
        out = self.commander.step(self._vehicle_status())
        self.status = out
        self.outbox.texts.extend(out.texts)
        self.outbox.items_reached.extend(out.items_reached)
        self.outbox.mission_current_changed |= out.mission_current_changed
        self.outbox.state_changed |= out.mode != self._mode or out.armed != self._last_armed
        self._last_armed = out.armed
        if out.mode != self._mode:
            self._mode = out.mode
            self._target = None
            if self.armed and out.mode not in ATTITUDE_MODES:
                self._restart_loops(keep_velocity=True)

    def _restart_loops(self, keep_velocity: bool = False) -> None:
        velocity = self.velocity_ned if keep_velocity else (0.0, 0.0, 0.0)
        self.trajectory.reset(self.position_ned, velocity, self.eta[2])
        self.position_controller.reset(self.eta[2])
        self._target = None
        if not keep_velocity:
            self.controller.reset()

    # --- position modes -----------------------------------------------------------------------------
    def _position_step(self, dt_s: float) -> None:
        mode = self.mode
        if mode is FlightMode.OFFBOARD and self.offboard_position is not None:
            sp = self.offboard_position
        else:
            target = self.status.target if self.status else None
            if target != self._target:
                self._follow(target)
                self._target = target
            sp = self.trajectory.step(dt_s, -self.position_ned[2])  # height above home
            if mode is FlightMode.ALTCTL:  # no sticks: hold altitude, zero horizontal velocity
                sp = PositionSetpoint((math.nan, math.nan, sp.position_ned[2]), (0.0, 0.0, math.nan),
                                      NAN3, sp.yaw_rad)
        self.position_setpoint = sp
        if self.status is not None and self.status.ground_contact:
            self._let_go_of_the_ground()
            return
        out = self.position_controller.step(self.position_ned, self.velocity_ned, sp, dt_s, yaw_now_rad=self.eta[2],
                                            spin_rad_s=self.omega[2])
        self.attitude_setpoint = out.attitude

    def _let_go_of_the_ground(self) -> None:
        """On the ground while landing (PX4 mc_pos_control on ground contact): level at the current yaw,
        minimum thrust, integrators reset — the vehicle stops pushing against the ground and winding up."""
        pc = self.position_controller
        pc.reset(self.eta[2])
        self.attitude_setpoint = AttitudeSetpoint((0.0, 0.0, self.eta[2]), thrust_n=pc.thrust_limits_n()[0])

    def _follow(self, target: NavTarget | None) -> None:
        """A new navigator target becomes a trajectory command."""
        traj = self.trajectory
        if target is None or target.kind is TargetKind.IDLE:
            traj.hold()
            return
        speed = min(target.speed_m_s, self.position_gains.max_vel_xy_m_s) if math.isfinite(target.speed_m_s) else None
        yaw = target.yaw_rad
        if target.kind is TargetKind.LAND:
            traj.land(speed, target.to_ned_m)
        elif target.kind is TargetKind.HOLD and _distance(target.to_ned_m, traj.position_ned()) < 0.05:
            traj.hold()
        else:
            start = target.from_ned_m if target.kind is TargetKind.LEG else None
            if target.yaw_along_track and not math.isfinite(yaw):
                frm = start or traj.position_ned()
                if math.hypot(target.to_ned_m[0] - frm[0], target.to_ned_m[1] - frm[1]) > 0.5:
                    yaw = math.atan2(target.to_ned_m[1] - frm[1], target.to_ned_m[0] - frm[0])
            traj.start_leg(target.to_ned_m, speed, start, yaw)

    def _attitude_setpoint(self) -> AttitudeSetpoint:
        mode = self.mode
        if mode in ATTITUDE_MODES:
            d, thrust = self.settings.setpoint_deg, self.settings.hover_thrust_n
            key = (d[0], d[1], d[2], thrust)
            if key != self._attitude_key:  # the SP_* and THR_HOVER_N parameters' set-point, made when they change
                self._attitude_key = key
                self._attitude_sp = AttitudeSetpoint((math.radians(d[0]), math.radians(d[1]), math.radians(d[2])),
                                                     thrust_n=thrust)
            self.attitude_setpoint = self._attitude_sp
        elif mode is FlightMode.OFFBOARD and self.offboard_attitude is not None and self.offboard_position is None:
            self.attitude_setpoint = self.offboard_attitude
        return self.attitude_setpoint


def _distance(a, b) -> float:
    return math.sqrt(sum((x - y) ** 2 for x, y in zip(a, b)))
