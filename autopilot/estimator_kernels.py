"""The estimators' math, compiled: the one implementation of the attitude filter and the position filter.

`estimator.MahonyEstimator` and `position_estimator.PositionEstimator` are the Python side: they hold the
state arrays, pack the tunable parameters and keep the read-outs; every step of the estimation is one call
of a function here (the models and the design are in those modules' docstrings, the equations in the
docstrings below). None of their math is repeated in Python.

- Numba `@njit(cache=True)`, no fastmath: each operation rounds as it does interpreted, in the same order
  (x·x, never x**2; √(x²+y²), never hypot, which CPython and Numba round differently). With
  NUMBA_DISABLE_JIT=1 this same source runs as plain Python over the same arrays (benchmarks/
  bench_estimator.py times both; the estimator tests check that they agree bit for bit).
- The functions Python calls have explicit signatures: compiled (or loaded from the cache in `__pycache__`)
  at import, never recompiled for other argument types. Vectors come in as tuples of floats, results go
  out as tuples of Python floats (what the callers do arithmetic and `zip` on).
- One module on purpose: Numba's cache notices edits to the file of a cached function only, not to the
  files of the functions it calls, and it freezes module globals into the cache. So the estimators'
  math, its constants and its callees live here, and values owned by other modules (g) come in as
  arguments. The quaternion and matrix helpers are `autopilot.control.model`'s own functions, compiled
  (`njit(model.quat_to_rotation)`, ...); `drop_stale_cache` makes an edit of model.py recompile this module.

Layouts (indices into the float64 arrays; the Python side reads them with these names):
- `M_*`: the Mahony state (quaternion, gyro bias, time, started), then its gains;
- `S_*`, `X`, `COV`, `SHIFT`, `RING`: the position estimator's state (scalars, x, P, shift, GPS-delay ring);
- `K_*`: the position estimator's parameters, packed from PositionEstimatorParams at each measurement.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from .jit import boolean, float64, int64, njit, types

from .control import model
from .kernel_cache import cache_dir_of, drop_stale_cache

HERE = Path(__file__).resolve()
SOURCES = (HERE, HERE.parent / "control" / "model.py")  # the code compiled into these kernels


def _here() -> None:
    """A function of this file, for `cache_dir_of`."""


drop_stale_cache(cache_dir_of(_here), HERE.stem, SOURCES)  # before the first @njit below loads anything

V3 = types.UniTuple(float64, 3)
V4 = types.UniTuple(float64, 4)

# --- Mahony state --------------------------------------------------------------------------------------
M_Q = 0  # 4: attitude quaternion (w, x, y, z), body -> NED
M_BIAS = 4  # 3: gyro bias correction, rad/s (added to the gyro)
M_ELAPSED = 7  # s since the filter (re)started
M_STARTED = 8  # 1.0 once initialised from a sample (else the next update initialises)
M_FILTER = 9  # the filter's state ends here (a restart zeroes state[:M_FILTER]); the gains follow
M_KP_ACC = 9  # rad/s per unit 'up' error
M_KP_MAG = 10  # rad/s per unit heading error
M_KI = 11  # bias learning gain, 1/s
M_ALIGN_S = 12  # initial alignment: 10× gains, no bias learning
M_SIZE = 13

# --- position estimator state --------------------------------------------------------------------------
HISTORY_LEN = 250  # past states kept for the GPS delay: 0.5 s at 500 Hz
S_TIME = 0  # the filter's clock, s
S_DT = 1  # dt of the last predict, s
S_LAST_ACCEL = 2  # 3: the last finite acceleration (stands in for a non-finite one)
S_RING_NEXT = 5  # ring row the next predict writes
S_RING_COUNT = 6  # rows in use (≤ HISTORY_LEN)
S_BARO_INIT = 7  # 1.0 once the baro offset is initialised
S_LAST_GPS_POS = 8  # clock of the last accepted GPS horizontal position (−inf: never)
S_LAST_HORIZ_AID = 9  # ... of the last GPS horizontal position or velocity
S_LAST_VERT_AID = 10  # ... of the last height (GPS or baro)
S_FAILING = 11  # 3: since when each sensor F_* fails every gate (NaN: it does not)
S_RATIO = 14  # 4: test ratios R_* of the last sample (innovation² / (innovation variance · gate²))
S_COUNT = 18  # 4: counters C_*
X = 22  # 3×4: [p, v, b, offset] per axis N, E, D (N and E leave the offset at 0)
COV = X + 12  # 3×4×4: covariance per axis (N and E use the upper-left 3×3)
SHIFT = COV + 48  # 6: corrections since the start, pn pe pd vn ve vd: the ring holds state − shift
RING = SHIFT + 6  # HISTORY_LEN×7: (time, pn pe pd vn ve vd − shift), one row per predict, oldest overwritten
STATE_SIZE = RING + 7 * HISTORY_LEN

F_GPS_HORIZONTAL, F_GPS_VERTICAL, F_BARO = 0, 1, 2
R_HORIZ, R_GPS_VERT, R_BARO, R_VEL = 0, 1, 2, 3
C_GPS_REJECTED, C_BARO_REJECTED, C_IGNORED, C_RESETS = 0, 1, 2, 3

K_GPS_POS_NOISE = 0  # m, floor under the reported eph
K_GPS_ALT_NOISE = 1  # m, floor under the reported epv
K_GPS_VEL_NOISE = 2  # m/s
K_BARO_NOISE = 3  # m
K_GPS_POS_GATE = 4  # σ
K_GPS_VEL_GATE = 5
K_BARO_GATE = 6
K_GPS_DELAY = 7  # s
K_DEAD_RECKONING = 8  # s
K_REJECT_RESET = 9  # s
K_INIT_POS_SIGMA = 10  # m
K_INIT_VEL_SIGMA = 11  # m/s
K_SIZE = 12

H_POSITION = (1.0, 0.0, 0.0, 0.0)  # measurement rows over [p, v, b, offset], cut to an axis' states
H_VELOCITY = (0.0, 1.0, 0.0, 0.0)
H_BARO = (-1.0, 0.0, 0.0, 1.0)  # altitude up = −p_down + offset


# --- autopilot.control.model's functions, compiled: the same source, not a copy ----------------------------
quat_to_rotation = njit(types.UniTuple(V3, 3)(V4), cache=True)(model.quat_to_rotation)  # body->NED matrix
quat_to_euler = njit(V3(V4), cache=True)(model.quat_to_euler)  # ZYX (φ, θ, ψ)
euler_to_quat = njit(V4(V3), cache=True)(model.euler_to_quat)
matvec = njit(cache=True)(model.matvec)  # m v
matTvec = njit(cache=True)(model.matTvec)  # mᵀ v


@njit(cache=True)
def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@njit(cache=True)
def _unit(v):
    """(True, v/|v|), or (False, v) when |v| is below 1e-9 or not finite (no direction to trust)."""
    n = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    if n < 1e-9 or not math.isfinite(n):
        return False, v
    return True, (v[0] / n, v[1] / n, v[2] / n)


# --- the attitude filter (Mahony et al. 2008, with a magnetometer) ----------------------------------------
@njit(cache=True)
def _mahony_initialise(accel, mag):
    """Roll and pitch from the measured 'up' (−f at rest), yaw from the tilt-compensated magnetic field."""
    ok, up = _unit(accel)
    if not ok:
        return (1.0, 0.0, 0.0, 0.0)
    roll = math.atan2(-up[1], -up[2])
    pitch = math.atan2(up[0], math.sqrt(up[1] * up[1] + up[2] * up[2]))
    m_earth = matvec(quat_to_rotation(euler_to_quat((roll, pitch, 0.0))), mag)
    return euler_to_quat((roll, pitch, -math.atan2(m_earth[1], m_earth[0])))


@njit(types.Tuple((V3, V3, types.Optional(V4)))(float64[::1], V3, V3, V3, float64, V3, float64), cache=True)
def mahony_update(state, gyro, accel, mag, dt, accel_ned, accel_weight):
    """One step of the complementary filter on `state` (M_*, gains included): (η, ω, q).

    R = R(q) body->NED. The correction e = k_acc w (û_meas × û_est) + k_mag (e_mag·d) d, with
    û_meas = unit(f − Rᵀ a_ned) (the specific force at rest points up, −z NED; the vehicle's own acceleration
    a_ned taken out), û_est = Rᵀ(0, 0, −1); e_mag = m̂ × Rᵀ(|h_xy|, 0, h_z) for h = R m̂ (the reference keeps
    the measured inclination), kept about earth down d = Rᵀ(0, 0, 1) only (heading). During the first
    `align_s` both gains are ×10 and the bias is not learned; after it, b ← b + k_i e dt. Then
    q ← unit(q ⊗ exp(dt/2 · (0, ω_g + b + e))) and ω = ω_g + b. A non-finite quaternion restarts the filter
    (q None, zero η and ω); the next update initialises from accel and mag."""
    kp_acc, kp_mag, ki, align_s = state[M_KP_ACC], state[M_KP_MAG], state[M_KI], state[M_ALIGN_S]
    if state[M_STARTED] == 0.0:
        q0 = _mahony_initialise(accel, mag)
        state[M_Q], state[M_Q + 1], state[M_Q + 2], state[M_Q + 3] = q0
        state[M_STARTED] = 1.0
    qw, qx, qy, qz = state[M_Q], state[M_Q + 1], state[M_Q + 2], state[M_Q + 3]
    rot = quat_to_rotation((qw, qx, qy, qz))
    boost = 10.0 if state[M_ELAPSED] < align_s else 1.0
    state[M_ELAPSED] += dt
    e0 = e1 = e2 = 0.0
    if accel_ned[0] != 0.0 or accel_ned[1] != 0.0 or accel_ned[2] != 0.0:
        a_body = matTvec(rot, accel_ned)
        accel = (accel[0] - a_body[0], accel[1] - a_body[1], accel[2] - a_body[2])
    ok, up_meas = _unit(accel)  # the specific force at rest points up (−z in NED)
    if ok:
        up_est = (-rot[2][0], -rot[2][1], -rot[2][2])  # Rᵀ (0, 0, −1)
        e = _cross(up_meas, up_est)
        gain = boost * kp_acc * accel_weight
        e0, e1, e2 = e0 + gain * e[0], e1 + gain * e[1], e2 + gain * e[2]
    ok, m_meas = _unit(mag)
    if ok:
        h_ned = matvec(rot, m_meas)  # measured field in NED, the reference keeps its inclination only
        m_est = matTvec(rot, (math.sqrt(h_ned[0] * h_ned[0] + h_ned[1] * h_ned[1]), 0.0, h_ned[2]))
        e = _cross(m_meas, m_est)
        down = (rot[2][0], rot[2][1], rot[2][2])  # Rᵀ (0, 0, 1): heading only, the component about earth z
        along = e[0] * down[0] + e[1] * down[1] + e[2] * down[2]
        gain = boost * kp_mag * along
        e0, e1, e2 = e0 + gain * down[0], e1 + gain * down[1], e2 + gain * down[2]
    if boost == 1.0:  # the bias is learned once aligned, not from the alignment transient
        state[M_BIAS] += ki * e0 * dt
        state[M_BIAS + 1] += ki * e1 * dt
        state[M_BIAS + 2] += ki * e2 * dt
    b0, b1, b2 = state[M_BIAS], state[M_BIAS + 1], state[M_BIAS + 2]
    w0, w1, w2 = gyro[0] + b0 + e0, gyro[1] + b1 + e1, gyro[2] + b2 + e2
    # q ⊗ exp(ω dt / 2), exact for a constant rate over the step: at a spin of tens of rad/s the first-order
    # q + dt/2 q ⊗ ω loses the turn's length and, with any tilt rate, its axis (coning)
    rate = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    half = 0.5 * rate * dt
    c = math.cos(half)
    k = math.sin(half) / rate if rate > 1e-12 else 0.5 * dt
    q = (c * qw + k * (-qx * w0 - qy * w1 - qz * w2),
         c * qx + k * (qw * w0 + qy * w2 - qz * w1),
         c * qy + k * (qw * w1 - qx * w2 + qz * w0),
         c * qz + k * (qw * w2 + qx * w1 - qy * w0))
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if not math.isfinite(n) or n < 1e-9:
        state[:M_FILTER] = 0.0
        return (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), None
    q = (q[0] / n, q[1] / n, q[2] / n, q[3] / n)
    state[M_Q], state[M_Q + 1], state[M_Q + 2], state[M_Q + 3] = q
    return quat_to_euler(q), (gyro[0] + b0, gyro[1] + b1, gyro[2] + b2), q


@njit(V3(types.UniTuple(V3, 3), V3, float64), cache=True)
def kinematic_acceleration_ned(rotation_body_to_ned, specific_force_body, gravity):
    """a = R f + (0, 0, g): the kinematic acceleration in NED from the attitude and the accelerometer."""
    f = matvec(rotation_body_to_ned, specific_force_body)
    return f[0], f[1], f[2] + gravity


# --- the position filter: three per-axis Kalman filters (position_estimator's docstring) ------------------
@njit(cache=True)
def _views(buf):
    """The state S_* (scalars), x (3×4), P (3×4×4), shift (6) and ring (HISTORY_LEN×7) as views of `buf`."""
    return (buf[:X], buf[X:COV].reshape((3, 4)), buf[COV:SHIFT].reshape((3, 4, 4)), buf[SHIFT:RING],
            buf[RING:].reshape((HISTORY_LEN, 7)))


@njit(cache=True)
def _out(x):
    return (x[0, 0], x[1, 0], x[2, 0]), (x[0, 1], x[1, 1], x[2, 1])


@njit(boolean(float64[::1], int64, float64), cache=True)
def aided_within(buf, last_index, window_s):
    """Whether the event whose clock is at S_`last_index` is at most `window_s` old on the filter's clock."""
    return buf[S_TIME] - buf[last_index] <= window_s


