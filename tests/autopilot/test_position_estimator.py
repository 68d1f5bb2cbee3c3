"""The position estimator on synthetic flights with realistic sensor noise, and against filterpy; its compiled
kernels against the same source interpreted."""
import math
from dataclasses import dataclass

import numpy as np
import pytest

from tests.kernels import assert_compiled_once, script_output
from filterpy.kalman import KalmanFilter

from autopilot import estimator_kernels as K
from autopilot.control.model import euler_to_quat, quat_to_rotation
from autopilot.position_estimator import (GRAVITY_M_S2, PositionEstimator, PositionEstimatorParams,
                                          kinematic_acceleration_ned)

DT_S = 0.002  # 500 Hz
GPS_EVERY = 50  # 10 Hz
BARO_EVERY = 10  # 50 Hz
DELAY_STEPS = 50  # 100 ms
ACCEL_SIGMA, ACCEL_BIAS = 0.3, (0.1, -0.1, 0.1)
GPS_SIGMA, GPS_VEL_SIGMA = (0.5, 0.5, 0.8), 0.1
BARO_SIGMA, BARO_OFFSET_M = 0.1, 2.0


def _leg(delta_m, speed_m_s=3.0, accel_m_s2=1.5):
    """Constant-acceleration segments of a rest-to-rest straight move (trapezoidal speed)."""
    dist = float(np.linalg.norm(delta_m))
    unit = np.asarray(delta_m, dtype=float) / dist
    ramp_s = speed_m_s / accel_m_s2
    cruise_s = (dist - speed_m_s * ramp_s) / speed_m_s
    return [(ramp_s, accel_m_s2 * unit), (cruise_s, np.zeros(3)), (ramp_s, -accel_m_s2 * unit)]


def _hover(seconds):
    return [(seconds, np.zeros(3))]


SQUARE = [*_hover(10.0), *_leg((0, 0, -5), speed_m_s=1.0, accel_m_s2=1.0), *_hover(2.0),
          *_leg((20, 0, 0)), *_hover(2.0), *_leg((0, 20, 0)), *_hover(2.0), *_leg((-20, 0, 0)), *_hover(2.0),
          *_leg((0, -20, 0)), *_hover(2.0), *_leg((0, 0, 5), speed_m_s=1.0, accel_m_s2=1.0), *_hover(3.0)]


@dataclass
class Flight:
    pos: np.ndarray  # truth at step k (time k·dt)
    vel: np.ndarray
    accel: list  # measured kinematic acceleration over [k, k+1)
    gps: dict  # step of arrival -> (position, velocity), DELAY_STEPS old
    baro: dict  # step -> altitude up


def _fly(segments, seed=1):
    acc = np.concatenate([np.tile(a, (int(round(d / DT_S)), 1)) for d, a in segments])
    n = len(acc) + 1
    vel = np.zeros((n, 3))
    vel[1:] = np.cumsum(acc * DT_S, axis=0)
    pos = np.zeros((n, 3))
    pos[1:] = np.cumsum(vel[:-1] * DT_S + acc * 0.5 * DT_S ** 2, axis=0)
    rng = np.random.default_rng(seed)
    meas = acc + np.asarray(ACCEL_BIAS) + rng.normal(0.0, ACCEL_SIGMA, acc.shape)
    gps = {}
    for k in range(DELAY_STEPS, n, GPS_EVERY):
        m = k - DELAY_STEPS
        gps[k] = (tuple(pos[m] + rng.normal(0.0, GPS_SIGMA)), tuple(vel[m] + rng.normal(0.0, GPS_VEL_SIGMA, 3)))
    baro = {k: -pos[k, 2] + BARO_OFFSET_M + rng.normal(0.0, BARO_SIGMA) for k in range(0, n, BARO_EVERY)}
    return Flight(pos, vel, [tuple(a) for a in meas], gps, baro)


def _run(flight, est=None, gps_steps=None, gps_edit=None, on_step=None):
    """Feed the flight to an estimator; the estimate after each step. `gps_steps`: which GPS samples arrive."""
    est = est or PositionEstimator()
    n = len(flight.accel) + 1
    pos, vel = np.zeros((n, 3)), np.zeros((n, 3))
    for k in range(n):
        if k > 0:
            est.predict(flight.accel[k - 1], DT_S)
        t = k * DT_S
        if k in flight.baro:
            est.update_baro(t, flight.baro[k])
        if k in flight.gps and (gps_steps is None or gps_steps(k)):
            p, v = flight.gps[k] if gps_edit is None else gps_edit(k, *flight.gps[k])
            est.update_gps(t, p, v, GPS_SIGMA[0], GPS_SIGMA[2], 3)
        pos[k], vel[k] = est.position_ned, est.velocity_ned
        if on_step is not None:
            on_step(k, est)
    return est, pos, vel


