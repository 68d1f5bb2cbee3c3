"""The sim's 2 ms sensor datagram in one compiled call (issue 12): HIL_SENSOR and HIL_STATE_QUATERNION.

In lockstep every step the autopilot waits for this datagram, so what it costs the sim is on the critical
path of both processes. Built in Python it took a dozen calls and two packed frames (~40 µs of glue a step);
here `sensor_datagram` takes what the IMU delivers (`physics.imu_delivered`, its latency included), the
truth of the plant's state (the quaternion, rates, the geodetic position about home by
`autopilot.geo.geodetic_deg`, the velocity in cm/s) and the barometer's sample, and writes both frames
(`autopilot.frame_kernels.put_frame`) in one call. No math of its own: the sensor and geodetic math is
theirs, compiled in. The rarer messages (GPS, battery, the servo angle) stay in `link.py`.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from autopilot.jit import njit

from autopilot import fastlink, frame_kernels, geo
from autopilot.fastlink import HIL_SENSOR, HIL_STATE_QUATERNION
from autopilot.frame_kernels import SENSOR_CODES, STATE_CODES, put_frame
from autopilot.kernel_cache import cache_dir_of, drop_stale_cache

from . import physics

HERE = Path(__file__).resolve()
SOURCES = (HERE, Path(physics.__file__), Path(frame_kernels.__file__), Path(fastlink.__file__), Path(geo.__file__))


def _here() -> None:
    """A function of this file, for `cache_dir_of`."""


drop_stale_cache(cache_dir_of(_here), HERE.stem, SOURCES)  # Numba watches this file only; its callees are there

_geodetic = njit(cache=True)(geo.geodetic_deg)
FRAME_OVERHEAD = fastlink.HEADER_LEN + fastlink.CRC_LEN
DATAGRAM_BYTES = 2 * FRAME_OVERHEAD + HIL_SENSOR.struct.size + HIL_STATE_QUATERNION.struct.size
INT32_MAX = 2 ** 31 - 1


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



def warm_up() -> None:
    """Compile (or load) `sensor_datagram` for every plant, and the reader of the autopilot's answer: `./run` does
    it at install, so that no daemon compiles them at start-up (one signature each: the link calls their compiled
    entry points)."""
    from autopilot.control import load_profile
    from autopilot.fastlink import HIL_ACTUATOR_CONTROLS
    from autopilot.frame_kernels import ACTUATOR_CODES, read_frame

    from .world import World, WorldConfig

    read_frame(np.zeros(64, dtype=np.uint8), 0, 0, np.zeros(ACTUATOR_CODES.shape[0]), ACTUATOR_CODES,
               HIL_ACTUATOR_CONTROLS.id, HIL_ACTUATOR_CONTROLS.crc_extra)

    out = np.zeros(DATAGRAM_BYTES, dtype=np.uint8)
    for plant in physics.PLANTS:
        world = World(load_profile("tri1").airframe, WorldConfig(plant=plant))
        sensor_datagram(out, *world.imu_args(), 0, 1013.25, 0.0, 15.0, 0, np.zeros(3), 0, message_ids(1, 51),
                        SENSOR_CODES, STATE_CODES)
