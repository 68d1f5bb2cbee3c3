"""Fly an attitude set-point sequence with SET_ATTITUDE_TARGET, stick the tail servo, watch.

Start the vehicle first (two terminals, after `source .venv/bin/activate`):
    tri-sim --realtime          # the tri1 stand: gravity on the pivot, real motors and servo
    tri-autopilot --realtime    # tri1's default: the relaxed-hover FTC (ftc_relaxed)
then: python examples/fly_and_inject.py  (it listens where the autopilot sends: udpin:0.0.0.0:14550)
Roll and pitch follow the sequence; once the servo sticks, yaw spins up (no allocation can hold it, see
docs/physics.md §3) while roll and pitch are kept. The script disarms the vehicle when it ends.
"""
import math
import os
import sys
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

mav = mavutil.mavlink


def quaternion(roll_deg, pitch_deg, yaw_deg):
    r, p, y = (math.radians(a) / 2 for a in (roll_deg, pitch_deg, yaw_deg))
    return [math.cos(r) * math.cos(p) * math.cos(y) + math.sin(r) * math.sin(p) * math.sin(y),
            math.sin(r) * math.cos(p) * math.cos(y) - math.cos(r) * math.sin(p) * math.sin(y),
            math.cos(r) * math.sin(p) * math.cos(y) + math.sin(r) * math.cos(p) * math.sin(y),
            math.cos(r) * math.cos(p) * math.sin(y) - math.sin(r) * math.sin(p) * math.cos(y)]


def command(conn, command_id, *params) -> str:
    """COMMAND_LONG as the MAVLink command protocol sends it: re-sent with the confirmation counted up when no
    ACK comes within a second (UDP may lose either), three tries. The MAV_RESULT by name, or a note."""
    params = (list(params) + [0.0] * 7)[:7]
    for confirmation in range(3):
        conn.mav.command_long_send(1, 1, command_id, confirmation, *params)
        ack = conn.recv_match(type="COMMAND_ACK", condition=f"COMMAND_ACK.command=={command_id}", blocking=True,
                              timeout=1)
        if ack is not None:
            return mav.enums["MAV_RESULT"][ack.result].name
    return "no answer to 3 tries"


def main(endpoint="udpin:0.0.0.0:14550"):
    conn = mavutil.mavlink_connection(endpoint, source_system=255)
    if conn.wait_heartbeat(timeout=10) is None:
        raise SystemExit(f"no heartbeat on {endpoint} within 10 s: start tri-sim and tri-autopilot first")
    print(f"connected to system {conn.target_system}")
    conn.recv_match(type="SYS_STATUS", blocking=True, timeout=5,  # pre-arm checks passed (the bit MAVSDK reads)
                    condition=f"SYS_STATUS.onboard_control_sensors_health & {mav.MAV_SYS_STATUS_PREARM_CHECK}")
    print("arm:", command(conn, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1))
    try:
        fly(conn)
    finally:
        print("disarm:", command(conn, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0))


def fly(conn):
    conn.mav.param_set_send(1, 1, b"SYS_FAILURE_EN", 1, mav.MAV_PARAM_TYPE_INT32)
    conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=3)
    sequence = [(0, 0, 0), (10, 0, 0), (0, 5, 0), (0, 0, 20), (0, 0, 0)]
    for i, target in enumerate(sequence):
        conn.mav.set_attitude_target_send(0, 1, 1, mav.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE,
                                          quaternion(*target), 0, 0, 0, 0)
        if i == 3:  # stick the tail servo at −2.5° mid-flight
            conn.mav.param_set_send(1, 1, b"SIM_SRV_STK_DEG", -2.5, mav.MAV_PARAM_TYPE_REAL32)
            conn.mav.param_set_send(1, 1, b"SIM_SRV_STK_EN", 1, mav.MAV_PARAM_TYPE_INT32)
            time.sleep(0.2)
            print("inject servo stuck:", command(conn, mav.MAV_CMD_INJECT_FAILURE, mav.FAILURE_UNIT_SYSTEM_SERVO,
                                                 mav.FAILURE_TYPE_STUCK, 1))
        end = time.monotonic() + 3.0
        att = None
        while time.monotonic() < end:
            att = conn.recv_match(type="ATTITUDE", blocking=True, timeout=1) or att
        if att is None:
            raise SystemExit("no ATTITUDE from the vehicle: is tri-autopilot running and sending to this port?")
        print(f"target {target} -> roll {math.degrees(att.roll):6.2f} pitch {math.degrees(att.pitch):6.2f} "
              f"yaw {math.degrees(att.yaw):6.2f} deg at t={att.time_boot_ms / 1000:.1f}s")


if __name__ == "__main__":
    main(*sys.argv[1:])
