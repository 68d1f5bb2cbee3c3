"""The sim's 2 ms sensor datagram in one compiled call (issue 12): HIL_SENSOR and HIL_STATE_QUATERNION;
and the lockstep's whole step on the autopilot's answer in one call (`answer_step`).

In lockstep every step the autopilot waits for this datagram, so what it costs the sim is on the critical
path of both processes. Built in Python it took a dozen calls and two packed frames (~40 µs of glue a step);
here `sensor_datagram` takes what the IMU delivers (`physics.imu_delivered`, its latency included), the
truth of the plant's state (the quaternion, rates, the geodetic position about home by
`autopilot.geo.geodetic_deg`, the velocity in cm/s) and the barometer's sample, and writes both frames
(`autopilot.frame_kernels.put_frame`) in one call. No math of its own: the sensor and geodetic math is
theirs, compiled in. The rarer messages (GPS, battery, the servo angle) stay in `link.py`.

`answer_step` reads the answer (`frame_kernels.read_frame`), steps the plant (`physics.physics_step`) and
writes the next datagram (`sensor_datagram`): the sim's side of a lockstep step between the answer's
arrival and the next datagram's `sendto`, where the autopilot waits. What it needs that is not the answer
(ρ, the wind, the fault rows, the IMU's normals) the sim draws while it waits (`SimServer`).
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from autopilot.jit import njit

from autopilot import fastlink, frame_kernels, geo
from autopilot.fastlink import HIL_ACTUATOR_CONTROLS, HIL_SENSOR, HIL_STATE_QUATERNION
from autopilot.frame_kernels import ACTUATOR_CODES, SENSOR_CODES, STATE_CODES, put_frame, read_frame
from autopilot.kernel_call import DirectCall
from autopilot.kernel_cache import cache_dir_of, drop_stale_cache

from . import physics
from .world import NO_NORMALS  # `load_answer_step`'s: no draw

HERE = Path(__file__).resolve()
SOURCES = (HERE, Path(physics.__file__), Path(frame_kernels.__file__), Path(fastlink.__file__), Path(geo.__file__))


def _here() -> None:
    """A function of this file, for `cache_dir_of`."""


drop_stale_cache(cache_dir_of(_here), HERE.stem, SOURCES)  # Numba watches this file only; its callees are there

_geodetic = njit(cache=True)(geo.geodetic_deg)
FRAME_OVERHEAD = fastlink.HEADER_LEN + fastlink.CRC_LEN
DATAGRAM_BYTES = 2 * FRAME_OVERHEAD + HIL_SENSOR.struct.size + HIL_STATE_QUATERNION.struct.size
INT32_MAX = 2 ** 31 - 1
NOT_AN_ANSWER, OTHER_STEP = -1, -2  # `answer_step`'s refusals


def message_ids(sysid: int, compid: int) -> np.ndarray:
    """`sensor_datagram`'s ids: the link's system and component, each message's id and CRC_EXTRA."""
    return np.array([sysid, compid, HIL_SENSOR.id, HIL_SENSOR.crc_extra, HIL_STATE_QUATERNION.id,
                     HIL_STATE_QUATERNION.crc_extra], dtype=np.int64)


@njit(cache=True)
def _scaled_int(x, scale, top):
    """A scaled integer field (1e7 deg, mm, cm/s) saturated at ±top; NaN as 0, never an undefined cast."""
    if x != x:
        return 0.0
    return float(max(-top - 1, min(top, round(x * scale))))


@njit(cache=True)
def sensor_datagram(out, plant, buf, p, rotors, wind_n, wind_e, wind_d, z, row, noise, ring, calls, time_usec,
                    baro_hpa, baro_alt_m, baro_temp_c, fields_updated, home, seq, ids, sensor_codes, state_codes):
    """HIL_SENSOR then HIL_STATE_QUATERNION at out[0:], their sequence numbers seq and seq + 1; returns the
    length. `imu_delivered`'s arguments as `World.imu_args` gives them, then this period's time and barometer
    sample, home (lat °, lon °, alt m), and `message_ids`."""
    gyro, accel, mag = physics.imu_delivered(plant, buf, p, rotors, wind_n, wind_e, wind_d, z, row, noise, ring,
                                             calls)
    v = np.zeros(max(sensor_codes.shape[0], state_codes.shape[0]))
    # HIL_SENSOR in wire order: time, accel, gyro, mag, abs/diff pressure, pressure_alt, temperature, fields, id
    v[0] = time_usec
    v[1], v[2], v[3] = accel
    v[4], v[5], v[6] = gyro
    v[7], v[8], v[9] = mag
    v[10], v[11], v[12], v[13], v[14] = baro_hpa, 0.0, baro_alt_m, baro_temp_c, fields_updated
    end = put_frame(out, 0, v, sensor_codes, ids[2], ids[3], seq, ids[0], ids[1])
    x = buf[physics.B_STATE:]
    if plant == physics.FREE:
        qw, qx, qy, qz = x[6], x[7], x[8], x[9]
        wx, wy, wz = x[10], x[11], x[12]
        pn, pe, pd, vn, ve, vd = x[0], x[1], x[2], x[3], x[4], x[5]
    else:  # the attitude plants stay at home
        qw, qx, qy, qz = physics.euler_quaternion(x[0], x[1], x[2])
        wx, wy, wz = x[3], x[4], x[5]
        pn = pe = pd = vn = ve = vd = 0.0
    lat, lon, alt = _geodetic(pn, pe, pd, home[0], home[1], home[2])
    # HIL_STATE_QUATERNION in wire order: time, q, rates, lat, lon, alt, vx, vy, vz, airspeeds, accelerations
    v[:] = 0.0
    v[0] = time_usec
    v[1], v[2], v[3], v[4] = qw, qx, qy, qz
    v[5], v[6], v[7] = wx, wy, wz
    v[8], v[9], v[10] = _scaled_int(lat, 1e7, INT32_MAX), _scaled_int(lon, 1e7, INT32_MAX), \
        _scaled_int(alt, 1000.0, INT32_MAX)
    v[11], v[12], v[13] = _scaled_int(vn, 100.0, 32767), _scaled_int(ve, 100.0, 32767), _scaled_int(vd, 100.0, 32767)
    return put_frame(out, end, v, state_codes, ids[4], ids[5], seq + 1, ids[0], ids[1])



