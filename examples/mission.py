"""Fly a mission with plain pymavlink: upload it with MISSION_ITEM_INT, arm, MAV_CMD_MISSION_START,
print each MISSION_ITEM_REACHED, and end landed and disarmed.

Start a flyable pair first (after `source .venv/bin/activate`):
    tri-sim --plant free --airframe tri1
    tri-autopilot --airframe tri1
then: python examples/mission.py            (it listens where the autopilot sends: udpin:0.0.0.0:14550)

Modes with pymavlink: `conn.set_mode('AUTO')` picks ArduCopter's numbers for this vehicle and means
POSCTL here. Use the mode-free commands (MISSION_START, NAV_TAKEOFF, NAV_LAND, NAV_RETURN_TO_LAUNCH) or
DO_SET_MODE with PX4's numbers: param1 = 1 (custom), param2 = main mode, param3 = sub mode — 4/4 mission,
4/3 hold, 4/5 return, 4/6 land, 3/0 position. Every mode change is confirmed by a STATUSTEXT "mode: …".
"""
import math
import os
import sys
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

mav = mavutil.mavlink
EARTH_RADIUS_M = 6378137.0


def offset(home_lat_deg: float, home_lon_deg: float, north_m: float, east_m: float) -> tuple[int, int]:
    """degE7 of a point north/east of home (flat earth, as the autopilot's local frame)."""
    lat = home_lat_deg + math.degrees(north_m / EARTH_RADIUS_M)
    lon = home_lon_deg + math.degrees(east_m / (EARTH_RADIUS_M * math.cos(math.radians(home_lat_deg))))
    return int(round(lat * 1e7)), int(round(lon * 1e7))


def square(home_lat_deg, home_lon_deg, side_m=10.0, alt_m=5.0):
    """(command, frame, param1..4, x, y, z): take off, a square, land where it started."""
    items = [(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, *offset(home_lat_deg, home_lon_deg, 0, 0), alt_m),
             (mav.MAV_CMD_DO_CHANGE_SPEED, 1, 3.0, -1, 0, 0, 0, 0)]
    for north, east in ((side_m, 0), (side_m, side_m), (0, side_m), (0, 0)):
        items.append((mav.MAV_CMD_NAV_WAYPOINT, 0, 1.0, 0, math.nan, *offset(home_lat_deg, home_lon_deg, north, east),
                      alt_m))
    items.append((mav.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, *offset(home_lat_deg, home_lon_deg, 0, 0), 0))
    return items


def upload(conn, items) -> str:
    conn.mav.mission_count_send(1, 1, len(items), mav.MAV_MISSION_TYPE_MISSION)
    while True:
        msg = conn.recv_match(type=["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], blocking=True, timeout=5)
        if msg is None:
            return "no answer to the upload"
        if msg.get_type() == "MISSION_ACK":
            return mav.enums["MAV_MISSION_RESULT"][msg.type].name
        command, p1, p2, p3, p4, x, y, z = items[msg.seq]
        frame = mav.MAV_FRAME_MISSION if command == mav.MAV_CMD_DO_CHANGE_SPEED else \
            mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
        conn.mav.mission_item_int_send(1, 1, msg.seq, frame, command, 0, 1, p1, p2, p3, p4, x, y, z,
                                       mav.MAV_MISSION_TYPE_MISSION)


def result_name(conn, command) -> str:
    ack = conn.recv_match(type="COMMAND_ACK", condition=f"COMMAND_ACK.command=={command}", blocking=True, timeout=5)
    return "no answer within 5 s" if ack is None else mav.enums["MAV_RESULT"][ack.result].name


def main(endpoint="udpin:0.0.0.0:14550", timeout_s=300.0) -> int:
    conn = mavutil.mavlink_connection(endpoint, source_system=255)
    if conn.wait_heartbeat(timeout=10) is None:
        print(f"no heartbeat on {endpoint} within 10 s: start tri-sim and tri-autopilot first", file=sys.stderr)
        return 1
    home = conn.recv_match(type="HOME_POSITION", blocking=True, timeout=20)
    if home is None:
        print("no HOME_POSITION (no GPS fix yet?)", file=sys.stderr)
        return 1
    items = square(home.latitude * 1e-7, home.longitude * 1e-7)
    print("upload:", upload(conn, items))
    conn.recv_match(type="SYS_STATUS", blocking=True, timeout=20,  # pre-arm checks passed (the bit MAVSDK reads)
                    condition=f"SYS_STATUS.onboard_control_sensors_health & {mav.MAV_SYS_STATUS_PREARM_CHECK}")
    conn.mav.command_long_send(1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    print("arm:", result_name(conn, mav.MAV_CMD_COMPONENT_ARM_DISARM))
    conn.mav.command_long_send(1, 1, mav.MAV_CMD_MISSION_START, 0, 0, 0, 0, 0, 0, 0, 0)
    print("mission start:", result_name(conn, mav.MAV_CMD_MISSION_START))
    was_armed, deadline = True, time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        msg = conn.recv_match(type=["MISSION_ITEM_REACHED", "HEARTBEAT", "STATUSTEXT"], blocking=True, timeout=1)
        if msg is None:
            continue
        if msg.get_type() == "MISSION_ITEM_REACHED":
            print(f"reached item {msg.seq} of {len(items)}")
        elif msg.get_type() == "STATUSTEXT":
            print(f"vehicle: {msg.text}")
        elif msg.get_srcComponent() == 1:
            armed = bool(msg.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
            if was_armed and not armed:
                print("landed and disarmed")
                return 0
            was_armed = armed
    print("the mission did not end within the time allowed", file=sys.stderr)
    return 1


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:]))
