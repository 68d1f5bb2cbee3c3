"""Flight scenarios: a mission flown by the whole autopilot on the free plant, in-process or over MAVLink.

In-process (`tri-gcs scenario run --inprocess`): a `sim.World` feeds a `FlightStack` every 2 ms (`feed`,
the sim link's messages without the sockets); the mission goes in with the commander's own upload, then
arm and MISSION_START, and the run ends when the vehicle has landed and disarmed, or at `duration_s`.

SITL (the default): the scenario runner's processes, and this module's `fly_mission` does what a ground
station does: the mission protocol (MISSION_COUNT, a MISSION_ITEM_INT per MISSION_REQUEST_INT, MISSION_ACK),
COMPONENT_ARM_DISARM, MAV_CMD_MISSION_START, then it watches the telemetry (sim time) until the heartbeat
says disarmed after the vehicle was in the air. MISSION_ITEM_REACHED carries no time: it is stamped with
the telemetry's sim time as it arrives, for the report's cruise window.
"""
from __future__ import annotations

import math
import time

import numpy as np

from autopilot.control import CONTROLLERS
from autopilot.control.position import target_attitude
from autopilot.estimator import ESTIMATORS
from autopilot.flight.mission import MissionItem
from autopilot.flight_stack import BatteryReading, FlightStack, GpsFix
from autopilot.geo import GeoPoint, geodetic_from_ned, ned_from_geodetic
from sim.link import battery_due
from sim.scenario import Scenario
from sim.world import World

from .connection import GcsClient, GcsError, mav
from .inject import schedule
from .report import FlightTrace, RunData, tilt_deg

RECORD_EVERY = 5  # record every 5th 2 ms step: 100 Hz, the rate SITL logs at
GROUNDED_M = 0.05  # a disarmed vehicle this close to its start's height …
GROUNDED_M_S = 0.2  # … and this slow vertically has come down
ARM_RETRY_S = 0.5  # pre-arm checks wait for the estimators to converge: retry this often (sim time)
ARM_NOT_BEFORE_S = 5.0  # sim time: the attitude filter settles first (pre-arm passes before it has)
ARM_TIMEOUT_S = 30.0  # … for this long (SITL: wall time until SYS_STATUS says armable)
FLIGHT_STREAMS = (mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                  mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE)
IN_AIR_STATES = (mav.MAV_LANDED_STATE_IN_AIR, mav.MAV_LANDED_STATE_TAKEOFF, mav.MAV_LANDED_STATE_LANDING)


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
    if world.gps_due():
        g = world.read_gps()
        stack.on_gps(GpsFix(world.t_s, GeoPoint(g.lat_deg, g.lon_deg, g.alt_m), g.vel_ned_m_s, g.eph_m, g.epv_m,
                            g.fix_type, g.satellites))
    b = world.battery
    if b is not None and battery_due(world.steps):
        stack.on_battery(BatteryReading(b.voltage_v, b.current_a, b.remaining_pct, b.consumed_mah))


def _estimate_in(stack: FlightStack, home: GeoPoint) -> tuple[float, float, float]:
    """The autopilot's position about `home` (the plan's), through the geodetic point it would report
    in GLOBAL_POSITION_INT: its own NED origin is its first GPS fix, not the sim's home."""
    if stack.home is None:
        return math.nan, math.nan, math.nan
    return ned_from_geodetic(geodetic_from_ned(stack.position_ned, stack.home), home)


def _texts(result) -> str:
    return "; ".join(t.text for t in result.texts)


def fly_mission_inprocess(sc: Scenario, controller: str) -> tuple[RunData, float]:
    """The mission with no processes: the same World and autopilot code as SITL, in one loop."""
    from .scenario import inprocess_setup

    profile, registry, world, stack = inprocess_setup(sc)
    registry.settings.controller = CONTROLLERS.index(controller)
    registry.settings.estimator = ESTIMATORS.index(sc.estimator)
    items = sc.mission_items()
    checked = stack.commander.upload(mav.MAV_MISSION_TYPE_MISSION, items)
    if not checked.ok:
        raise GcsError(f"{sc.name}: mission refused: {checked.reason}")
    dt = world.config.dt_s
    rows, reached, touchdowns, texts = [], [], [], []
    started, next_arm, airborne = False, ARM_NOT_BEFORE_S, False
    outbox, commander = stack.outbox, stack.commander
    wall = time.perf_counter()
    while world.t_s < sc.duration_s:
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
            out = None
            world.step((0.0, 0.0, 0.0), 0.0)
        else:
            world.step(out.forces_n, out.tilt_cmd_rad)
        if outbox.items_reached:  # the outbox fills at the commander's rate: most steps have nothing
            reached += [(world.t_s, seq) for seq in outbox.items_reached]
            outbox.items_reached.clear()
        if outbox.texts:
            texts += [(world.t_s, t.text) for t in outbox.texts]
            outbox.texts.clear()
        if world.touchdown_unreported():
            touchdowns.append(world.take_touchdown())
        airborne = airborne or not commander.landed
        if world.steps % RECORD_EVERY == 0:
            sp = stack.attitude_setpoint
            rows.append((world.t_s, *world.position_ned(), *world.quaternion(), *world.eta(), *target_attitude(sp),
                         *_estimate_in(stack, world.config.home), *(out.forces_n if out else (0.0, 0.0, 0.0)),
                         math.degrees(out.tilt_cmd_rad) if out else 0.0, math.degrees(world.servo_rad)))
        if started and airborne and not stack.armed and world.position_ned()[2] > -GROUNDED_M \
                and abs(world.velocity_ned()[2]) < GROUNDED_M_S:
            break  # disarmed at rest on the ground (a flight terminated in the air falls there first: its impact counts)
    speed_x = world.t_s / (time.perf_counter() - wall)
    a = np.array(rows)
    t = a[:, 0]
    done = any(seq == items[-1].seq for _, seq in reached)
    trace = FlightTrace(t, a[:, 1:4], tilt_deg(a[:, 4:8]), reached, touchdowns,
                        done and airborne and not stack.armed and stack.commander.landed, (t, a[:, 14:17]), texts)
    series = {"forces_n": (t, a[:, 17:20]), "tilt_cmd": (t, a[:, 20]), "sim_tilt": (t, a[:, 21])}
    first = next((f for f in sc.faults if f.kind == "servo_stuck"), None)
    run = RunData(controller, t, np.degrees(a[:, 8:11]), np.degrees(a[:, 11:14]), "in-process sim truth", series,
                  first.t_s if first else None, first.angle_deg if first else None, trace)
    return run, speed_x