V_GPS_OK, V_HORIZONTAL, V_VERTICAL, V_CONVERGED = 1, 2, 4, 8  # `validity`'s bits


@njit(int64(float64[::1], float64, float64, float64, float64, float64), cache=True)
def validity(buf, gps_timeout_s, dead_reckoning_s, converged_eph_m, converged_epv_m, converged_bias_sigma_m_s2):
    """The read-outs the commander checks at 50 Hz, in one call: V_GPS_OK (an accepted GPS position within
    `gps_timeout_s`), V_HORIZONTAL and V_VERTICAL (aided within `dead_reckoning_s`), V_CONVERGED (the pre-arm
    check: all three, and eph, epv and the largest accelerometer-bias σ under their limits)."""
    bits = 0
    if aided_within(buf, S_LAST_GPS_POS, gps_timeout_s):
        bits |= V_GPS_OK
    if aided_within(buf, S_LAST_HORIZ_AID, dead_reckoning_s):
        bits |= V_HORIZONTAL
    if aided_within(buf, S_LAST_VERT_AID, dead_reckoning_s):
        bits |= V_VERTICAL
    P = buf[COV:SHIFT].reshape((3, 4, 4))
    eph = math.sqrt(max(0.0, P[0, 0, 0]) + max(0.0, P[1, 0, 0]))
    epv = math.sqrt(max(0.0, P[2, 0, 0]))
    bias_sigma = math.sqrt(max(P[0, 2, 2], P[1, 2, 2], P[2, 2, 2]))  # (a negative: NaN, not converged)
    if bits == V_GPS_OK | V_HORIZONTAL | V_VERTICAL and eph <= converged_eph_m and epv <= converged_epv_m \
            and bias_sigma <= converged_bias_sigma_m_s2:
        bits |= V_CONVERGED
    return bits