@njit(cache=True)
def answer_step(rx, size, answer, out, actuator_codes, actuator_id, actuator_crc, time_usec, f_max_n, tilt_max_rad,
                battery, rows, period_s, rho_x, rho_y, rho_z, wind_n, wind_e, wind_d, plant, buf, p, rotors,
                imu_wind_n, imu_wind_e, imu_wind_d, z, row, noise, ring, calls, next_time_usec, baro_hpa, baro_alt_m,
                baro_temp_c, fields_updated, home, seq, ids, sensor_codes, state_codes, write_datagram):
    """The step of sensor time `time_usec` on the answer in rx[:size]: HIL_ACTUATOR_CONTROLS' fields into
    `answer` (wire order; non-finite controls as 0), the period on its motors (× f_max_n) and tilt (±1 of
    tilt_max_rad) with ρ, the wind and the fault rows held, then the next period's datagram into `out` as
    `sensor_datagram` writes it (its arguments from `plant` on). Returns the datagram's length (0 when not
    `write_datagram`: the caller writes it, with a fresh barometer sample), NOT_AN_ANSWER (nothing done: the
    caller parses it) or OTHER_STEP (the answer read, no step: it answers another sensor time)."""
    if read_frame(rx, 0, size, answer, actuator_codes, actuator_id, actuator_crc) != size:
        return NOT_AN_ANSWER
    for i in range(2, 6):  # controls[0..3]
        if not math.isfinite(answer[i]):
            answer[i] = 0.0
    if answer[0] != time_usec:
        return OTHER_STEP
    tilt = answer[5]
    if tilt > 1.0:
        tilt = 1.0
    elif tilt < -1.0:
        tilt = -1.0
    physics.physics_step(plant, buf, battery, rows, p, rotors, answer[2] * f_max_n, answer[3] * f_max_n,
                         answer[4] * f_max_n, tilt * tilt_max_rad, period_s, 0, rows.shape[0], rho_x, rho_y, rho_z,
                         wind_n, wind_e, wind_d)
    if not write_datagram:
        return 0
    return sensor_datagram(out, plant, buf, p, rotors, imu_wind_n, imu_wind_e, imu_wind_d, z, row, noise, ring,
                           calls, next_time_usec, baro_hpa, baro_alt_m, baro_temp_c, fields_updated, home, seq, ids,
                           sensor_codes, state_codes)


def load_answer_step(world) -> None:
    """Compile (or load) `answer_step` for `world`'s plant with its arguments' own types (floats as floats), and
    fix `ANSWER_STEP.call` to that signature: its entry point converts an int given later, where Numba's
    dispatcher would compile another signature in the middle of a run. Nothing is drawn or stepped."""
    plant, buf, p, rotors = world.imu_args(NO_NORMALS)[:4]
    imu = world.imu
    ANSWER_STEP.call(np.zeros(1, dtype=np.uint8), 0, np.zeros(ACTUATOR_CODES.shape[0]),
                     np.zeros(DATAGRAM_BYTES, dtype=np.uint8), ACTUATOR_CODES, HIL_ACTUATOR_CONTROLS.id,
                     HIL_ACTUATOR_CONTROLS.crc_extra, 0, 1.0, 1.0, world.battery_state(), physics.healthy_schedule(1),
                     0.002, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, plant, buf, p, rotors, 0.0, 0.0, 0.0, NO_NORMALS[0], 0,
                     imu.noise_array(), imu.ring, imu.calls, 0, 1013.25, 0.0, 15.0, 0, np.zeros(3), 0,
                     message_ids(1, 1), SENSOR_CODES, STATE_CODES, True)


def warm_up() -> None:
    """Compile (or load) `sensor_datagram` and `answer_step` for every plant, and the reader of the autopilot's
    answer: `./run` does it at install, so that no daemon compiles them at start-up (one signature each: the
    link calls their compiled entry points)."""
    from autopilot.control import load_profile

    from .world import World, WorldConfig

    read_frame(np.zeros(64, dtype=np.uint8), 0, 0, np.zeros(ACTUATOR_CODES.shape[0]), ACTUATOR_CODES,
               HIL_ACTUATOR_CONTROLS.id, HIL_ACTUATOR_CONTROLS.crc_extra)

    out = np.zeros(DATAGRAM_BYTES, dtype=np.uint8)
    for plant in physics.PLANTS:
        world = World(load_profile("tri1").airframe, WorldConfig(plant=plant))
        sensor_datagram(out, *world.imu_args(), 0, 1013.25, 0.0, 15.0, 0, np.zeros(3), 0, message_ids(1, 51),
                        SENSOR_CODES, STATE_CODES)
        load_answer_step(world)


ANSWER_STEP = DirectCall(answer_step)
