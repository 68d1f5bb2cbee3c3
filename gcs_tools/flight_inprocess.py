"""A mission flown in-process (`tri-gcs scenario run --inprocess`): the whole autopilot on the free plant, no sockets.

A `sim.World` feeds a `FlightStack` every 2 ms (`feed`, the sim link's messages without the sockets); the
mission goes in with the commander's own upload, then arm and MISSION_START, and the run ends when the vehicle
has landed and disarmed, or at `duration_s`. Runs of steps go to one compiled call each where the flight stack's
Python has nothing to do (`CompiledSteps`, `sim.flight_kernels`): the same flight, bit for bit. The same mission
over MAVLink: `gcs_tools.flight`.
"""
from __future__ import annotations

import math
import time

import numpy as np

from autopilot.control import CONTROLLERS
from autopilot.control.trajectory import Trajectory
from autopilot.estimator import ESTIMATORS
from autopilot.flight_stack import NAN3, POSITION_DIVIDER, POSITION_PHASE, BatteryReading, FlightStack, GpsFix
from autopilot.geo import GeoPoint, geodetic_from_ned, ned_from_geodetic
from sim.battery import BatteryModel
from sim.flight_kernels import FLIGHTS, R_SIZE, SETPOINT_ARGS, trace_rows
from sim.link import BATTERY_EVERY_STEPS, BATTERY_PHASE, battery_due
from sim.physics import BAT_SIZE
from sim.scenario import Scenario
from sim.sensors import BaroReading
from sim.wind import Wind, WindSpec
from sim.world import PERIODS_AHEAD_MAX, World

from .connection import GcsError, mav
from .flight import ARM_NOT_BEFORE_S, ARM_RETRY_S, ARM_TIMEOUT_S
from .report import FlightTrace, RunData, tilt_deg

RECORD_EVERY = 5  # record every 5th 2 ms step: 100 Hz, the rate SITL logs at
GROUNDED_M = 0.05  # a disarmed vehicle this close to its start's height …
GROUNDED_M_S = 0.2  # … and this slow vertically has come down


def feed(world: World, stack: FlightStack) -> None:
    """One control period of what the sim link sends the autopilot: HIL_SENSOR (the baro when fresh),
    HIL_STATE_QUATERNION (to the truth estimator only), HIL_GPS when due, BATTERY_STATUS at its rate."""
    r = world.read_sensors()
    baro, fresh = world.read_baro()
    stack.on_sensors(world.t_s, r.gyro, r.accel, r.mag, baro.pressure_alt_m if fresh else math.nan)
    if stack.settings.estimator == 0:  # only the truth estimator reads it (SITL sends it anyway; an in-process run
        # has no GCS to switch EST_MODE, so the Mahony runs never need it)
        stack.on_truth(world.quaternion(), world.omega(), geodetic_from_ned(world.position_ned(), world.config.home),
                       world.velocity_ned())
    feed_samples(world, stack)


def feed_samples(world: World, stack: FlightStack) -> None:
    """`feed`'s HIL_GPS and BATTERY_STATUS, when this period carries them."""
    feed_gps(world, stack)
    b = world.battery
    if b is not None and battery_due(world.steps):
        feed_battery(b, stack)


def feed_gps(world: World, stack: FlightStack, ahead: int = 0) -> None:
    """`feed`'s HIL_GPS, when this period (or the one `ahead` periods on: `World.read_gps`) carries it."""
    steps = world.steps + ahead
    if world.gps_due(steps):
        g = world.read_gps(ahead)
        stack.on_gps(GpsFix(steps * world.config.dt_s, GeoPoint(g.lat_deg, g.lon_deg, g.alt_m), g.vel_ned_m_s,
                            g.eph_m, g.epv_m, g.fix_type, g.satellites))


def feed_battery(battery: BatteryModel, stack: FlightStack) -> None:
    """`feed`'s BATTERY_STATUS of the pack as it is (or was: `BatteryModel.at`)."""
    stack.on_battery(BatteryReading(battery.voltage_v, battery.current_a, battery.remaining_pct,
                                    battery.consumed_mah))


def _texts(result) -> str:
    return "; ".join(t.text for t in result.texts)


