"""Jerk-limited leg set-points: on the line, within the limits, continuous, and stopping exactly at the end."""
import copy
import math
import struct

import numpy as np
import pytest

from autopilot.control.trajectory import (Trajectory, TrajectoryLimits, braking_distance_rest, ieee_remainder,
                                         jerk_limited_step)

DT = 0.002
TOL = 1e-6


def _run(traj: Trajectory, max_s: float, until_arrived=True, on_step=None):
    rows = []
    for k in range(int(max_s / DT)):
        if on_step:
            on_step(k * DT, traj)
        sp = traj.step(DT)
        rows.append((*sp.position_ned, *sp.velocity_ned, *sp.acceleration_ned, traj.distance_to_go_m))
        if until_arrived and traj.arrived:
            break
    return np.array(rows)


def _check_limits(rows, v_max, a_max, j_max):
    v, a = rows[:, 3:6], rows[:, 6:9]
    assert np.linalg.norm(v, axis=1).max() <= v_max + TOL
    assert np.linalg.norm(a, axis=1).max() <= a_max + TOL
    jerk = np.linalg.norm(np.diff(a, axis=0), axis=1) / DT
    assert jerk.max() <= j_max * (1 + 1e-6)
    dv = np.linalg.norm(np.diff(v, axis=0), axis=1)
    assert dv.max() <= a_max * DT + TOL  # no velocity jump


def _cross_track(p, start, end):
    start, end = np.asarray(start, float), np.asarray(end, float)
    u = (end - start) / np.linalg.norm(end - start)
    rel = p - start
    return np.linalg.norm(rel - np.outer(rel @ u, u), axis=1)


def test_rest_to_rest_leg_is_a_time_optimal_s_curve():
    lim = TrajectoryLimits()
    traj = Trajectory(lim, (0.0, 0.0, -10.0))
    traj.start_leg((20.0, 0.0, -10.0), 3.0)
    rows = _run(traj, 20.0)
    assert traj.arrived and traj.distance_to_go_m == 0.0
    assert rows[-1, :3].tolist() == [20.0, 0.0, -10.0] and not rows[-1, 3:9].any()  # exactly at the end, at rest
    _check_limits(rows, 3.0, lim.acc_xy_m_s2, lim.jerk_m_s3)
    assert np.abs(rows[:, 1]).max() == 0.0 and np.abs(rows[:, 2] + 10.0).max() == 0.0  # on the line
    assert np.all(np.diff(rows[:, 0]) >= -1e-9)  # never backwards, no overshoot
    assert np.all(np.diff(rows[:, 9]) <= 1e-9)
    # 7-segment optimum: accelerate v/A + A/J each end, cruise the rest
    t_ramp = 3.0 / lim.acc_xy_m_s2 + lim.acc_xy_m_s2 / lim.jerk_m_s3
    t_opt = 2 * t_ramp + (20.0 - 3.0 * t_ramp) / 3.0
    duration = len(rows) * DT
    print(f"20 m leg at 3 m/s: {duration:.3f} s (time-optimal S-curve {t_opt:.3f} s)")
    assert t_opt - DT <= duration <= t_opt + 0.02


def test_braking_distance_matches_the_generator():
    """From cruise at v the generator needs exactly braking_distance_rest(v) to stop."""
    p, v, a = 0.0, 2.0, 0.0
    while not (p == 5.0 and v == 0.0):
        p, v, a, _ = jerk_limited_step(p, v, a, 5.0, 2.0, 3.0, 4.0, DT)
    assert braking_distance_rest(2.0, 3.0, 4.0) == pytest.approx(2.0 * math.sqrt(2.0 / 4.0))


