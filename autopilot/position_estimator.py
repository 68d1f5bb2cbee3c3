"""Position, velocity and altitude estimation: a Kalman filter over plain floats, pure and clock-free.

Inputs, all in local NED about home (DESIGN §10), SI units:

* `predict(accel_ned_m_s2, dt_s)` every control step: the *kinematic* acceleration R·f_body + g, from the
  attitude estimate and the accelerometer (`kinematic_acceleration_ned` computes it).
* `update_gps(time_s, position_ned_m, velocity_ned_m_s, eph_m, epv_m, fix_type)` at the GPS rate (the caller
  converts lat/lon/alt with `autopilot.geo.ned_from_geodetic`); fix_type < 3 is no measurement.
* `update_baro(time_s, altitude_m)`: altitude above the start point, up positive, with an unknown offset
  (HIL_SENSOR's AMSL pressure_alt can be passed as it is: the offset state absorbs the constant).

Read-outs: `position_ned`, `velocity_ned`, `accel_bias_ned`, `baro_offset_m`, `eph_m`, `epv_m` (1σ from the
covariance; eph is √(σn² + σe²) as PX4 reports it), `horizontal_valid`, `vertical_valid`, `gps_ok`,
`converged` (the pre-arm check: GPS ok, both valid, eph, epv and the accelerometer-bias σ under their
`converged_*` limits), the ESTIMATOR_STATUS test ratios `pos_horiz_ratio`, `pos_vert_ratio` (the larger of GPS
height and baro), `vel_ratio` (innovation² / (innovation variance · gate²): above 1 is rejected), the counters
`gps_rejected_count`, `baro_rejected_count`, `ignored_count` (non-finite inputs) and `reset_count`
(position/velocity jumps a position controller must absorb), and `reset(position_ned, velocity_ned)`.

Design:

* States per NED axis: [position, velocity, accelerometer bias], plus the barometer offset on the down
  axis. With the acceleration already in NED and the bias modelled in NED, the 10-state filter has
  block-diagonal F, Q, H and R, so three small filters *are* that filter, not an approximation of it, at
  a fraction of the cost (3×3 and 4×4 covariances in plain floats: a few µs per 500 Hz step). What the
  NED bias gives up is the body-frame bias: after a yaw change the bias is re-learned through its random
  walk (`accel_bias_noise_m_s3_rt_hz`), as it also absorbs the slow tilt error of the attitude estimate.
* Model: p' = p + v·dt + (a − b)·dt²/2, v' = v + (a − b)·dt, b and the baro offset random walks. Q has the
  exact white-acceleration terms (q·dt³/3, q·dt²/2, q·dt); the bias walk enters the bias only (its dt⁴ and
  dt⁵ couplings into v and p are below 1e-12 at 500 Hz).
* Measurements are fused one scalar at a time (equal to the batch update for diagonal R): GPS position
  and velocity per axis with σ = max(parameter floor, reported eph/epv), baro h = −p_down + offset. The
  offset is initialised from the first baro reading with the correlation that implies (baro alone says
  nothing about absolute height), so GPS height pulls the offset and baro keeps the height smooth.
* GPS delay: a ring of past positions and velocities (one entry per predict, 0.5 s at 500 Hz). The
  innovation compares the GPS with the estimate at `time_s − gps_delay_s`, the gain comes from the current
  covariance and the correction is applied to the current state. Every correction is also applied to the
  whole ring (one running sum, so O(1)), so the next GPS sample sees the history as it is now believed.
* Gating: each group (GPS horizontal position, horizontal velocity, height, vertical velocity; baro) is
  tested before any fusion against `*_gate_sigma`; a rejected group is counted and not fused.
* Resets, as PX4 EKF2 does them. GPS horizontal position or velocity failing its gate in every sample
  for `reject_reset_s` resets N/E position and velocity to the GPS; GPS height or vertical velocity
  failing that long resets the down axis; a baro failing that long restarts its offset. A GPS sample
  when `horizontal_valid` is false (the first fix, or after a loss longer than `dead_reckoning_s`)
  resets N/E instead of being fused. A reset sets the state at the measurement time to the GPS and
  carries it to now; a height reset moves the baro offset with it and re-correlates it, so the baro
  keeps agreeing but claims no absolute height. Each reset (and `reset()`) counts in `reset_count`.
* GPS loss: prediction goes on from the accelerometer (dead reckoning, the bias held at its estimate);
  `horizontal_valid` stays true for `dead_reckoning_s` after the last accepted GPS, then turns false (the
  commander's land failsafe). `vertical_valid` needs baro or GPS height within the same time.
* Time: the filter's clock `time_s` advances by each predict's dt and moves forward to any later
  measurement stamp, so the caller's clock needs no common origin with it. Timers run on that clock.
* Never NaN: a non-finite acceleration is replaced by the last finite one (a dropped sample); any other
  non-finite input is ignored; both are counted in `ignored_count`.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from operator import mul

from .control.model import GRAVITY_M_S2, matvec
HISTORY_LEN = 250  # past states kept for the GPS delay: 0.5 s at 500 Hz
_H_POSITION = (1.0, 0.0, 0.0, 0.0)  # measurement rows over [p, v, b, offset], cut to an axis' states
_H_VELOCITY = (0.0, 1.0, 0.0, 0.0)
_H_BARO = (-1.0, 0.0, 0.0, 1.0)  # altitude up = −p_down + offset
_NEVER_S = -math.inf


@dataclass
class PositionEstimatorParams:
    """Tuning, read at every call (mutable: parameters can be changed in flight)."""

    accel_noise_m_s2_rt_hz: float = 0.035  # white acceleration noise (sensor + attitude error)
    accel_bias_noise_m_s3_rt_hz: float = 0.003  # bias random walk
    baro_offset_noise_m_rt_s: float = 0.02  # baro drift random walk
    gps_pos_noise_m: float = 0.5  # floor under the reported eph (horizontal 1σ)
    gps_alt_noise_m: float = 0.8  # floor under the reported epv
    gps_vel_noise_m_s: float = 0.1  # HIL_GPS reports no velocity accuracy
    baro_noise_m: float = 0.1
    gps_pos_gate_sigma: float = 5.0  # PX4 EKF2 defaults
    gps_vel_gate_sigma: float = 5.0
    baro_gate_sigma: float = 5.0
    gps_delay_s: float = 0.1  # age of a GPS sample when it arrives
    gps_timeout_s: float = 0.5  # `gps_ok` needs an accepted GPS position this recent
    dead_reckoning_s: float = 5.0  # horizontal validity kept this long without GPS (PX4 EKF2_NOAID_TOUT)
    reject_reset_s: float = 5.0  # a sensor failing its gate this long resets the state to it
    init_pos_sigma_m: float = 5.0  # covariance at construction and after `reset`
    init_vel_sigma_m_s: float = 1.0
    init_accel_bias_sigma_m_s2: float = 0.3
    converged_eph_m: float = 1.0  # `converged`: the pre-arm check
    converged_epv_m: float = 1.5
    converged_accel_bias_sigma_m_s2: float = 0.05


def kinematic_acceleration_ned(rotation_body_to_ned, specific_force_body_m_s2):
    """R·f + g: what `predict` wants, from the attitude (body->NED matrix) and the accelerometer."""
    f = matvec(rotation_body_to_ned, specific_force_body_m_s2)
    return f[0], f[1], f[2] + GRAVITY_M_S2


def _propagate(x, P, accel, dt, half_dt2, q_pp, q_pv, q_vv, q_bb) -> None:
    """x ← F x + B a, P ← F P Fᵀ + Q on [p, v, b]; F = [[1, dt, −dt²/2], [0, 1, −dt], [0, 0, 1]]."""
    a = accel - x[2]
    v = x[1]
    x[0] += v * dt + a * half_dt2
    x[1] = v + a * dt
    r0, r1, r2 = P[0], P[1], P[2]
    pp, pv, pb, vv, vb, bb = r0[0], r0[1], r0[2], r1[1], r1[2], r2[2]
    a00 = pp + dt * pv - half_dt2 * pb  # rows of F P
    a01 = pv + dt * vv - half_dt2 * vb
    a02 = pb + dt * vb - half_dt2 * bb
    a12 = vb - dt * bb
    r0[0] = a00 + dt * a01 - half_dt2 * a02 + q_pp
    r0[1] = r1[0] = a01 - dt * a02 + q_pv
    r0[2] = r2[0] = a02
    r1[1] = vv - dt * vb - dt * a12 + q_vv
    r1[2] = r2[1] = a12
    r2[2] = bb + q_bb


class PositionEstimator:
    """Per-axis Kalman filter on accelerometer, GPS and barometer (design in the module docstring)."""

    def __init__(self, params: PositionEstimatorParams | None = None):
        self.params = params if params is not None else PositionEstimatorParams()
        p = self.params
        self._x = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0]]
        diag = (p.init_pos_sigma_m ** 2, p.init_vel_sigma_m_s ** 2, p.init_accel_bias_sigma_m_s2 ** 2, 0.0)
        self._P = [[[diag[i] if i == j else 0.0 for j in range(len(x))] for i in range(len(x))] for x in self._x]
        self._shift = [0.0] * 6  # corrections since start, pn pe pd vn ve vd: the ring holds state − shift
        self._history: deque = deque(maxlen=HISTORY_LEN)
        self._time_s = 0.0
        self._dt_s = 0.0
        self._last_accel = (0.0, 0.0, 0.0)
        self._baro_initialised = False
        self._last_gps_pos_s = self._last_horiz_aid_s = self._last_vert_aid_s = _NEVER_S
        self._failing_since_s: dict[str, float | None] = dict.fromkeys(("gps_horizontal", "gps_vertical", "baro"))
        self._ratio_horiz = self._ratio_gps_vert = self._ratio_baro = self._ratio_vel = 0.0
        self.gps_rejected_count = 0
        self.baro_rejected_count = 0
        self.ignored_count = 0
        self.reset_count = 0

    # ---- prediction ------------------------------------------------------------------------------------

    def predict(self, accel_ned_m_s2, dt_s: float) -> None:
        a0, a1, a2 = accel_ned_m_s2
        total = a0 + a1 + a2
        if total - total != 0.0:  # a NaN or ±inf in any component survives the sum
            self.ignored_count += 1
            a0, a1, a2 = self._last_accel
        else:
            self._last_accel = (a0, a1, a2)
        if not 0.0 < dt_s < math.inf:
            self.ignored_count += 1
            return
        prm = self.params
        dt = dt_s
        half_dt2 = 0.5 * dt * dt
        q_vv = prm.accel_noise_m_s2_rt_hz * prm.accel_noise_m_s2_rt_hz * dt
        q_pv = q_vv * dt * 0.5
        q_pp = q_pv * dt * (2.0 / 3.0)
        q_bb = prm.accel_bias_noise_m_s3_rt_hz * prm.accel_bias_noise_m_s3_rt_hz * dt
        xn, xe, xd = self._x
        Pn, Pe, Pd = self._P
        _propagate(xn, Pn, a0, dt, half_dt2, q_pp, q_pv, q_vv, q_bb)
        _propagate(xe, Pe, a1, dt, half_dt2, q_pp, q_pv, q_vv, q_bb)
        r0, r1, r2, r3 = Pd
        vo, bo = r1[3], r2[3]  # the offset column goes through F too: c ← F c
        r0[3] = r3[0] = r0[3] + dt * vo - half_dt2 * bo
        r1[3] = r3[1] = vo - dt * bo
        r3[3] += prm.baro_offset_noise_m_rt_s * prm.baro_offset_noise_m_rt_s * dt
        _propagate(xd, Pd, a2, dt, half_dt2, q_pp, q_pv, q_vv, q_bb)
        self._time_s += dt
        self._dt_s = dt
        s = self._shift
        self._history.append((self._time_s, xn[0] - s[0], xe[0] - s[1], xd[0] - s[2],
                              xn[1] - s[3], xe[1] - s[4], xd[1] - s[5]))

    # ---- measurements ----------------------------------------------------------------------------------

    def update_gps(self, time_s: float, position_ned_m, velocity_ned_m_s, eph_m: float, epv_m: float,
                   fix_type: int) -> bool:
        """Fuse one GPS sample (`gps_delay_s` old); True when any part of it was used."""
        if fix_type < 3:
            return False
        z_pos, z_vel = tuple(position_ned_m), tuple(velocity_ned_m_s)
        if not all(map(math.isfinite, (time_s, eph_m, epv_m, *z_pos, *z_vel))):
            self.ignored_count += 1
            return False
        self._advance_clock(time_s)
        prm = self.params
        var_h = max(prm.gps_pos_noise_m, eph_m) ** 2
        var_pos = (var_h, var_h, max(prm.gps_alt_noise_m, epv_m) ** 2)
        var_vel = prm.gps_vel_noise_m_s ** 2
        past = self._past_state(time_s - prm.gps_delay_s)
        shift = self._shift
        restart = not self.horizontal_valid  # the first fix, or aiding lost for longer than dead reckoning
        if restart:
            self._reset_to_gps(past, z_pos, z_vel, var_pos, var_vel, (0, 1))
        nu_pos = [z_pos[i] - (past[i] + shift[i]) for i in range(3)]
        nu_vel = [z_vel[i] - (past[3 + i] + shift[3 + i]) for i in range(3)]
        gate_pos2, gate_vel2 = prm.gps_pos_gate_sigma ** 2, prm.gps_vel_gate_sigma ** 2
        norm_pos = [nu_pos[i] ** 2 / (self._P[i][0][0] + var_pos[i]) / gate_pos2 for i in range(3)]
        norm_vel = [nu_vel[i] ** 2 / (self._P[i][1][1] + var_vel) / gate_vel2 for i in range(3)]
        self._ratio_horiz = max(norm_pos[0], norm_pos[1])
        self._ratio_gps_vert = norm_pos[2]
        self._ratio_vel = max(norm_vel)
        ratio_horiz_vel = max(norm_vel[0], norm_vel[1])
        use_pos = (self._ratio_horiz <= 1.0, self._ratio_horiz <= 1.0, norm_pos[2] <= 1.0)
        use_vel = (ratio_horiz_vel <= 1.0, ratio_horiz_vel <= 1.0, norm_vel[2] <= 1.0)
        for axis in (2,) if restart else range(3):  # a reset sample is not fused a second time
            if use_pos[axis]:
                self._correct(axis, _H_POSITION, z_pos[axis] - (past[axis] + shift[axis]), var_pos[axis])
            if use_vel[axis]:
                self._correct(axis, _H_VELOCITY, z_vel[axis] - (past[3 + axis] + shift[3 + axis]), var_vel)
        now = self._time_s
        if use_pos[0]:
            self._last_gps_pos_s = now
        if use_pos[0] or use_vel[0]:
            self._last_horiz_aid_s = now
        if use_pos[2]:
            self._last_vert_aid_s = now
        horizontal_ok, vertical_ok = use_pos[0] and use_vel[0], use_pos[2] and use_vel[2]
        if not (horizontal_ok and vertical_ok):
            self.gps_rejected_count += 1
        if self._rejected_too_long("gps_horizontal", horizontal_ok):
            self._reset_to_gps(past, z_pos, z_vel, var_pos, var_vel, (0, 1))
        if self._rejected_too_long("gps_vertical", vertical_ok):
            self._reset_to_gps(past, z_pos, z_vel, var_pos, var_vel, (2,))
        return any(use_pos) or any(use_vel)

    def update_baro(self, time_s: float, altitude_m: float) -> bool:
        """Fuse one barometric altitude (up, above the start point, offset unknown); True when used."""
        if not (math.isfinite(time_s) and math.isfinite(altitude_m)):
            self.ignored_count += 1
            return False
        self._advance_clock(time_s)
        prm = self.params
        var = prm.baro_noise_m ** 2
        x, P = self._x[2], self._P[2]
        if not self._baro_initialised:
            self._init_baro_offset(altitude_m)
            return True
        nu = altitude_m - (x[3] - x[0])
        self._ratio_baro = nu * nu / (P[0][0] + P[3][3] - 2.0 * P[0][3] + var) / prm.baro_gate_sigma ** 2
        if self._ratio_baro <= 1.0:
            self._correct(2, _H_BARO, nu, var)
            self._last_vert_aid_s = self._time_s
            self._rejected_too_long("baro", True)
            return True
        self.baro_rejected_count += 1
        if self._rejected_too_long("baro", False):
            self._init_baro_offset(altitude_m)
        return False

    def reset(self, position_ned, velocity_ned) -> None:
        """Put the estimate at a known position and velocity with the initial uncertainty (bias kept)."""
        pos, vel = tuple(position_ned), tuple(velocity_ned)
        if not all(map(math.isfinite, (*pos, *vel))):
            self.ignored_count += 1
            return
        prm = self.params
        for axis in range(3):
            x = self._x[axis]
            self._step(axis, 0, pos[axis] - x[0], prm.init_pos_sigma_m ** 2)
            self._step(axis, 1, vel[axis] - x[1], prm.init_vel_sigma_m_s ** 2)
        self.reset_count += 1

    def move_origin(self, delta_ned) -> None:
        """The local frame's origin moved by `delta_ned` (m, in the old frame): positions, the GPS-delay
        ring and the baro offset follow, covariances stay (a change of frame, not of knowledge)."""
        delta = tuple(delta_ned)
        if not all(map(math.isfinite, delta)):
            self.ignored_count += 1
            return
        for axis in range(3):
            self._x[axis][0] -= delta[axis]
            self._shift[axis] -= delta[axis]  # the ring stores x − shift: its positions move with x
        self._x[2][3] -= delta[2]  # h = −p_down + offset keeps its value

    # ---- internals -------------------------------------------------------------------------------------

    def _advance_clock(self, time_s: float) -> None:
        if time_s > self._time_s:
            self._time_s = time_s

    def _past_state(self, time_s: float) -> list[float]:
        """Ring entry (pn pe pd vn ve vd, minus the shift) nearest `time_s`: the newest not after it."""
        history = self._history
        if not history:
            s = self._shift
            return [self._x[i][0] - s[i] for i in range(3)] + [self._x[i][1] - s[3 + i] for i in range(3)]
        limit = time_s + 0.5 * self._dt_s
        for entry in reversed(history):
            if entry[0] <= limit:
                return list(entry[1:])
        return list(history[0][1:])  # older than the ring: the oldest is the best there is

    def _correct(self, axis: int, h, innovation: float, variance: float) -> None:
        """Scalar Kalman update of one axis; the history moves with the position and velocity."""
        x, P = self._x[axis], self._P[axis]
        n = len(x)
        ph = [sum(map(mul, row, h)) for row in P]  # map stops at the shorter: h is cut to n
        s = sum(map(mul, ph, h)) + variance
        gain = [v / s for v in ph]
        for i in range(n):
            g = gain[i]
            x[i] += g * innovation
            row = P[i]
            for j in range(i, n):
                row[j] = P[j][i] = row[j] - g * ph[j]
        self._shift[axis] += gain[0] * innovation
        self._shift[3 + axis] += gain[1] * innovation

    def _rejected_too_long(self, sensor: str, accepted: bool) -> bool:
        """Update the failure timer of `sensor`; True once all its samples failed their gate for `reject_reset_s`."""
        since = self._failing_since_s[sensor]
        if accepted or since is None:
            self._failing_since_s[sensor] = None if accepted else self._time_s
            return False
        if self._time_s - since < self.params.reject_reset_s:
            return False
        self._failing_since_s[sensor] = None
        return True

    def _step(self, axis: int, index: int, delta: float, variance: float) -> None:
        """Step the position (index 0) or velocity (1) of an axis, and the history; restart its variance."""
        x, P = self._x[axis], self._P[axis]
        x[index] += delta
        self._shift[3 * index + axis] += delta
        for j in range(len(x)):
            P[index][j] = P[j][index] = 0.0
        P[index][index] = variance
        if axis == 2 and index == 0:
            x[3] += delta  # baro altitude −p + offset unchanged: the baro agrees with the new height,
            self._correlate_baro_offset()  # but no longer claims to know the absolute height

    def _reset_to_gps(self, past, z_pos, z_vel, var_pos, var_vel: float, axes) -> None:
        """Move `axes` so that they match the GPS at the measurement time, carried to now."""
        shift = self._shift
        for axis in axes:
            self._step(axis, 0, z_pos[axis] - (past[axis] + shift[axis]), var_pos[axis])
            self._step(axis, 1, z_vel[axis] - (past[3 + axis] + shift[3 + axis]), var_vel)
        now = self._time_s
        if 0 in axes:
            self._last_gps_pos_s = self._last_horiz_aid_s = now
        if 2 in axes:
            self._last_vert_aid_s = now
        self.reset_count += 1

    def _correlate_baro_offset(self) -> None:
        """offset = h + p_down: its covariance follows the height's, so the baro alone fixes no height."""
        P = self._P[2]
        for j in range(3):
            P[3][j] = P[j][3] = P[0][j]
        P[3][3] = P[0][0] + self.params.baro_noise_m ** 2

    def _init_baro_offset(self, altitude_m: float) -> None:
        self._x[2][3] = altitude_m + self._x[2][0]
        self._correlate_baro_offset()
        self._baro_initialised = True
        self._failing_since_s["baro"] = None
        self._ratio_baro = 0.0
        self._last_vert_aid_s = self._time_s

    # ---- read-outs -------------------------------------------------------------------------------------

    @property
    def time_s(self) -> float:
        return self._time_s

    @property
    def position_ned(self) -> tuple[float, float, float]:
        return self._x[0][0], self._x[1][0], self._x[2][0]

    @property
    def velocity_ned(self) -> tuple[float, float, float]:
        return self._x[0][1], self._x[1][1], self._x[2][1]

    @property
    def accel_bias_ned(self) -> tuple[float, float, float]:
        return self._x[0][2], self._x[1][2], self._x[2][2]

    @property
    def baro_offset_m(self) -> float:
        return self._x[2][3]

    @property
    def eph_m(self) -> float:
        return math.sqrt(max(0.0, self._P[0][0][0]) + max(0.0, self._P[1][0][0]))

    @property
    def epv_m(self) -> float:
        return math.sqrt(max(0.0, self._P[2][0][0]))

    def axis_state(self, axis: int) -> tuple[tuple[float, ...], tuple[tuple[float, ...], ...]]:
        """(state, covariance) of axis 0 N, 1 E, 2 D ([p, v, b] and, for D, the baro offset): for logs."""
        return tuple(self._x[axis]), tuple(tuple(row) for row in self._P[axis])

    @property
    def gps_ok(self) -> bool:
        return self._time_s - self._last_gps_pos_s <= self.params.gps_timeout_s

    @property
    def horizontal_valid(self) -> bool:
        return self._time_s - self._last_horiz_aid_s <= self.params.dead_reckoning_s

    @property
    def vertical_valid(self) -> bool:
        return self._time_s - self._last_vert_aid_s <= self.params.dead_reckoning_s

    @property
    def converged(self) -> bool:
        prm = self.params
        bias_sigma = math.sqrt(max(self._P[axis][2][2] for axis in range(3)))
        return (self.gps_ok and self.horizontal_valid and self.vertical_valid and self.eph_m <= prm.converged_eph_m
                and self.epv_m <= prm.converged_epv_m and bias_sigma <= prm.converged_accel_bias_sigma_m_s2)

    @property
    def pos_horiz_ratio(self) -> float:
        return self._ratio_horiz

    @property
    def pos_vert_ratio(self) -> float:
        return max(self._ratio_gps_vert, self._ratio_baro)

    @property
    def vel_ratio(self) -> float:
        return self._ratio_vel