def _origin(home: GeoPoint | None) -> tuple[float, float, float]:
    """The flight stack's local origin as a record keeps it (`R_ORIGIN`; NaN: none yet)."""
    return (float(home.lat_deg), float(home.lon_deg), float(home.alt_m)) if home else NAN3


class Records:
    """A flight's 100 Hz records (`sim.flight_kernels.R_*`), a row each, written alike by the Python path
    (`append`) and the compiled steps (into `free`), and made the trace's rows by one compiled call (`rows`)."""

    def __init__(self, capacity: int):
        self.log = np.full((capacity, R_SIZE), math.nan)
        self.count = 0

    def append(self, world: World, stack: FlightStack, out) -> None:
        """The period just ended, as the compiled steps record theirs."""
        sp, home = stack.attitude_setpoint, stack.home
        self.log[self.count] = (world.t_s, *world.position_ned(), *world.quaternion(), *sp.eta_rad, *sp.body_z_ned,
                                *stack.position_ned, *(out.forces_n if out else (0.0, 0.0, 0.0)),
                                out.tilt_cmd_rad if out else 0.0, world.servo_rad,
                                *_origin(home))
        self.count += 1

    @property
    def free(self) -> np.ndarray:
        return self.log[self.count:]

    def rows(self, home: GeoPoint) -> np.ndarray:
        """`trace_rows`: about the plan's home."""
        return trace_rows(self.log[:self.count], home.lat_deg, home.lon_deg, home.alt_m)