@pytest.mark.parametrize("end, v_vertical", [((6.0, 8.0, -30.0), 3.0), ((3.0, -4.0, 20.0), 1.5)])
def test_climbing_and_descending_legs_obey_vertical_limits(end, v_vertical):
    lim = TrajectoryLimits()
    traj = Trajectory(lim, (0.0, 0.0, 0.0))
    traj.start_leg(end, 5.0)
    rows = _run(traj, 60.0)
    assert traj.arrived and rows[-1, :3].tolist() == pytest.approx(list(end), abs=1e-9)
    assert np.abs(rows[:, 5]).max() <= v_vertical + TOL
    assert np.abs(rows[:, 5]).max() >= v_vertical - 0.01  # the vertical limit is what binds
    assert np.abs(rows[:, 8]).max() <= min(lim.acc_up_m_s2, lim.acc_down_m_s2) + TOL
    assert _cross_track(rows[:, :3], (0, 0, 0), end).max() < 1e-9


def test_speed_change_mid_leg():
    lim = TrajectoryLimits()
    traj = Trajectory(lim, (0.0, 0.0, -10.0))
    traj.start_leg((0.0, 60.0, -10.0), 4.0)

    def change(t, tr):
        if abs(t - 6.0) < DT / 2:
            tr.set_speed(1.0)  # DO_CHANGE_SPEED down
        if abs(t - 16.0) < DT / 2:
            tr.set_speed(5.0)  # and up again

    rows = _run(traj, 60.0, on_step=change)
    speed = np.linalg.norm(rows[:, 3:6], axis=1)
    assert traj.arrived and rows[-1, :3].tolist() == [0.0, 60.0, -10.0]
    _check_limits(rows, 5.0, lim.acc_xy_m_s2, lim.jerk_m_s3)
    assert speed[int(5.9 / DT)] == pytest.approx(4.0, abs=1e-5)
    assert speed[int(9.0 / DT)] == pytest.approx(1.0, abs=1e-5)  # slowed within 3 s
    assert speed[int(19.0 / DT)] == pytest.approx(5.0, abs=1e-5)
    assert _cross_track(rows[:, :3], (0, 0, -10), (0, 60, -10)).max() < 1e-9


def test_new_leg_while_moving_is_continuous_and_converges_on_the_new_line():
    """A reposition at 4 m/s to a line at right angles: no velocity jump, then exactly on the new line."""
    lim = TrajectoryLimits()
    traj = Trajectory(lim, (0.0, 0.0, -10.0))
    traj.start_leg((30.0, 0.0, -10.0), 4.0)
    first = _run(traj, 4.0, until_arrived=False)
    start = traj.position_ned()
    end = (start[0], 40.0, -10.0)
    traj.start_leg(end, 3.0)
    second = _run(traj, 40.0)
    rows = np.vstack([first, second])
    # speed is capped per leg axis: while the cross motion brakes and the along one builds up
    # their sum may pass the old 4 m/s by a little (measured 4.016 m/s); a and jerk stay in the norms
    _check_limits(rows, 4.05, lim.acc_xy_m_s2, lim.jerk_m_s3)
    assert traj.arrived and second[-1, :3].tolist() == pytest.approx(list(end), abs=1e-9)
    xt = _cross_track(second[:, :3], start, end)
    braking = braking_distance_rest(4.0, lim.acc_xy_m_s2 / math.sqrt(3.0), lim.jerk_m_s3 / math.sqrt(3.0))
    assert xt.max() == pytest.approx(braking, rel=0.01)  # it had to brake across the new line first
    assert xt[-int(3.0 / DT):].max() < 1e-9  # and was back on it well before the end


def test_hold_brakes_smoothly_and_stays():
    lim = TrajectoryLimits()
    traj = Trajectory(lim, (0.0, 0.0, -10.0))
    traj.start_leg((50.0, 0.0, -10.0), 5.0)
    moving = _run(traj, 6.0, until_arrived=False)
    traj.hold()
    held = _run(traj, 10.0, until_arrived=False)
    rows = np.vstack([moving, held])
    _check_limits(rows, 5.0, lim.acc_xy_m_s2, lim.jerk_m_s3)
    assert traj.arrived
    stop = held[-1, :3]
    assert np.all(held[-int(3.0 / DT):, :3] == stop) and held[0, 0] < stop[0] < 50.0