@njit(cache=True)
def _propagate(x, P, accel, dt, half_dt2, q_pp, q_pv, q_vv, q_bb):
    """x ← F x + B a, P ← F P Fᵀ + Q on [p, v, b]; F = [[1, dt, −dt²/2], [0, 1, −dt], [0, 0, 1]],
    B = [dt²/2, dt, 0], Q = [[q dt³/3, q dt²/2, 0], [q dt²/2, q dt, 0], [0, 0, q_b dt]]."""
    a = accel - x[2]
    v = x[1]
    x[0] += v * dt + a * half_dt2
    x[1] = v + a * dt
    pp, pv, pb, vv, vb, bb = P[0, 0], P[0, 1], P[0, 2], P[1, 1], P[1, 2], P[2, 2]
    a00 = pp + dt * pv - half_dt2 * pb  # rows of F P
    a01 = pv + dt * vv - half_dt2 * vb
    a02 = pb + dt * vb - half_dt2 * bb
    a12 = vb - dt * bb
    P[0, 0] = a00 + dt * a01 - half_dt2 * a02 + q_pp
    P[0, 1] = P[1, 0] = a01 - dt * a02 + q_pv
    P[0, 2] = P[2, 0] = a02
    P[1, 1] = vv - dt * vb - dt * a12 + q_vv
    P[1, 2] = P[2, 1] = a12
    P[2, 2] = bb + q_bb


