"""Telemetry: the messages each stream sends, built from the autopilot's state (DESIGN §6, §10).

What QGroundControl's fly view and MAVSDK's Telemetry plugin read: attitude, position (global and
local), GPS, VFR_HUD, altitude, landed state, home, battery, set-points, estimator and mission status.
Functions of the `Autopilot` (and its `FlightStack`) that read it and change nothing of it (`fill_state` writes the
array it is given); the server decides when each one goes out.
"""
from __future__ import annotations

import math

import numpy as np

from .. import stream_kernels
from ..control.model import euler_to_quat
from ..control.position import target_attitude
from ..fastlink import Outgoing, layout_for
from ..geo import geodetic_from_ned
from ..mavio import clamp_int16, mav
from ..stream_kernels import S_HAS_OUTPUT, S_OUTPUTS_ON, S_TRUTH
from .standard_modes import CURRENT_MODE, CURRENT_MODE_HZ

M = mav
# the streams a log records at up to 500 Hz: ATTITUDE_QUATERNION packed from its values with no pymavlink message
# made; the others' fields worked out by `stream_kernels` (`fill_state`, `_rows_builder`), which also frames them
# for the server's stream ticks
ATTITUDE_QUATERNION = layout_for(M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION)
NO_OFFSET_Q = (0, 0, 0, 0)  # the extension field's default
DEFAULT_STREAMS_HZ = {
    M.MAVLINK_MSG_ID_ATTITUDE: 50.0,
    M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 50.0,
    M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 50.0,
    M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT: 50.0,  # lambda1, lambda2, s_norm, tilt_cmd, sim_tilt
    M.MAVLINK_MSG_ID_DEBUG_VECT: 50.0,  # "forces_n": the controller's f1, f2, f3 (signed, N)
    M.MAVLINK_MSG_ID_ATTITUDE_TARGET: 0.0,
    M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION: 0.0,  # the sim's truth, relayed for logging
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 10.0,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 10.0,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: 2.0,
    M.MAVLINK_MSG_ID_VFR_HUD: 4.0,
    M.MAVLINK_MSG_ID_ALTITUDE: 4.0,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 2.0,
    M.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: 1.0,
    M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 0.0,
    M.MAVLINK_MSG_ID_ESTIMATOR_STATUS: 1.0,
    M.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
    CURRENT_MODE.id: CURRENT_MODE_HZ,  # hand-packed (standard_modes.py); also sent on every mode change
}
SENSORS = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL | M.MAV_SYS_STATUS_SENSOR_3D_MAG
           | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
           | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
           | M.MAV_SYS_STATUS_SENSOR_GPS | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
           | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL | M.MAV_SYS_STATUS_SENSOR_BATTERY
           | M.MAV_SYS_STATUS_PREARM_CHECK)
IMU_SENSORS = M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL | M.MAV_SYS_STATUS_SENSOR_3D_MAG
FIX_NONE = 0


def _i32(x: float) -> int:
    return max(-2**31, min(2**31 - 1, int(round(x))))


def sys_status(ap, fence_stored: bool):
    """Sensor bits as MAVSDK judges health by them (DESIGN §10): GPS healthy = a usable global position,
    PREARM_CHECK healthy = armable. The geofence bit is healthy unless breached (MAVProxy announces
    'fence breach' when it is missing); present and enabled once a fence is stored."""
    stack = ap.stack
    health = SENSORS | M.MAV_SYS_STATUS_GEOFENCE
    if ap.failsafe:
        health &= ~IMU_SENSORS
    if not stack.position_valid() or stack.home is None:
        health &= ~M.MAV_SYS_STATUS_SENSOR_GPS
    if stack.gps is None or stack.gps.fix_type < 3:
        health &= ~M.MAV_SYS_STATUS_SENSOR_GPS
    if stack.commander.prearm_failure() is not None or ap.failsafe:
        health &= ~M.MAV_SYS_STATUS_PREARM_CHECK
    if stack.status is not None and stack.status.failsafe and "fence" in stack.status.failsafe:
        health &= ~M.MAV_SYS_STATUS_GEOFENCE
    fence = M.MAV_SYS_STATUS_GEOFENCE if fence_stored else 0
    battery = stack.battery
    voltage_mv = int(battery.voltage_v * 1000) if battery else 0xFFFF
    current_ca = int(battery.current_a * 100) if battery else -1
    remaining = int(battery.remaining_pct) if battery else -1
    return M.MAVLink_sys_status_message(SENSORS | fence, SENSORS | fence, health, min(1000, int(ap.load_permille)),
                                        voltage_mv, current_ca, remaining, 0, min(65535, ap.server.bad_datagrams()),
                                        min(65535, ap.failsafe_count), 0, 0, 0)