def _errors(flight, pos, vel, start_s=0.0, end_s=None):
    a, b = int(start_s / DT_S), None if end_s is None else int(end_s / DT_S)
    pe = np.linalg.norm(pos[a:b] - flight.pos[a:b], axis=1)
    ve = np.linalg.norm(vel[a:b] - flight.vel[a:b], axis=1)
    return math.sqrt(np.mean(pe ** 2)), pe.max(), math.sqrt(np.mean(ve ** 2)), ve.max()


HOVER = _hover(30.0)
FLIGHT_START_S = 10.0  # SQUARE: the hover before the climb and the square


def test_hover_converges_learns_bias_and_baro_offset():
    flight = _fly(HOVER)
    converged = []
    est, pos, vel = _run(flight, on_step=lambda k, e: converged.append(e.converged))
    first = converged.index(True)
    assert 1.0 < first * DT_S < 2.5 and all(converged[first:])  # measured 1.9 s (the bias σ is the last)
    assert _errors(flight, pos, vel, start_s=0.3)[1] < 1.5  # from the first fix on (a one-sample reset)
    rms_p, max_p, rms_v, max_v = _errors(flight, pos, vel, start_s=first * DT_S)
    assert rms_p < 0.2 and max_p < 0.6 and rms_v < 0.08 and max_v < 0.25  # seed 1: 0.13, 0.46, 0.05, 0.17
    assert np.allclose(est.accel_bias_ned, ACCEL_BIAS, atol=0.02)
    assert abs(est.baro_offset_m - BARO_OFFSET_M) < 0.1
    assert est.eph_m < 0.2 and est.epv_m < 0.15  # the covariance's own 1σ is about the error seen
    assert est.gps_rejected_count == est.baro_rejected_count == est.ignored_count == 0


@pytest.mark.parametrize("seed", [1, 2])
def test_square_with_climbs_stays_within_measured_bounds(seed):
    flight = _fly(SQUARE, seed=seed)
    ratios = []
    est, pos, vel = _run(flight, on_step=lambda k, e: ratios.append((e.pos_horiz_ratio, e.pos_vert_ratio,
                                                                      e.vel_ratio)) if k in flight.gps else None)
    rms_p, max_p, rms_v, max_v = _errors(flight, pos, vel, start_s=FLIGHT_START_S)
    # measured over seeds 1-8: RMS 0.10-0.15 m, max 0.17-0.26 m, 0.042-0.048 m/s, 0.09-0.13 m/s
    assert rms_p < 0.2 and max_p < 0.35 and rms_v < 0.065 and max_v < 0.18
    altitude_error = np.abs(pos[int(FLIGHT_START_S / DT_S):, 2] - flight.pos[int(FLIGHT_START_S / DT_S):, 2])
    assert altitude_error.max() < 0.3
    assert np.max(ratios) < 0.8  # nothing near its gate in normal flight (measured up to 0.75)
    # an honest covariance: innovation² / variance of N and E is the larger of two χ²(1), mean 1 + 2/π
    gate2 = PositionEstimatorParams().gps_pos_gate_sigma ** 2
    assert 1.3 < np.mean([r[0] for r in ratios[int(FLIGHT_START_S) * 10:]]) * gate2 < 2.0  # measured 1.55-1.76
    assert est.gps_rejected_count == est.baro_rejected_count == 0 and est.reset_count == 1  # the first fix
    assert est.horizontal_valid and est.vertical_valid and est.gps_ok and est.converged


def test_delay_compensation_measurably_helps():
    flight = _fly(SQUARE)
    _, pos, vel = _run(flight)
    _, pos0, vel0 = _run(flight, PositionEstimator(PositionEstimatorParams(gps_delay_s=0.0)))
    with_delay = _errors(flight, pos, vel, start_s=FLIGHT_START_S)
    without = _errors(flight, pos0, vel0, start_s=FLIGHT_START_S)
    assert with_delay[0] < 0.6 * without[0]  # measured 0.114 m vs 0.230 m RMS
    assert with_delay[2] < 0.8 * without[2]  # 0.046 vs 0.079 m/s


