"""Flight scenarios over MAVLink: a mission flown by the whole autopilot on the free plant, in SITL.

The scenario runner's processes, and this module's `fly_mission` does what a ground station does: the mission
protocol (MISSION_COUNT, a MISSION_ITEM_INT per MISSION_REQUEST_INT, MISSION_ACK), COMPONENT_ARM_DISARM,
MAV_CMD_MISSION_START, then it watches the telemetry (sim time) until the heartbeat says disarmed after the
vehicle was in the air. MISSION_ITEM_REACHED carries no time: it is stamped with the telemetry's sim time as it
arrives, for the report's cruise window. The same flight without processes: `gcs_tools.flight_inprocess`.
"""
from __future__ import annotations

import time

from autopilot.flight.mission import MissionItem
from sim.scenario import Scenario

from .connection import GcsClient, GcsError, mav
from .inject import schedule

ARM_NOT_BEFORE_S = 5.0  # sim time: the attitude filter settles first (pre-arm passes before it has)
ARM_RETRY_S = 0.5  # pre-arm checks wait for the estimators to converge: retry this often (sim time)
ARM_TIMEOUT_S = 30.0  # … for this long (SITL: wall time of the attempts)
FLIGHT_STREAMS = (mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                  mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE)
IN_AIR_STATES = (mav.MAV_LANDED_STATE_IN_AIR, mav.MAV_LANDED_STATE_TAKEOFF, mav.MAV_LANDED_STATE_LANDING)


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
    # arming on the in-process run's sim-time grid, not on SYS_STATUS's armable bit (1 Hz of wall time: in a fast
    # lockstep tens of sim seconds after the checks passed), so a fault scheduled for a sim time meets the mission
    # where it does in-process
    armed = client.arm_when_ready(min(ARM_TIMEOUT_S, max(1.0, deadline - time.monotonic())), ARM_NOT_BEFORE_S,
                                  ARM_RETRY_S)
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