def fly_mission_inprocess(sc: Scenario, controller: str, compiled: bool = True) -> tuple[RunData, float]:
    """The mission with no processes: the same World and autopilot code as SITL, in one loop. With
    `compiled`, runs of steps go to one compiled call each where they can (`sim.flight_kernels`: the same
    flight, bit for bit)."""
    from .scenario import inprocess_setup

    profile, registry, world, stack = inprocess_setup(sc)
    registry.settings.controller = CONTROLLERS.index(controller)
    registry.settings.estimator = ESTIMATORS.index(sc.estimator)
    items = sc.mission_items()
    checked = stack.commander.upload(mav.MAV_MISSION_TYPE_MISSION, items)
    if not checked.ok:
        raise GcsError(f"{sc.name}: mission refused: {checked.reason}")
    dt = world.config.dt_s
    records = Records(math.ceil(sc.duration_s / dt) // RECORD_EVERY + 2)  # a row every RECORD_EVERY steps
    reached, touchdowns, texts = [], [], []
    started, next_arm, airborne = False, ARM_NOT_BEFORE_S, False
    outbox, commander = stack.outbox, stack.commander
    steps = CompiledSteps(world, stack) if compiled and world.config.plant == "free" else None
    wall = time.perf_counter()
    while world.t_s < sc.duration_s:
        # the compiled steps stop before an arming attempt and before the steps that look for the end
        ran = steps.run(min(next_arm, sc.duration_s) if not started else sc.duration_s, records) \
            if steps is not None and not (started and airborne and not stack.armed) else 0
        if ran:
            out = stack.output
            if not steps.python_outer:
                touchdowns += steps.touchdowns
                airborne = airborne or not commander.landed
                continue
            stack.step_outer(dt)  # the last step's outer loops; its period has run (it does not feed them)
        else:
            feed(world, stack)
            out = stack.step(dt)
            stack.step_outer(dt)
            if not started and world.t_s >= next_arm:
                next_arm = world.t_s + ARM_RETRY_S
                armed = commander.arm()
                if armed.accepted:
                    began = commander.mission_start()
                    if not began.accepted:
                        raise GcsError(f"{sc.name}: MISSION_START refused: {_texts(began)}")
                    started = True
                elif world.t_s > ARM_TIMEOUT_S:
                    raise GcsError(f"{sc.name}: arming refused for {ARM_TIMEOUT_S:g} s: {_texts(armed)}")
            if out is None or not out.finite:  # as the MAVLink loop: motors idle, never a NaN to the plant
                world.step((0.0, 0.0, 0.0), 0.0)
            else:
                world.step(out.forces_n, out.tilt_cmd_rad)
        if out is not None and not out.finite:
            out = None
        if outbox.items_reached:  # the outbox fills at the commander's rate: most steps have nothing
            reached += [(world.t_s, seq) for seq in outbox.items_reached]
            outbox.items_reached.clear()
        if outbox.texts:
            texts += [(world.t_s, t.text) for t in outbox.texts]
            outbox.texts.clear()
        if ran:
            touchdowns += steps.touchdowns
        elif world.touchdown_unreported():
            touchdowns.append(world.take_touchdown())
        airborne = airborne or not commander.landed
        if world.steps % RECORD_EVERY == 0:
            records.append(world, stack, out)
        if started and airborne and not stack.armed and world.position_ned()[2] > -GROUNDED_M \
                and abs(world.velocity_ned()[2]) < GROUNDED_M_S:
            break  # disarmed at rest on the ground (a flight terminated in the air falls there first: its impact
            # counts)
    a = records.rows(world.config.home)
    speed_x = world.t_s / (time.perf_counter() - wall)
    t = a[:, 0]
    done = any(seq == items[-1].seq for _, seq in reached)
    trace = FlightTrace(t, a[:, 1:4], tilt_deg(a[:, 4:8]), reached, touchdowns,
                        done and airborne and not stack.armed and stack.commander.landed, (t, a[:, 14:17]), texts)
    series = {"forces_n": (t, a[:, 17:20]), "tilt_cmd": (t, a[:, 20]), "sim_tilt": (t, a[:, 21])}
    first = next((f for f in sc.faults if f.kind == "servo_stuck"), None)
    run = RunData(controller, t, np.degrees(a[:, 8:11]), np.degrees(a[:, 11:14]), "in-process sim truth", series,
                  first.t_s if first else None, first.angle_deg if first else None, trace)
    return run, speed_x


NO_BARO = (-1, 0.0, 0.0, 0.0, 0.0, 0.0)  # the kernel's barometer `samples` when none is fresh


class CompiledSteps:
    """Runs of a flight's steps in one call of the law's flight kernel each (`sim.flight_kernels`): the steps
    up to the next whose flight-stack or sensor work needs Python."""

    def __init__(self, world: World, stack: FlightStack):
        self.world, self.stack = world, stack
        self._touchdowns = np.zeros(PERIODS_AHEAD_MAX)  # at most one a period
        self._baro = np.zeros(3)  # the kernel's barometer sample (`BaroReading`'s fields)
        self._battery = np.zeros(BAT_SIZE)  # and the battery's state as a due BATTERY_STATUS reads it
        # placeholders of the types the kernel takes: no GPS fix in the call, its `loop` when the position loop's
        # steps are Python's
        self._no_fix = (-1, (0.0, 0.0, 0.0), False, 0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0)
        self._no_position = (False, 0, POSITION_DIVIDER, POSITION_PHASE, 0.0,
                             Trajectory(stack.limits).kernel_args(),
                             stack.position_controller.kernel_args())
        self._gps = (world.gps.truth_ring, world.gps.truth_count)
        self.python_outer = False  # whether the last run's last step waits for `FlightStack.step_outer`
        self.touchdowns: list[float] = []  # the last run's touchdowns (vertical speed)

    def run(self, before_s: float, records: Records) -> int:
        """The coming steps that start before `before_s`, as far as one call takes them, their 100 Hz records
        in `records` (a last step's whose outer loops are Python's, `python_outer`, is the caller's to record).
        The steps run; 0 when the next needs the Python path."""
        world, stack = self.world, self.stack
        inputs = stack.flight_inputs()
        kernel = FLIGHTS.get(stack.controller.name) if inputs is not None else None
        if kernel is None:
            return 0
        w, dt = world.steps, world.config.dt_s
        position = stack.position_inputs(dt)
        count, python_outer = stack.steps_to_outer_python(position is not None), True
        every = world.gps_every
        fix_at = -w % every  # the coming GPS fix's step (0: this one), read ahead when its truth is in
        fix_ahead = stack.home is not None and fix_at <= world.gps.noise.gps_delay_steps
        if fix_at < count and not fix_ahead:
            if fix_at == 0:
                count = 1  # the flight stack's outer loops fuse the fix
            else:
                count, python_outer = fix_at, False
        battery = world.battery  # and the battery's status, read by the call as the step it is due in begins
        battery_at = (BATTERY_PHASE - w) % BATTERY_EVERY_STEPS if battery is not None else -1
        most = min(fix_at + every, battery_at + BATTERY_EVERY_STEPS if battery is not None else count)
        if most < count:  # one fix and one battery status a call
            count, python_outer = most, False
        while count and (w + count - 1) * dt >= before_s:
            count, python_outer = count - 1, False
        at, most = world.baro_fresh_within(count)
        if most < count:
            count, python_outer = most, False
        ahead = world.periods_ahead(count, True) if count else None
        if ahead is None:
            return 0
        ran, world_args, draws, imu = ahead
        python_outer = python_outer and ran == count
        gps_accel_ned, fix = stack.gps_accel_ned, self._no_fix
        if fix_at < ran:  # the fix of that step, read and given to the flight stack now; the call fuses it
            feed_gps(world, stack, fix_at)
        home = stack.home  # (the first fix sets it)
        if fix_at < ran:
            given = stack.gps
            fuse = home is not None and given.fix_type >= 3  # as `FlightStack._estimate_position` would
            fix = (fix_at, stack.gps_accel_ned, fuse, float(given.time_s),
                   ned_from_geodetic(given.point, home) if fuse else (0.0, 0.0, 0.0),
                   tuple(map(float, given.velocity_ned_m_s)), float(given.eph_m), float(given.epv_m))
        (mahony, weight, prediction, armed, moves), (position_ned, velocity_ned), sp, law = inputs
        state = (mahony, gps_accel_ned, weight, prediction, armed, moves, python_outer, RECORD_EVERY,
                 position_ned, velocity_ned, _origin(home),
                 battery_at if battery_at < ran else -1)
        baro = (at, *world.baro_sample_args()) if 0 <= at < ran else NO_BARO
        samples = (*baro, stack.position_estimator.measurement_args(), *fix)
        loop = (True, stack.steps + 1, POSITION_DIVIDER, POSITION_PHASE, *position) if position is not None \
            else self._no_position
        out = (self._touchdowns, records.free, self._baro, self._battery)
        result, before, run, sample, eta, omega, q = kernel.call(
            ran, w, world_args, draws, imu, self._gps, state, samples, loop, out, sp,
            *law[SETPOINT_ARGS[stack.controller.name]:])
        if fix_at < ran and not (python_outer and fix_at == ran - 1):
            stack.gps_fused()  # (a fix it could not fuse: as `step_outer` drops it)
        position_ned, velocity_ned, sp, trajectory, controller, position_sp, positioned, touched, recorded, fused = run
        world.end_periods(ran)
        records.count += recorded
        if 0 <= battery_at < ran:
            feed_battery(battery.at(self._battery), stack)  # read at once: the buffer is the next call's
        baro_alt_m = math.nan
        if baro is not NO_BARO:
            reading = BaroReading(*self._baro.tolist())
            world.baro_taken(w + at, reading)
            if at == ran - 1 and not fused:
                baro_alt_m = reading.pressure_alt_m
        stack.take_flight(ran, (w + ran - 1) * dt, result, before, sp, sample, eta, omega, q, position_ned,
                          velocity_ned, baro_alt_m, positioned)
        if positioned:
            stack.take_position(trajectory, controller, position_sp)
        self.python_outer = python_outer
        self.touchdowns = self._touchdowns[:touched].tolist() if touched else []
        return ran


def warm_up() -> None:
    """Compile (or load) every law's flight kernel with the argument types `CompiledSteps` passes (`./run` does it
    at install): one compiled step of each law on a fresh free-plant World, after the Python path's first; and
    the wind's gusts (`sim.wind.gust_periods`)."""
    from autopilot.control import WARM_UP_AIRFRAMES, load_profile
    from autopilot.params import Settings
    from sim.world import WorldConfig

    for name, airframe in WARM_UP_AIRFRAMES.items():
        profile = load_profile(airframe)
        world, stack = World(profile.airframe, WorldConfig(plant="free")), FlightStack(profile, Settings())
        stack.settings.controller, stack.settings.estimator = CONTROLLERS.index(name), ESTIMATORS.index("mahony")
        feed(world, stack)
        stack.step(world.config.dt_s)
        stack.step_outer(world.config.dt_s)
        world.step((0.0, 0.0, 0.0), 0.0)
        records = Records(1)
        CompiledSteps(world, stack).run(math.inf, records)
        records.rows(world.config.home)
    Wind(WindSpec(gust_std_m_s=1.0)).advance(0.002)