def upload_mission(client: GcsClient, items: list[MissionItem], timeout_s: float = 2.0, retries: int = 2,
                   mission_type: int = mav.MAV_MISSION_TYPE_MISSION) -> None:
    """The MAVLink mission upload, as QGroundControl does it: MISSION_COUNT, then each MISSION_REQUEST_INT
    (or the older MISSION_REQUEST) answered with its MISSION_ITEM_INT, until MISSION_ACK. `mission_type`:
    the mission, its geofence or its rally points (the same protocol)."""
    count_sent = 0
    client.mav.mission_count_send(client.target_system, client.target_component, len(items), mission_type)
    mark = len(client.statustexts)
    while True:
        msg = client.wait(lambda m: m.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK")
                          and getattr(m, "mission_type", 0) == mission_type, timeout_s)
        if msg is None:
            if count_sent >= retries:
                raise GcsError(f"mission upload: no answer to MISSION_COUNT after {retries + 1} tries")
            count_sent += 1
            client.mav.mission_count_send(client.target_system, client.target_component, len(items), mission_type)
            continue
        if msg.get_type() == "MISSION_ACK":
            if msg.type != mav.MAV_MISSION_ACCEPTED:
                name = mav.enums["MAV_MISSION_RESULT"][msg.type].name if msg.type in mav.enums["MAV_MISSION_RESULT"] \
                    else str(msg.type)
                why = "; ".join(client.statustexts[mark:])
                raise GcsError(f"mission upload refused: {name}{': ' + why if why else ''}")
            return
        if not 0 <= msg.seq < len(items):
            raise GcsError(f"mission upload: the vehicle asked for item {msg.seq} of {len(items)}")
        it = items[msg.seq]
        client.mav.mission_item_int_send(client.target_system, client.target_component, it.seq, it.frame, it.command,
                                         it.current, it.autocontinue, it.param1, it.param2, it.param3, it.param4,
                                         it.x, it.y, it.z, mission_type)


def fly_mission(client: GcsClient, sc: Scenario, items_reached: list, progress=None,
                wall_timeout_s: float | None = None) -> float:
    """Send the scenario's faults ahead for their sim times; upload, arm, MISSION_START; wait until landed and
    disarmed (or duration_s). `items_reached` gets (sim time, seq) per MISSION_ITEM_REACHED. Returns sim speed ×."""
    for msg_id in FLIGHT_STREAMS:
        if client.set_message_rate(msg_id, 10.0 if msg_id == mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE else 100.0) \
                != mav.MAV_RESULT_ACCEPTED:
            raise GcsError(f"autopilot refused to stream message {msg_id}")
    state = {"armed": False, "in_air": False}

    def watch(msg):
        kind = msg.get_type()
        if kind == "MISSION_ITEM_REACHED":
            items_reached.append((client.sim_time_s, msg.seq))
        elif kind == "HEARTBEAT" and msg.get_srcComponent() == client.target_component:
            state["armed"] = bool(msg.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
        elif kind == "EXTENDED_SYS_STATE":
            state["in_air"] |= msg.landed_state in IN_AIR_STATES

    client.listeners.append(watch)
    if sc.faults:
        _, reason = client.param_set("SYS_FAILURE_EN", 1)
        if reason:
            raise GcsError(f"SYS_FAILURE_EN refused: {reason}")
    schedule(client, sc.faults)
    upload_mission(client, sc.mission_items())
    deadline = time.monotonic() + (wall_timeout_s or max(120.0, sc.duration_s * 5))
    if not client.wait_sim_time(ARM_NOT_BEFORE_S, max(1.0, deadline - time.monotonic())):
        raise GcsError(f"the vehicle's clock did not reach t={ARM_NOT_BEFORE_S:g}s")
    client.wait_armable(ARM_TIMEOUT_S)
    armed = client.arm(True)
    if not armed.accepted:
        raise GcsError(f"arming refused: {armed.describe()}")
    started = client.command(mav.MAV_CMD_MISSION_START, (0, 0))
    if not started.accepted:
        raise GcsError(f"MISSION_START refused: {started.describe()}")
    start_wall, start_sim, next_report = time.monotonic(), client.sim_time_s, 0.0
    while client.sim_time_s < sc.duration_s and not (state["in_air"] and not state["armed"]):
        if time.monotonic() > deadline:
            raise GcsError(f"mission did not end by t={sc.duration_s:g}s (at {client.sim_time_s:.2f}s)")
        client.pump(0.05)
        if progress and client.sim_time_s >= next_report:
            progress(client.sim_time_s)
            next_report = client.sim_time_s + 5.0
    wall = time.monotonic() - start_wall
    client.listeners.remove(watch)
    if state["armed"]:
        client.arm(False)
    return (client.sim_time_s - start_sim) / wall if wall > 0 else 0.0