def heartbeat(ap):
    from ..flight.modes import base_mode

    stack = ap.stack
    if ap.failsafe:
        state = M.MAV_STATE_CRITICAL
    else:
        state = M.MAV_STATE_ACTIVE if stack.armed else M.MAV_STATE_STANDBY
    return M.MAVLink_heartbeat_message(M.MAV_TYPE_TRICOPTER, M.MAV_AUTOPILOT_GENERIC, base_mode(stack.mode, stack.armed),
                                       int(stack.mode), state, 3)


def home_position(ap):
    stack = ap.stack
    if stack.home is None:
        return None
    h = stack.home
    return M.MAVLink_home_position_message(_i32(h.lat_deg * 1e7), _i32(h.lon_deg * 1e7), _i32(h.alt_m * 1000), 0.0,
                                           0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, ap.time_usec())


def extended_sys_state(ap):
    status = ap.stack.status
    landed = status.landed_state if status is not None else M.MAV_LANDED_STATE_ON_GROUND
    return M.MAVLink_extended_sys_state_message(M.MAV_VTOL_STATE_UNDEFINED, landed)


def mission_current(ap):
    mc = ap.stack.commander.navigator.mission_current
    return M.MAVLink_mission_current_message(mc.seq, mc.total, mc.mission_state, mc.mission_mode)


def stream_messages(ap, msg_id: int) -> list:
    """The messages of one stream now (empty when there is nothing to say yet)."""
    builder = _BUILDERS.get(msg_id)
    if builder is None:
        return []
    out = builder(ap)
    if out is None:
        return []
    return out if isinstance(out, list) else [out]


def _t_ms(ap) -> int:
    return (ap.sensor_time_usec or 0) // 1000 & 0xFFFFFFFF


def fill_state(ap, state: np.ndarray) -> None:
    """What the logged streams say, into `stream_kernels`' state array: the fields of each are worked out from it
    by `stream_kernels.stream_rows`, for the compiled framer and for `stream_messages` alike. (One slice assigned
    from one tuple: a dozen small assignments cost more than the framing.)"""
    s, out, af = ap.stack, ap.output, ap.profile.airframe
    sp = s.attitude_setpoint
    law = (1.0, *out.forces_n, out.tilt_cmd_rad, *out.lambda_hat, *out.sliding) if out is not None else _NO_OUTPUT
    state[:S_TRUTH] = (ap.sensor_time_usec or 0, *s.eta, *s.omega, *law, ap.armed and not ap.failsafe, af.f_max_n,
                       math.radians(af.tilt_max_deg), *euler_to_quat(target_attitude(sp)),
                       sp.thrust_n / (3 * af.f_max_n), ap.sim_tilt_deg is not None, ap.sim_tilt_deg or 0.0,
                       ap.truth_fields is not None)
    if ap.truth_fields is not None:
        state[S_TRUTH:] = ap.truth_fields


_NO_OUTPUT = (0.0,) * (S_OUTPUTS_ON - S_HAS_OUTPUT)  # S_HAS_OUTPUT 0, the law's slots zero


def _rows_builder(kind: int):
    """The builder of a stream `stream_kernels` frames: its messages from the rows the kernel works out."""
    layout = stream_kernels.LAYOUTS[kind]

    def build(ap) -> list:
        state, rows = np.zeros(stream_kernels.S_SIZE), np.zeros((stream_kernels.MAX_ROWS, stream_kernels.ROW_WIDTH))
        fill_state(ap, state)
        count = stream_kernels.rows_of(state, kind, rows)
        return [Outgoing(layout, stream_kernels.wire_values(kind, rows[r]), wire=True) for r in range(count)]

    return build


def _attitude_quaternion(ap):
    s = ap.stack
    return Outgoing(ATTITUDE_QUATERNION, (_t_ms(ap), *euler_to_quat(s.eta), *s.omega, NO_OFFSET_Q))


def _global_position(ap):
    s = ap.stack
    if s.home is None:
        return None
    p = geodetic_from_ned(s.position_ned, s.home)
    v = s.velocity_ned
    heading = int(round(math.degrees(s.eta[2]) % 360.0 * 100)) % 36000
    return M.MAVLink_global_position_int_message(_t_ms(ap), _i32(p.lat_deg * 1e7), _i32(p.lon_deg * 1e7),
                                                 _i32(p.alt_m * 1000), _i32(-s.position_ned[2] * 1000),
                                                 clamp_int16(v[0] * 100), clamp_int16(v[1] * 100), clamp_int16(v[2] * 100), heading)


def _local_position(ap):
    s = ap.stack
    if s.home is None:
        return None
    return M.MAVLink_local_position_ned_message(_t_ms(ap), *s.position_ned, *s.velocity_ned)