@njit(types.Tuple((V3, V3))(float64[::1], float64, float64, float64, float64, float64, float64, float64),
      cache=True)
def predict(buf, a0, a1, a2, dt, accel_noise, bias_noise, offset_noise):
    """The 500 Hz step on the kinematic acceleration (a0, a1, a2) NED: each axis through `_propagate`, the
    baro offset column through F (c ← F c) with its random walk, the clock by dt, and one ring row.
    A non-finite acceleration is replaced by the last finite one, a dt not in (0, ∞) skips the step; both
    count as ignored. Returns (position, velocity)."""
    s, x, P, shift, ring = _views(buf)
    total = a0 + a1 + a2
    if total - total != 0.0:  # a NaN or ±inf in any component survives the sum
        s[S_COUNT + C_IGNORED] += 1.0
        a0, a1, a2 = s[S_LAST_ACCEL], s[S_LAST_ACCEL + 1], s[S_LAST_ACCEL + 2]
    else:
        s[S_LAST_ACCEL], s[S_LAST_ACCEL + 1], s[S_LAST_ACCEL + 2] = a0, a1, a2
    if not (0.0 < dt and dt < math.inf):
        s[S_COUNT + C_IGNORED] += 1.0
        return _out(x)
    half_dt2 = 0.5 * dt * dt
    q_vv = accel_noise * accel_noise * dt
    q_pv = q_vv * dt * 0.5
    q_pp = q_pv * dt * (2.0 / 3.0)
    q_bb = bias_noise * bias_noise * dt
    _propagate(x[0], P[0], a0, dt, half_dt2, q_pp, q_pv, q_vv, q_bb)
    _propagate(x[1], P[1], a1, dt, half_dt2, q_pp, q_pv, q_vv, q_bb)
    Pd = P[2]
    vo, bo = Pd[1, 3], Pd[2, 3]  # the offset column goes through F too: c ← F c
    Pd[0, 3] = Pd[3, 0] = Pd[0, 3] + dt * vo - half_dt2 * bo
    Pd[1, 3] = Pd[3, 1] = vo - dt * bo
    Pd[3, 3] += offset_noise * offset_noise * dt
    _propagate(x[2], Pd, a2, dt, half_dt2, q_pp, q_pv, q_vv, q_bb)
    s[S_TIME] += dt
    s[S_DT] = dt
    row = ring[int(s[S_RING_NEXT])]
    row[0] = s[S_TIME]
    for i in range(3):
        row[1 + i] = x[i, 0] - shift[i]
        row[4 + i] = x[i, 1] - shift[3 + i]
    s[S_RING_NEXT] = (s[S_RING_NEXT] + 1.0) % HISTORY_LEN
    if s[S_RING_COUNT] < HISTORY_LEN:
        s[S_RING_COUNT] += 1.0
    return _out(x)


