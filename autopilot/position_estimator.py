"""Position, velocity and altitude estimation: a Kalman filter, compiled, pure and clock-free.

Inputs, all in local NED about home (DESIGN §10), SI units:

* `predict(accel_ned_m_s2, dt_s)` every control step: the *kinematic* acceleration R·f_body + g, from the
  attitude estimate and the accelerometer (`kinematic_acceleration_ned` computes it). Or
  `predict_attitude(q, specific_force_body, dt_s)` from the attitude quaternion, the same in one call.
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
  a fraction of the cost (3×3 and 4×4 covariances: about 150 ns of compiled arithmetic per 500 Hz step,
  the rest of a call is Numba's argument handling). What the NED bias gives up is the body-frame bias:
  after a yaw change the bias is re-learned through its random walk (`accel_bias_noise_m_s3_rt_hz`), as it
  also absorbs the slow tilt error of the attitude estimate.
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

Implementation: the filter's math is compiled, in `estimator_kernels` (`predict`, `update_gps`,
`update_baro`, `reset`, `move_origin`: one call each); this class holds the state in one float64 array
(layout `estimator_kernels.S_*`, `X`, `COV`, `SHIFT`, `RING`), packs the parameters at every call, and keeps
the position and velocity each call returns as tuples of Python floats, so reading them costs nothing.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import estimator_kernels as _k
from .control.live import LiveArgs
from .control.model import GRAVITY_M_S2, float3
from .kernel_call import entry_point

_predict_attitude = entry_point(_k.predict_attitude)  # the hot path: called once per 2 ms step
# and the calls of every GPS and barometer sample and of the commander's checks (50 Hz): no dispatcher either
_update_gps, _update_baro, _validity = (entry_point(kernel) for kernel in (_k.update_gps, _k.update_baro,
                                                                            _k.validity))

HISTORY_LEN = _k.HISTORY_LEN  # past states kept for the GPS delay: 0.5 s at 500 Hz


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
    try:
        return _k.kinematic_acceleration_ned(rotation_body_to_ned, specific_force_body_m_s2, GRAVITY_M_S2)
    except TypeError:  # not tuples of floats (lists, arrays): the kernel's signature wants tuples
        rot = tuple(tuple(float(c) for c in row) for row in rotation_body_to_ned)
        return _k.kinematic_acceleration_ned(rot, float3(specific_force_body_m_s2), GRAVITY_M_S2)


class PositionEstimator:
    """Per-axis Kalman filter on accelerometer, GPS and barometer (design in the module docstring)."""

    def __init__(self, params: PositionEstimatorParams | None = None):
        self.params = params if params is not None else PositionEstimatorParams()
        p = self.params
        self._buf = _k.new_position_state(p.init_pos_sigma_m, p.init_vel_sigma_m_s, p.init_accel_bias_sigma_m_s2)
        self._x = self._buf[_k.X:_k.COV].reshape(3, 4)  # views for the read-outs
        self._P = self._buf[_k.COV:_k.SHIFT].reshape(3, 4, 4)
        self._prm = np.zeros(_k.K_SIZE)
        self._packed = LiveArgs(self._pack, self.params)
        self._position = self._velocity = (0.0, 0.0, 0.0)

    def _packed_params(self) -> np.ndarray:
        """The parameters the measurement kernels read (K_*), as they are now (packed again when one changed)."""
        return self._packed.get()

    def _pack(self) -> np.ndarray:
        p, k = self.params, self._prm
        k[_k.K_GPS_POS_NOISE], k[_k.K_GPS_ALT_NOISE], k[_k.K_GPS_VEL_NOISE] = (
            p.gps_pos_noise_m, p.gps_alt_noise_m, p.gps_vel_noise_m_s)
        k[_k.K_BARO_NOISE] = p.baro_noise_m
        k[_k.K_GPS_POS_GATE], k[_k.K_GPS_VEL_GATE], k[_k.K_BARO_GATE] = (
            p.gps_pos_gate_sigma, p.gps_vel_gate_sigma, p.baro_gate_sigma)
        k[_k.K_GPS_DELAY], k[_k.K_DEAD_RECKONING], k[_k.K_REJECT_RESET] = (
            p.gps_delay_s, p.dead_reckoning_s, p.reject_reset_s)
        k[_k.K_INIT_POS_SIGMA], k[_k.K_INIT_VEL_SIGMA] = p.init_pos_sigma_m, p.init_vel_sigma_m_s
        return k

    # ---- prediction ------------------------------------------------------------------------------------

    def predict(self, accel_ned_m_s2, dt_s: float) -> None:
        a0, a1, a2 = accel_ned_m_s2
        p = self.params
        self._position, self._velocity = _k.predict(self._buf, a0, a1, a2, dt_s, p.accel_noise_m_s2_rt_hz,
                                                    p.accel_bias_noise_m_s3_rt_hz, p.baro_offset_noise_m_rt_s)

    def predict_attitude(self, q, specific_force_body_m_s2, dt_s: float) -> None:
        """`predict(kinematic_acceleration_ned(quat_to_rotation(q), f), dt_s)` in one compiled call, from the
        attitude quaternion q (w, x, y, z) body->NED and the accelerometer's specific force f (body)."""
        p = self.params
        try:
            self._position, self._velocity = _predict_attitude(
                self._buf, q, specific_force_body_m_s2, GRAVITY_M_S2, dt_s, p.accel_noise_m_s2_rt_hz,
                p.accel_bias_noise_m_s3_rt_hz, p.baro_offset_noise_m_rt_s)
        except TypeError:  # not tuples of floats (lists, arrays): the kernel's signature wants tuples
            self._position, self._velocity = _predict_attitude(
                self._buf, tuple(map(float, q)), float3(specific_force_body_m_s2), GRAVITY_M_S2, dt_s,
                p.accel_noise_m_s2_rt_hz, p.accel_bias_noise_m_s3_rt_hz, p.baro_offset_noise_m_rt_s)

    def prediction_args(self, predict: bool) -> tuple:
        """`predict_attitude`'s arguments but q, f and dt, for the lockstep's compiled answer, which runs the
        prediction in its own call when `predict` (`answer_kernels`); its result comes back through `predicted`."""
        p = self.params
        return (predict, self._buf, GRAVITY_M_S2, p.accel_noise_m_s2_rt_hz, p.accel_bias_noise_m_s3_rt_hz,
                p.baro_offset_noise_m_rt_s)

    def measurement_args(self) -> np.ndarray:
        """`update_baro`'s and `update_gps`' parameters (K_*), for a caller that fuses the barometer or the GPS
        in compiled code; its result comes back through `predicted`."""
        return self._packed_params()

    def predicted(self, position_ned, velocity_ned) -> None:
        """What a `predict_attitude` run elsewhere on this estimate's buffer returned."""
        self._position, self._velocity = position_ned, velocity_ned

    # ---- measurements ----------------------------------------------------------------------------------

    def update_gps(self, time_s: float, position_ned_m, velocity_ned_m_s, eph_m: float, epv_m: float,
                   fix_type: int) -> bool:
        """Fuse one GPS sample (`gps_delay_s` old); True when any part of it was used."""
        if fix_type < 3:
            return False
        used, self._position, self._velocity = _update_gps(
            self._buf, self._packed_params(), time_s, float3(position_ned_m), float3(velocity_ned_m_s), eph_m, epv_m)
        return used

    def update_baro(self, time_s: float, altitude_m: float) -> bool:
        """Fuse one barometric altitude (up, above the start point, offset unknown); True when used."""
        used, self._position, self._velocity = _update_baro(self._buf, self._packed_params(), time_s, altitude_m)
        return used

    def reset(self, position_ned, velocity_ned) -> None:
        """Put the estimate at a known position and velocity with the initial uncertainty (bias kept)."""
        self._position, self._velocity = _k.reset(self._buf, self._packed_params(), float3(position_ned),
                                                  float3(velocity_ned))

    def move_origin(self, delta_ned) -> None:
        """The local frame's origin moved by `delta_ned` (m, in the old frame): positions, the GPS-delay
        ring and the baro offset follow, covariances stay (a change of frame, not of knowledge)."""
        self._position, self._velocity = _k.move_origin(self._buf, float3(delta_ned))

    # ---- read-outs -------------------------------------------------------------------------------------

    @property
    def time_s(self) -> float:
        return self._buf.item(_k.S_TIME)

    @property
    def position_ned(self) -> tuple[float, float, float]:
        return self._position

    @property
    def velocity_ned(self) -> tuple[float, float, float]:
        return self._velocity

    @property
    def accel_bias_ned(self) -> tuple[float, float, float]:
        return tuple(self._x[:, 2].tolist())

    @property
    def baro_offset_m(self) -> float:
        return self._x.item(2, 3)

    @property
    def eph_m(self) -> float:
        return math.sqrt(max(0.0, self._P.item(0, 0, 0)) + max(0.0, self._P.item(1, 0, 0)))

    @property
    def epv_m(self) -> float:
        return math.sqrt(max(0.0, self._P.item(2, 0, 0)))

    def axis_state(self, axis: int) -> tuple[tuple[float, ...], tuple[tuple[float, ...], ...]]:
        """(state, covariance) of axis 0 N, 1 E, 2 D ([p, v, b] and, for D, the baro offset): for logs."""
        n = 4 if axis == 2 else 3
        return tuple(self._x[axis, :n].tolist()), tuple(map(tuple, self._P[axis, :n, :n].tolist()))

    @property
    def validity(self) -> int:
        """`gps_ok`, `horizontal_valid`, `vertical_valid` and `converged` as the bits `estimator_kernels.V_*`:
        one call for the commander's checks."""
        p = self.params
        return _validity(self._buf, p.gps_timeout_s, p.dead_reckoning_s, p.converged_eph_m, p.converged_epv_m,
                         p.converged_accel_bias_sigma_m_s2)

    @property
    def gps_ok(self) -> bool:
        return bool(self.validity & _k.V_GPS_OK)

    @property
    def horizontal_valid(self) -> bool:
        return bool(self.validity & _k.V_HORIZONTAL)

    @property
    def vertical_valid(self) -> bool:
        return bool(self.validity & _k.V_VERTICAL)

    @property
    def converged(self) -> bool:
        return bool(self.validity & _k.V_CONVERGED)

    @property
    def pos_horiz_ratio(self) -> float:
        return self._buf.item(_k.S_RATIO + _k.R_HORIZ)

    @property
    def pos_vert_ratio(self) -> float:
        return max(self._buf.item(_k.S_RATIO + _k.R_GPS_VERT), self._buf.item(_k.S_RATIO + _k.R_BARO))

    @property
    def vel_ratio(self) -> float:
        return self._buf.item(_k.S_RATIO + _k.R_VEL)

    def _count(self, index: int) -> int:
        return int(self._buf.item(_k.S_COUNT + index))

    @property
    def gps_rejected_count(self) -> int:
        return self._count(_k.C_GPS_REJECTED)

    @property
    def baro_rejected_count(self) -> int:
        return self._count(_k.C_BARO_REJECTED)

    @property
    def ignored_count(self) -> int:
        """Non-finite inputs (a non-finite acceleration is replaced by the last finite one)."""
        return self._count(_k.C_IGNORED)

    @property
    def reset_count(self) -> int:
        """Position/velocity jumps a position controller must absorb (GPS resets and `reset`)."""
        return self._count(_k.C_RESETS)