def _gps_raw(ap):
    fix = ap.stack.gps
    if fix is None:
        return M.MAVLink_gps_raw_int_message(ap.time_usec(), FIX_NONE, 0, 0, 0, 65535, 65535, 65535, 65535, 0)
    v = fix.velocity_ned_m_s
    speed = math.hypot(v[0], v[1])
    cog = int(round(math.degrees(math.atan2(v[1], v[0])) % 360.0 * 100)) % 36000 if speed > 0.1 else 65535
    p = fix.point
    return M.MAVLink_gps_raw_int_message(int(fix.time_s * 1e6), fix.fix_type, _i32(p.lat_deg * 1e7),
                                         _i32(p.lon_deg * 1e7), _i32(p.alt_m * 1000), min(65535, int(fix.eph_m * 100)),
                                         min(65535, int(fix.epv_m * 100)), min(65535, int(speed * 100)), cog,
                                         fix.satellites)


def _vfr_hud(ap):
    s = ap.stack
    v = s.velocity_ned
    speed = math.hypot(v[0], v[1])
    alt = (s.home.alt_m if s.home else 0.0) - s.position_ned[2]
    throttle = int(100 * s.attitude_setpoint.thrust_n / (3 * ap.profile.airframe.f_max_n)) if ap.armed else 0
    return M.MAVLink_vfr_hud_message(speed, speed, int(math.degrees(s.eta[2]) % 360), max(0, min(100, throttle)), alt,
                                     -v[2])


def _altitude(ap):
    s = ap.stack
    if s.home is None:
        return None
    height = -s.position_ned[2]
    amsl = s.home.alt_m + height
    return M.MAVLink_altitude_message(ap.time_usec(), amsl, amsl, height, height, math.nan, math.nan)


def _battery(ap):
    b = ap.stack.battery
    if b is None:
        return None
    cells = ap.profile.airframe.battery.cells if getattr(ap.profile.airframe, "battery", None) else 1
    per_cell = int(b.voltage_v * 1000 / cells)
    voltages = [per_cell] * cells + [65535] * (10 - cells)
    return M.MAVLink_battery_status_message(0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO, 32767, voltages,
                                            int(b.current_a * 100), int(b.consumed_mah), -1, int(b.remaining_pct))


def _position_target(ap):
    sp = ap.stack.position_setpoint
    values = [*sp.position_ned, *sp.velocity_ned, *sp.acceleration_ned]
    mask = sum(1 << i for i, x in enumerate(values) if not math.isfinite(x))
    values = [x if math.isfinite(x) else 0.0 for x in values]
    yaw = sp.yaw_rad if math.isfinite(sp.yaw_rad) else 0.0
    return M.MAVLink_position_target_local_ned_message(_t_ms(ap), M.MAV_FRAME_LOCAL_NED, mask, *values, yaw, 0.0)


def _estimator_status(ap):
    s = ap.stack
    pe = s.position_estimator
    flags = M.ESTIMATOR_ATTITUDE
    if s.position_valid():
        flags |= (M.ESTIMATOR_VELOCITY_HORIZ | M.ESTIMATOR_VELOCITY_VERT | M.ESTIMATOR_POS_HORIZ_REL
                  | M.ESTIMATOR_POS_HORIZ_ABS | M.ESTIMATOR_POS_VERT_ABS)
    if s.gps is None or s.gps.fix_type < 3:
        flags |= M.ESTIMATOR_GPS_GLITCH if s.gps is not None else 0
    return M.MAVLink_estimator_status_message(ap.time_usec(), flags, pe.vel_ratio, pe.pos_horiz_ratio,
                                              pe.pos_vert_ratio, 0.0, 0.0, 0.0, pe.eph_m, pe.epv_m)


_BUILDERS = {
    M.MAVLINK_MSG_ID_ATTITUDE: _rows_builder(stream_kernels.K_ATTITUDE),
    M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: _attitude_quaternion,
    M.MAVLINK_MSG_ID_ATTITUDE_TARGET: _rows_builder(stream_kernels.K_TARGET),
    M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: _rows_builder(stream_kernels.K_SERVO),
    M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT: _rows_builder(stream_kernels.K_NAMED),
    M.MAVLINK_MSG_ID_DEBUG_VECT: _rows_builder(stream_kernels.K_DEBUG),
    M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION: _rows_builder(stream_kernels.K_TRUTH),
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: _global_position,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: _local_position,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: _gps_raw,
    M.MAVLINK_MSG_ID_VFR_HUD: _vfr_hud,
    M.MAVLINK_MSG_ID_ALTITUDE: _altitude,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: extended_sys_state,
    M.MAVLINK_MSG_ID_HOME_POSITION: home_position,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: _battery,
    M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: _position_target,
    M.MAVLINK_MSG_ID_ESTIMATOR_STATUS: _estimator_status,
    M.MAVLINK_MSG_ID_MISSION_CURRENT: mission_current,
    CURRENT_MODE.id: lambda ap: ap.server.current_mode(),
}