@njit(types.Tuple((V3, V3))(float64[::1], V4, V3, float64, float64, float64, float64, float64), cache=True)
def predict_attitude(buf, q, specific_force_body, gravity, dt, accel_noise, bias_noise, offset_noise):
    """`predict` on the kinematic acceleration R(q) f + (0, 0, g) of the attitude q (body->NED) and the
    accelerometer's specific force f: the flight stack's 500 Hz step in one call."""
    a = kinematic_acceleration_ned(quat_to_rotation(q), specific_force_body, gravity)
    return predict(buf, a[0], a[1], a[2], dt, accel_noise, bias_noise, offset_noise)


@njit(cache=True)
def _advance_clock(s, time_s):
    if time_s > s[S_TIME]:
        s[S_TIME] = time_s


@njit(cache=True)
def _past_state(s, x, shift, ring, time_s):
    """Ring row (pn pe pd vn ve vd, minus the shift) nearest `time_s`: the newest not after it (the oldest
    when all are later; the state now when the ring is empty)."""
    count = int(s[S_RING_COUNT])
    if count == 0:
        return (x[0, 0] - shift[0], x[1, 0] - shift[1], x[2, 0] - shift[2],
                x[0, 1] - shift[3], x[1, 1] - shift[4], x[2, 1] - shift[5])
    limit = time_s + 0.5 * s[S_DT]
    newest = int(s[S_RING_NEXT]) - 1
    k = newest
    for back in range(count):
        k = (newest - back) % HISTORY_LEN
        if ring[k, 0] <= limit:
            break
    r = ring[k]
    return r[1], r[2], r[3], r[4], r[5], r[6]


@njit(cache=True)
def _correct(x, P, shift, axis, h, innovation, variance):
    """Scalar Kalman update of one axis: S = h P hᵀ + r, K = P hᵀ / S, x ← x + K ν, P ← P − K (P hᵀ)ᵀ;
    the ring moves with the position and velocity (through the shift)."""
    n = 4 if axis == 2 else 3
    xa, Pa = x[axis], P[axis]
    ph0 = ph1 = ph2 = ph3 = 0.0
    for j in range(n):
        ph0 += Pa[0, j] * h[j]
        ph1 += Pa[1, j] * h[j]
        ph2 += Pa[2, j] * h[j]
        if n == 4:
            ph3 += Pa[3, j] * h[j]
    ph = (ph0, ph1, ph2, ph3)
    total = 0.0
    for j in range(n):
        total += ph[j] * h[j]
    s = total + variance
    for i in range(n):
        g = ph[i] / s
        xa[i] += g * innovation
        for j in range(i, n):
            Pa[i, j] = Pa[j, i] = Pa[i, j] - g * ph[j]
    shift[axis] += ph[0] / s * innovation
    shift[3 + axis] += ph[1] / s * innovation