def test_land_descends_at_land_speed_with_the_horizontal_held():
    lim = TrajectoryLimits()
    traj = Trajectory(lim, (3.0, 4.0, -10.0))
    traj.land()
    sps = [traj.step(DT) for _ in range(int(5.0 / DT))]
    assert all(math.isnan(sp.position_ned[2]) for sp in sps)  # vertical position not controlled
    assert all(sp.position_ned[:2] == (3.0, 4.0) for sp in sps)
    vz = np.array([sp.velocity_ned[2] for sp in sps])
    az = np.array([sp.acceleration_ned[2] for sp in sps])
    assert vz.max() <= lim.land_speed_m_s + TOL and vz[-1] == pytest.approx(lim.land_speed_m_s, abs=1e-5)
    assert np.abs(np.diff(az)).max() <= lim.jerk_m_s3 * DT + TOL
    assert not traj.arrived and traj.distance_to_go_m == math.inf


def test_land_called_while_arriving_reaches_the_land_point_first_then_descends():
    """The navigator starts a land item when the previous waypoint is within its acceptance radius: the
    set-point must still stop at the land point (no jump, no overshoot), then descend from rest."""
    lim = TrajectoryLimits()
    traj = Trajectory(lim, (0.0, 0.0, -10.0))
    traj.start_leg((0.0, 20.0, -10.0), 3.0)
    sps = []
    while traj.position_ned()[1] < 19.0:
        sps.append(traj.step(DT))
    traj.land(None, (0.0, 20.0, -10.0))
    sps += [traj.step(DT) for _ in range(int(15.0 / DT))]
    east = np.array([sp.position_ned[1] for sp in sps])
    assert east.max() <= 20.0 + TOL and east[-1] == pytest.approx(20.0, abs=1e-9)
    assert np.abs(np.diff(east)).max() <= 3.0 * DT + TOL  # no jump
    descending = [sp for sp in sps if math.isnan(sp.position_ned[2])]
    assert descending and all(abs(sp.velocity_ned[1]) < 1e-9 for sp in descending)
    assert descending[-1].velocity_ned[2] == pytest.approx(lim.land_speed_m_s, abs=1e-5)


def test_land_away_from_the_land_point_flies_there_at_its_height_first():
    traj = Trajectory(TrajectoryLimits(), (0.0, 0.0, -10.0))
    traj.land(None, (6.0, 0.0, 0.0))
    sps = [traj.step(DT) for _ in range(int(20.0 / DT))]
    first_descent = next(i for i, sp in enumerate(sps) if math.isnan(sp.position_ned[2]))
    assert all(sp.position_ned[2] == pytest.approx(-10.0) for sp in sps[:first_descent])
    assert sps[first_descent].position_ned[:2] == pytest.approx((6.0, 0.0), abs=1e-9)
    assert sps[-1].position_ned[:2] == pytest.approx((6.0, 0.0), abs=1e-9)


def test_too_fast_to_stop_it_overshoots_once_comes_to_rest_and_returns():
    """A leg that starts while the set-point still climbs at 1.46 m/s, 0.83 m from its end (a hold after a
    takeoff): braking cannot stop in time, so the set-point stops at rest beyond the end and comes back
    once. It used to reverse at full deceleration and swing ±0.25 m around the end for 20 s."""
    p, v, a = 0.0, 1.4622, -0.2742
    path = []
    for _ in range(int(5.0 / DT)):
        p, v, a, _ = jerk_limited_step(p, v, a, 0.8296, 1.5, 1.765, 2.309, DT)
        path.append((p, v))
    path = np.array(path)
    assert (p, v, a) == (0.8296, 0.0, 0.0)  # at rest on the end within 5 s
    reversals = np.count_nonzero(np.diff(np.sign(path[np.abs(path[:, 1]) > 1e-6, 1])))
    assert reversals == 1 and path[:, 0].min() >= 0.0 and path[:, 0].max() < 0.8296 + 0.25