def test_converges_from_a_wrong_state_by_fusion_not_reset():
    flight = _fly(SQUARE)
    at = int(20.0 / DT_S)  # mid-leg, moving at 3 m/s

    def wrong_reset(k, est):
        if k == at:
            est.reset(tuple(flight.pos[k] + (8.0, -6.0, 3.0)), tuple(flight.vel[k] + (1.0, -1.0, 0.5)))

    est, pos, vel = _run(flight, on_step=wrong_reset)
    err = np.linalg.norm(pos - flight.pos, axis=1)
    assert err[at + 1] > 10.0
    assert err[at + int(1.5 / DT_S):].max() < 0.5  # measured: below 0.5 m within 0.2-1.2 s
    assert err[at + int(3.0 / DT_S):].max() < 0.35  # as if nothing happened
    assert np.linalg.norm(vel - flight.vel, axis=1)[at + int(1.5 / DT_S):].max() < 0.15
    assert est.gps_rejected_count == 0 and est.reset_count == 2  # the first fix and ours: no GPS reset


def _gps_jump(start_s, end_s=math.inf, north_m=50.0):
    def edit(k, p, v):
        return ((p[0] + north_m, p[1], p[2]), v) if start_s <= k * DT_S < end_s else (p, v)
    return edit


def test_converged_is_the_pre_arm_check_of_the_read_outs():
    """`converged` (one compiled call with the validity flags) is GPS ok, both valid, and eph, epv and the largest
    accelerometer-bias σ under their limits, step by step through a GPS loss and back; tightening one limit at a
    time makes it false where that read-out is over it."""
    prm = PositionEstimatorParams()
    seen, tight = [], []

    def check(k, e):
        bias_sigma = math.sqrt(max(e.axis_state(axis)[1][2][2] for axis in range(3)))
        expected = (e.gps_ok and e.horizontal_valid and e.vertical_valid and e.eph_m <= prm.converged_eph_m
                    and e.epv_m <= prm.converged_epv_m and bias_sigma <= prm.converged_accel_bias_sigma_m_s2)
        seen.append((e.converged, expected))
        if k % 500 == 0 and e.converged:
            for name, value in (("converged_eph_m", e.eph_m), ("converged_epv_m", e.epv_m),
                                ("converged_accel_bias_sigma_m_s2", bias_sigma)):
                setattr(prm, name, value * 0.999)
                tight.append(e.converged)
                setattr(prm, name, getattr(PositionEstimatorParams(), name))

    _run(_fly(SQUARE), PositionEstimator(prm), gps_steps=lambda k: not 30.0 <= k * DT_S < 38.0, on_step=check)
    assert all(got == expected for got, expected in seen)
    assert 0 < sum(got for got, _ in seen) < len(seen) and tight and not any(tight)


@pytest.mark.parametrize("bias_variances", [(0.0, math.nan, 4.0), (-1e-12, math.nan, 0.5), (math.nan, 0.0, 0.0),
                                            (0.0, 0.0, math.nan), (-1e-12, 0.0, 0.0), (1e-4, 2e-4, 1e-4),
                                            (1e-4, 0.01, 1e-4)])
def test_converged_takes_the_largest_bias_variance_as_python_max_does(bias_variances):
    """The largest accelerometer-bias variance, taken as Python's max(a, b, c) takes it (a NaN that is not first is
    passed over); a negative one (no σ) is not converged, where the read-outs' square root would raise."""
    est, _, _ = _run(_fly(_hover(3.0)))
    assert est.converged
    for axis, variance in enumerate(bias_variances):
        est._P[axis, 2, 2] = variance
    largest = max(*bias_variances)
    limit = PositionEstimatorParams().converged_accel_bias_sigma_m_s2
    assert est.converged == (largest >= 0.0 and math.sqrt(largest) <= limit)