@njit(cache=True)
def _rejected_too_long(s, sensor, accepted, reject_reset_s):
    """Update the failure timer of `sensor` (F_*); True once all its samples failed their gate for
    `reject_reset_s`."""
    since = s[S_FAILING + sensor]
    if accepted or math.isnan(since):
        s[S_FAILING + sensor] = math.nan if accepted else s[S_TIME]
        return False
    if s[S_TIME] - since < reject_reset_s:
        return False
    s[S_FAILING + sensor] = math.nan
    return True


@njit(cache=True)
def _correlate_baro_offset(P, baro_var):
    """offset = h + p_down: its covariance follows the height's, so the baro alone fixes no height."""
    Pd = P[2]
    for j in range(3):
        Pd[3, j] = Pd[j, 3] = Pd[0, j]
    Pd[3, 3] = Pd[0, 0] + baro_var


@njit(cache=True)
def _step(x, P, shift, axis, index, delta, variance, baro_var):
    """Step the position (index 0) or velocity (1) of an axis, and the ring; restart its variance. The
    height steps the baro offset with it: the baro keeps agreeing but no longer claims the absolute height."""
    n = 4 if axis == 2 else 3
    Pa = P[axis]
    x[axis, index] += delta
    shift[3 * index + axis] += delta
    for j in range(n):
        Pa[index, j] = Pa[j, index] = 0.0
    Pa[index, index] = variance
    if axis == 2 and index == 0:
        x[2, 3] += delta
        _correlate_baro_offset(P, baro_var)


@njit(cache=True)
def _reset_to_gps(s, x, P, shift, prm, past, z_pos, z_vel, var_pos, var_vel, first_axis, end_axis):
    """Move axes first_axis..end_axis−1 so that they match the GPS at the measurement time, carried to now."""
    baro_var = prm[K_BARO_NOISE] * prm[K_BARO_NOISE]
    for axis in range(first_axis, end_axis):
        _step(x, P, shift, axis, 0, z_pos[axis] - (past[axis] + shift[axis]), var_pos[axis], baro_var)
        _step(x, P, shift, axis, 1, z_vel[axis] - (past[3 + axis] + shift[3 + axis]), var_vel, baro_var)
    if first_axis == 0:
        s[S_LAST_GPS_POS] = s[S_LAST_HORIZ_AID] = s[S_TIME]
    if end_axis == 3:
        s[S_LAST_VERT_AID] = s[S_TIME]
    s[S_COUNT + C_RESETS] += 1.0


@njit(cache=True)
def _test_ratio(P, shift, past, z, axis, index, variance, gate2):
    """ν² / ((P + r) · gate²) of the GPS position (index 0) or velocity (1) of an axis against the past state."""
    nu = z[axis] - (past[3 * index + axis] + shift[3 * index + axis])
    return nu * nu / (P[axis, index, index] + variance) / gate2