def test_the_compiled_remainder_is_math_remainder_to_the_bit():
    """Numba has no `math.remainder`; `ieee_remainder` (compiled) gives its values bit for bit, halfway cases (ties
    to the even multiple) and signed zeros included."""
    rng = np.random.default_rng(3)
    two_pi = 2.0 * math.pi
    xs = [*rng.uniform(-60.0, 60.0, 20000), *rng.normal(0.0, 1e-6, 2000), 0.0, -0.0, math.pi, -math.pi, two_pi,
          3 * math.pi, -3 * math.pi, 5 * math.pi, 1e300, -1e-300]
    for x in xs:
        assert struct.pack("d", ieee_remainder(x, two_pi)) == struct.pack("d", math.remainder(x, two_pi)), x
    for x, y in ((5.0, 2.0), (7.0, 2.0), (-5.0, 2.0), (3.0, 2.0), (-3.0, 2.0), (1.0, math.inf), (-0.0, 1.0)):
        assert struct.pack("d", ieee_remainder(x, y)) == struct.pack("d", math.remainder(x, y)), (x, y)
    assert math.isnan(ieee_remainder(1.0, 0.0)) and math.isnan(ieee_remainder(math.inf, 1.0))
    assert math.isnan(ieee_remainder(math.nan, 1.0)) and math.isnan(ieee_remainder(1.0, math.nan))


def test_the_yaw_set_point_turns_at_the_rate_limit_the_short_way():
    """The leg's yaw is reached at MPC_YAWRAUTO_MAX along the shorter way round (across ±π), its rate reported;
    NaN keeps the yaw, and a set-point with none takes the asked yaw at once."""
    traj = Trajectory(yaw_rad=3.0)
    traj.start_leg((5.0, 0.0, 0.0), 1.0, yaw_rad=-3.0)  # 0.28 rad the short way, through π
    rate_max = math.radians(traj.limits.yaw_rate_max_deg_s)
    yaws, rates = [], []
    for _ in range(100):
        sp = traj.step(0.01)
        yaws.append(sp.yaw_rad)
        rates.append(sp.yaw_rate_rad_s)
    assert rates[0] == pytest.approx(rate_max) and yaws[0] == pytest.approx(3.0 + rate_max * 0.01)
    assert all(-math.pi <= y <= math.pi for y in yaws) and yaws[-1] == -3.0 and rates[-1] == 0.0
    turning = sum(r > 0.0 for r in rates)
    assert turning == math.ceil((2 * math.pi - 6.0) / (rate_max * 0.01))  # the short way: 0.283 rad in 37 steps
    traj.start_leg((0.0, 0.0, 0.0), 1.0)  # NaN: keep
    assert traj.step(0.01).yaw_rad == -3.0
    fresh = Trajectory()
    fresh.start_leg((1.0, 0.0, 0.0), 1.0, yaw_rad=1.2)
    assert fresh.step(0.01).yaw_rad == 1.2


def test_arrival_is_foreseen_as_the_steps_find_it():
    """`arrives_within` (compiled, for the in-process flight's runs of steps) says whether `arrived` holds at the
    start of one of the next steps, as stepping a copy finds it; never while landing."""
    traj = Trajectory()
    traj.start_leg((2.0, 0.5, -1.0), 1.0)
    seen = set()
    for _ in range(int(6.0 / DT)):
        later = copy.deepcopy(traj)
        found = [later.arrived]
        for _ in range(2):
            later.step(DT)
            found.append(later.arrived)
        assert traj.arrives_within(DT, 1) == found[0] and traj.arrives_within(DT, 3) == any(found)
        seen.add(any(found))
        traj.step(DT)
    assert seen == {True, False}
    traj.land()
    assert not traj.arrives_within(DT, 3)