def test_gating_rejects_a_50_m_gps_jump():
    flight = _fly(SQUARE)
    seen = {}
    est, pos, vel = _run(flight, gps_edit=_gps_jump(30.0, 32.0),
                         on_step=lambda k, e: seen.setdefault(k, (e.pos_horiz_ratio, e.gps_ok, e.horizontal_valid)))
    assert est.gps_rejected_count == 20 and est.reset_count == 1  # every jumped sample, no reset
    assert _errors(flight, pos, vel, start_s=FLIGHT_START_S)[1] < 0.35  # as without the jump
    ratio, gps_ok, horizontal_valid = seen[int(31.0 / DT_S)]
    assert ratio > 100.0 and not gps_ok and horizontal_valid  # the velocity still aids
    assert seen[int(33.0 / DT_S)][1]


def test_gps_rejected_for_longer_than_the_timeout_resets_to_it():
    flight = _fly(SQUARE)
    est, pos, vel = _run(flight, gps_edit=_gps_jump(30.0))
    assert est.reset_count == 2 and est.gps_rejected_count == 51  # 30.0-35.0 s, then the reset
    shifted = flight.pos + (50.0, 0.0, 0.0)
    assert np.linalg.norm(pos - shifted, axis=1)[int(36.0 / DT_S):].max() < 0.5  # measured 0.18-0.33 m


def test_gps_loss_dead_reckons_then_invalidates_then_recovers():
    flight = _fly(SQUARE)
    lost, back = 30.0, 38.0  # during the second leg's cruise and turn
    dr = PositionEstimatorParams().dead_reckoning_s
    flags = []
    est, pos, vel = _run(flight, gps_steps=lambda k: not lost <= k * DT_S < back,
                         on_step=lambda k, e: flags.append((e.horizontal_valid, e.vertical_valid, e.gps_ok)))
    err = np.linalg.norm(pos - flight.pos, axis=1)
    last_fix = lost - 0.1
    invalid_from = next(k for k in range(int(lost / DT_S), len(flags)) if not flags[k][0]) * DT_S
    assert invalid_from == pytest.approx(last_fix + dr, abs=2 * DT_S)
    assert err[int(lost / DT_S):int(invalid_from / DT_S)].max() < 0.6  # measured 0.19-0.40 m over 5 s
    assert not flags[int(lost / DT_S) + int(0.6 / DT_S)][2]  # gps_ok gone after its timeout
    assert all(f[1] for f in flags[int(lost / DT_S):int(back / DT_S)])  # the baro keeps the height
    assert all(f[0] for f in flags[int(back / DT_S):])
    assert err[int((back + 1.0) / DT_S):].max() < 0.4  # measured 0.22-0.31 m
    assert est.reset_count == 2  # the first fix and the restart after the loss


@pytest.mark.parametrize("axis", [0, 2])
def test_one_axis_matches_filterpy(axis):
    """Same data through filterpy's KalmanFilter with F, B, Q, H, R written from the module docstring."""
    flight = _fly(SQUARE[:4], seed=5)  # hover, climb
    prm = PositionEstimatorParams(gps_delay_s=0.0)
    n = 4 if axis == 2 else 3
    kf = KalmanFilter(dim_x=n, dim_z=1)
    h = 0.5 * DT_S ** 2
    kf.F = np.eye(n)
    kf.F[0, 1], kf.F[0, 2], kf.F[1, 2] = DT_S, -h, -DT_S
    kf.B = np.zeros((n, 1))
    kf.B[0, 0], kf.B[1, 0] = h, DT_S
    q = prm.accel_noise_m_s2_rt_hz ** 2
    kf.Q = np.zeros((n, n))
    kf.Q[:2, :2] = q * np.array([[DT_S ** 3 / 3, DT_S ** 2 / 2], [DT_S ** 2 / 2, DT_S]])
    kf.Q[2, 2] = prm.accel_bias_noise_m_s3_rt_hz ** 2 * DT_S
    if n == 4:
        kf.Q[3, 3] = prm.baro_offset_noise_m_rt_s ** 2 * DT_S
    h_pos, h_vel, h_baro = np.eye(n)[:1], np.eye(n)[1:2], np.array([[-1.0, 0.0, 0.0, 1.0]])
    var_pos = (prm.gps_pos_noise_m if axis < 2 else prm.gps_alt_noise_m) ** 2
    start = 2 * GPS_EVERY  # after the first fix and the baro's initialisation
    worst = [0.0, 0.0]

    def mirror(k, est):
        x, cov = est.axis_state(axis)
        if k == start:
            kf.x, kf.P = np.array(x, dtype=float).reshape(n, 1), np.array(cov)
        if k <= start:
            return
        kf.predict(u=np.array([[flight.accel[k - 1][axis]]]))
        if axis == 2 and k in flight.baro:
            kf.update(np.array([[flight.baro[k]]]), R=prm.baro_noise_m ** 2, H=h_baro)
        if k in flight.gps:
            p, v = flight.gps[k]
            kf.update(np.array([[p[axis]]]), R=var_pos, H=h_pos)
            kf.update(np.array([[v[axis]]]), R=prm.gps_vel_noise_m_s ** 2, H=h_vel)
        worst[0] = max(worst[0], np.abs(kf.x.ravel() - x).max())
        worst[1] = max(worst[1], np.abs(kf.P - np.array(cov)).max())

    est, _, _ = _run(flight, PositionEstimator(prm), on_step=mirror)
    assert est.gps_rejected_count == est.baro_rejected_count == 0
    assert worst[0] < 1e-9 and worst[1] < 1e-9  # measured 2e-14 and 1e-16