@njit(types.Tuple((boolean, V3, V3))(float64[::1], float64[::1], float64, V3, V3, float64, float64), cache=True)
def update_gps(buf, prm, time_s, z_pos, z_vel, eph, epv):
    """Fuse one GPS sample (`K_GPS_DELAY` old): (used, position, velocity).

    The innovations are taken against the ring at time_s − delay, each group (horizontal position,
    horizontal velocity, height, vertical velocity) gated before any fusion, the accepted ones fused one
    scalar at a time with σ = max(floor, eph/epv). A sample while not horizontally valid resets N/E to it;
    a group failing for `K_REJECT_RESET` resets its axes."""
    s, x, P, shift, ring = _views(buf)
    if not (math.isfinite(time_s) and math.isfinite(eph) and math.isfinite(epv)
            and math.isfinite(z_pos[0]) and math.isfinite(z_pos[1]) and math.isfinite(z_pos[2])
            and math.isfinite(z_vel[0]) and math.isfinite(z_vel[1]) and math.isfinite(z_vel[2])):
        s[S_COUNT + C_IGNORED] += 1.0
        pos, vel = _out(x)
        return False, pos, vel
    _advance_clock(s, time_s)
    sigma_h = max(prm[K_GPS_POS_NOISE], eph)
    sigma_v = max(prm[K_GPS_ALT_NOISE], epv)
    var_pos = (sigma_h * sigma_h, sigma_h * sigma_h, sigma_v * sigma_v)
    var_vel = prm[K_GPS_VEL_NOISE] * prm[K_GPS_VEL_NOISE]
    past = _past_state(s, x, shift, ring, time_s - prm[K_GPS_DELAY])
    restart = not aided_within(buf, S_LAST_HORIZ_AID, prm[K_DEAD_RECKONING])  # first fix, or lost too long
    if restart:
        _reset_to_gps(s, x, P, shift, prm, past, z_pos, z_vel, var_pos, var_vel, 0, 2)
    gate_pos2 = prm[K_GPS_POS_GATE] * prm[K_GPS_POS_GATE]
    gate_vel2 = prm[K_GPS_VEL_GATE] * prm[K_GPS_VEL_GATE]
    norm_pos = (_test_ratio(P, shift, past, z_pos, 0, 0, var_pos[0], gate_pos2),
                _test_ratio(P, shift, past, z_pos, 1, 0, var_pos[1], gate_pos2),
                _test_ratio(P, shift, past, z_pos, 2, 0, var_pos[2], gate_pos2))
    norm_vel = (_test_ratio(P, shift, past, z_vel, 0, 1, var_vel, gate_vel2),
                _test_ratio(P, shift, past, z_vel, 1, 1, var_vel, gate_vel2),
                _test_ratio(P, shift, past, z_vel, 2, 1, var_vel, gate_vel2))
    ratio_horiz = max(norm_pos[0], norm_pos[1])
    ratio_horiz_vel = max(norm_vel[0], norm_vel[1])
    s[S_RATIO + R_HORIZ] = ratio_horiz
    s[S_RATIO + R_GPS_VERT] = norm_pos[2]
    s[S_RATIO + R_VEL] = max(ratio_horiz_vel, norm_vel[2])
    use_pos = (ratio_horiz <= 1.0, ratio_horiz <= 1.0, norm_pos[2] <= 1.0)
    use_vel = (ratio_horiz_vel <= 1.0, ratio_horiz_vel <= 1.0, norm_vel[2] <= 1.0)
    for axis in range(2 if restart else 0, 3):  # a reset sample is not fused a second time
        if use_pos[axis]:
            _correct(x, P, shift, axis, H_POSITION, z_pos[axis] - (past[axis] + shift[axis]), var_pos[axis])
        if use_vel[axis]:
            _correct(x, P, shift, axis, H_VELOCITY, z_vel[axis] - (past[3 + axis] + shift[3 + axis]), var_vel)
    now = s[S_TIME]
    if use_pos[0]:
        s[S_LAST_GPS_POS] = now
    if use_pos[0] or use_vel[0]:
        s[S_LAST_HORIZ_AID] = now
    if use_pos[2]:
        s[S_LAST_VERT_AID] = now
    horizontal_ok, vertical_ok = use_pos[0] and use_vel[0], use_pos[2] and use_vel[2]
    if not (horizontal_ok and vertical_ok):
        s[S_COUNT + C_GPS_REJECTED] += 1.0
    if _rejected_too_long(s, F_GPS_HORIZONTAL, horizontal_ok, prm[K_REJECT_RESET]):
        _reset_to_gps(s, x, P, shift, prm, past, z_pos, z_vel, var_pos, var_vel, 0, 2)
    if _rejected_too_long(s, F_GPS_VERTICAL, vertical_ok, prm[K_REJECT_RESET]):
        _reset_to_gps(s, x, P, shift, prm, past, z_pos, z_vel, var_pos, var_vel, 2, 3)
    pos, vel = _out(x)
    return use_pos[0] or use_pos[2] or use_vel[0] or use_vel[2], pos, vel


@njit(cache=True)
def _init_baro_offset(s, x, P, altitude_m, baro_var):
    x[2, 3] = altitude_m + x[2, 0]
    _correlate_baro_offset(P, baro_var)
    s[S_BARO_INIT] = 1.0
    s[S_FAILING + F_BARO] = math.nan
    s[S_RATIO + R_BARO] = 0.0
    s[S_LAST_VERT_AID] = s[S_TIME]


@njit(types.Tuple((boolean, V3, V3))(float64[::1], float64[::1], float64, float64), cache=True)
def update_baro(buf, prm, time_s, altitude_m):
    """Fuse one barometric altitude h = −p_down + offset (up, above the start point): (used, position,
    velocity). The first one initialises the offset; one failing its gate for `K_REJECT_RESET` restarts it."""
    s, x, P, shift, ring = _views(buf)
    if not (math.isfinite(time_s) and math.isfinite(altitude_m)):
        s[S_COUNT + C_IGNORED] += 1.0
        pos, vel = _out(x)
        return False, pos, vel
    _advance_clock(s, time_s)
    var = prm[K_BARO_NOISE] * prm[K_BARO_NOISE]
    used = True
    if s[S_BARO_INIT] == 0.0:
        _init_baro_offset(s, x, P, altitude_m, var)
    else:
        nu = altitude_m - (x[2, 3] - x[2, 0])
        gate = prm[K_BARO_GATE]
        ratio = nu * nu / (P[2, 0, 0] + P[2, 3, 3] - 2.0 * P[2, 0, 3] + var) / (gate * gate)
        s[S_RATIO + R_BARO] = ratio
        if ratio <= 1.0:
            _correct(x, P, shift, 2, H_BARO, nu, var)
            s[S_LAST_VERT_AID] = s[S_TIME]
            _rejected_too_long(s, F_BARO, True, prm[K_REJECT_RESET])
        else:
            used = False
            s[S_COUNT + C_BARO_REJECTED] += 1.0
            if _rejected_too_long(s, F_BARO, False, prm[K_REJECT_RESET]):
                _init_baro_offset(s, x, P, altitude_m, var)
    pos, vel = _out(x)
    return used, pos, vel


@njit(types.Tuple((V3, V3))(float64[::1], float64[::1], V3, V3), cache=True)
def reset(buf, prm, position_ned, velocity_ned):
    """Put the estimate at a known position and velocity with the initial variances (bias kept)."""
    s, x, P, shift, ring = _views(buf)
    for i in range(3):
        if not (math.isfinite(position_ned[i]) and math.isfinite(velocity_ned[i])):
            s[S_COUNT + C_IGNORED] += 1.0
            return _out(x)
    baro_var = prm[K_BARO_NOISE] * prm[K_BARO_NOISE]
    pos_var = prm[K_INIT_POS_SIGMA] * prm[K_INIT_POS_SIGMA]
    vel_var = prm[K_INIT_VEL_SIGMA] * prm[K_INIT_VEL_SIGMA]
    for axis in range(3):
        _step(x, P, shift, axis, 0, position_ned[axis] - x[axis, 0], pos_var, baro_var)
        _step(x, P, shift, axis, 1, velocity_ned[axis] - x[axis, 1], vel_var, baro_var)
    s[S_COUNT + C_RESETS] += 1.0
    return _out(x)


@njit(types.Tuple((V3, V3))(float64[::1], V3), cache=True)
def move_origin(buf, delta_ned):
    """The local origin moved by `delta_ned` (m, in the old frame): positions, the ring and the baro offset
    follow, the covariances stay (a change of frame, not of knowledge)."""
    s, x, P, shift, ring = _views(buf)
    if not (math.isfinite(delta_ned[0]) and math.isfinite(delta_ned[1]) and math.isfinite(delta_ned[2])):
        s[S_COUNT + C_IGNORED] += 1.0
        return _out(x)
    for axis in range(3):
        x[axis, 0] -= delta_ned[axis]
        shift[axis] -= delta_ned[axis]  # the ring stores x − shift: its positions move with x
    x[2, 3] -= delta_ned[2]  # h = −p_down + offset keeps its value
    return _out(x)


def new_position_state(init_pos_sigma_m: float, init_vel_sigma_m_s: float, init_accel_bias_sigma_m_s2: float):
    """A fresh position estimator state: at the origin, at rest, the initial variances, no aiding yet."""
    buf = np.zeros(STATE_SIZE)
    cov = buf[COV:SHIFT].reshape((3, 4, 4))
    for axis in range(3):
        cov[axis, 0, 0] = init_pos_sigma_m * init_pos_sigma_m
        cov[axis, 1, 1] = init_vel_sigma_m_s * init_vel_sigma_m_s
        cov[axis, 2, 2] = init_accel_bias_sigma_m_s2 * init_accel_bias_sigma_m_s2
    buf[S_LAST_GPS_POS] = buf[S_LAST_HORIZ_AID] = buf[S_LAST_VERT_AID] = -math.inf
    buf[S_FAILING:S_FAILING + 3] = math.nan
    return buf