def test_non_finite_inputs_are_ignored_and_counted():
    est = PositionEstimator()
    flight = _fly(_hover(3.0))
    _run(flight, est)
    before = est.position_ned, est.velocity_ned
    est.update_gps(3.1, (math.nan, 0.0, 0.0), (0.0, 0.0, 0.0), 0.5, 0.8, 3)
    est.update_gps(3.1, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), math.inf, 0.8, 3)
    est.update_baro(3.1, math.nan)
    est.update_baro(math.nan, 1.0)
    est.reset((math.nan, 0.0, 0.0), (0.0, 0.0, 0.0))
    est.predict((0.0, 0.0, 0.0), math.nan)
    assert (est.position_ned, est.velocity_ned) == before and est.ignored_count == 6
    est.predict((math.nan, math.inf, -math.inf), DT_S)  # a dropped sample: the last good one is used
    assert est.ignored_count == 7
    values = (*est.position_ned, *est.velocity_ned, est.eph_m, est.epv_m, est.pos_horiz_ratio, est.vel_ratio)
    assert all(math.isfinite(v) for v in values) and est.horizontal_valid


def test_no_fix_is_no_update():
    est = PositionEstimator()
    assert not est.update_gps(0.1, (30.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.5, 0.8, 2)
    assert est.position_ned == (0.0, 0.0, 0.0) and not est.horizontal_valid and not est.gps_ok
    assert not est.converged


def test_kinematic_acceleration_removes_gravity_through_the_attitude():
    rot = quat_to_rotation(euler_to_quat((0.3, -0.2, 1.1)))
    accel = np.array([0.5, -1.0, -0.4])
    specific_force_body = np.array(rot).T @ (accel - (0.0, 0.0, GRAVITY_M_S2))
    assert np.allclose(kinematic_acceleration_ned(rot, tuple(specific_force_body)), accel, atol=1e-12)


def test_a_baro_step_is_rejected_then_relearned_as_offset():
    flight = _fly(SQUARE)
    for k in flight.baro:
        if k * DT_S >= 30.0:
            flight.baro[k] += 15.0  # a pressure step: weather, a door, ground effect
    est, pos, _ = _run(flight)
    assert est.baro_rejected_count == 251  # 5 s at 50 Hz, then the offset restarts from the baro
    assert abs(est.baro_offset_m - (BARO_OFFSET_M + 15.0)) < 0.1
    assert np.abs(pos[:, 2] - flight.pos[:, 2])[int(FLIGHT_START_S / DT_S):].max() < 0.3  # measured 0.17


def test_a_persistent_gps_altitude_jump_resets_the_height_and_the_baro_follows():
    flight = _fly(SQUARE)
    est, pos, _ = _run(flight, gps_edit=lambda k, p, v: ((p[0], p[1], p[2] - 20.0), v) if k * DT_S >= 30.0 else (p, v))
    assert est.gps_rejected_count == 51 and est.reset_count == 2 and est.baro_rejected_count == 0
    after = int(36.0 / DT_S)
    assert np.abs(pos[after:, 2] - (flight.pos[after:, 2] - 20.0)).max() < 0.6  # measured 0.17-0.49
    assert abs(est.baro_offset_m - (BARO_OFFSET_M - 20.0)) < 0.1


def test_kernels_are_compiled_once():
    """The filter runs in the compiled kernels (explicit signatures: loaded at import, never recompiled)."""
    assert_compiled_once(K.predict, K.predict_attitude, K.update_gps, K.update_baro, K.reset, K.move_origin,
                   K.aided_within, K.validity, K.kinematic_acceleration_ned)


def test_predict_attitude_is_predict_on_the_kinematic_acceleration():
    flight = _fly(_hover(2.0), seed=4)
    rng = np.random.default_rng(4)
    one, two = PositionEstimator(), PositionEstimator()
    for k, accel in enumerate(flight.accel):
        q = euler_to_quat(tuple(rng.uniform(-0.5, 0.5, 3).tolist()))
        f_body = tuple(np.array(quat_to_rotation(q)).T @ (np.array(accel) - (0.0, 0.0, GRAVITY_M_S2)))
        one.predict_attitude(q, f_body, DT_S)
        two.predict(kinematic_acceleration_ned(quat_to_rotation(q), f_body), DT_S)
        if k in flight.gps:
            for est in (one, two):
                est.update_gps(k * DT_S, *flight.gps[k], 0.5, 0.8, 3)
        assert one.position_ned == two.position_ned and one.velocity_ned == two.velocity_ned


def test_read_outs_are_python_floats():
    est, _, _ = _run(_fly(_hover(3.0)))
    for values in (est.position_ned, est.velocity_ned, est.accel_bias_ned, *est.axis_state(2)[1]):
        assert type(values) is tuple and all(type(v) is float for v in values)
    assert all(type(v) is float for v in (est.time_s, est.eph_m, est.epv_m, est.baro_offset_m, est.vel_ratio))
    assert all(type(v) is int for v in (est.reset_count, est.ignored_count, est.gps_rejected_count))
    assert all(type(v) is bool for v in (est.converged, est.horizontal_valid, est.vertical_valid, est.gps_ok))
    assert len(est.axis_state(0)[0]) == 3 and len(est.axis_state(2)[0]) == 4


# Run in-process (compiled) and in a child with NUMBA_DISABLE_JIT=1 (interpreted): convergence, a climb and a
# leg, a persistent GPS jump (rejections, then a reset), a baro step (an offset restart), a GPS gap, a manual
# reset, a moved origin and non-finite inputs.
FLIGHT = r'''
import json, math
from tests.autopilot.test_position_estimator import SQUARE, DT_S, _fly, _run
flight = _fly(SQUARE[:8], seed=6)
for k in flight.baro:
    if k * DT_S >= 20.0:
        flight.baro[k] += 10.0
out = []
def on_step(k, e):
    if k == 9000:
        e.reset((1.0, 2.0, -3.0), (0.5, 0.0, 0.0))
    if k == 9500:
        e.move_origin((3.0, -1.0, 0.5))
    if k == 9600:
        e.predict((math.nan, 0.0, 0.0), DT_S)
    if k % 25 == 0:
        out.append([*e.position_ned, *e.velocity_ned, *e.axis_state(2)[0], *sum(e.axis_state(2)[1], ()),
                    *sum(e.axis_state(0)[1], ()), e.pos_horiz_ratio, e.pos_vert_ratio, e.vel_ratio,
                    *map(bool, (e.converged, e.horizontal_valid, e.vertical_valid, e.gps_ok)), e.time_s])
edit = lambda k, p, v: ((p[0] + 30.0, p[1], p[2]), v) if k * DT_S >= 12.0 else (p, v)
est, _, _ = _run(flight, gps_edit=edit, gps_steps=lambda k: not 24.0 <= k * DT_S < 25.0, on_step=on_step)
out.append([est.gps_rejected_count, est.baro_rejected_count, est.ignored_count, est.reset_count])
print(json.dumps(out))
'''


def test_compiled_and_interpreted_source_agree_bit_for_bit():
    """No fastmath and the same operation order: NUMBA_DISABLE_JIT=1 runs estimator_kernels.py as Python with
    the same results to the last bit, through rejections, resets and an offset restart."""
    interpreted = script_output(FLIGHT, jit=False)
    compiled = script_output(FLIGHT, jit=True)
    assert compiled == interpreted
    gps_rejected, baro_rejected, ignored, resets = compiled[-1]
    assert gps_rejected > 20 and baro_rejected > 200 and ignored == 1 and resets == 4  # first fix, reset, 2 GPS
