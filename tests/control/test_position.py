"""The PX4-style position cascade: limits, anti-windup, NaN axes, finite output, and a closed-loop square."""
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autopilot.control import load_profile, make_controller
from autopilot.control.model import euler_to_quat, quat_to_rotation
from autopilot.control.position import (
    GRAVITY_M_S2,
    PositionController,
    PositionGains,
    PositionSetpoint,
    thrust_to_attitude,
)
from autopilot.control.trajectory import Trajectory, TrajectoryLimits

DT = 0.002
AIRFRAME = load_profile("tri1").airframe
HOVER_N = AIRFRAME.mass_kg * GRAVITY_M_S2
REST = ((0.0, 0.0, -10.0), (0.0, 0.0, 0.0))


def _tilt_deg(out):
    t = out.thrust_ned_n
    return math.degrees(math.atan2(math.hypot(t[0], t[1]), -t[2]))


def _body_thrust(att):
    """The thrust vector (NED) an attitude set-point asks for: −T · body z."""
    r = quat_to_rotation(euler_to_quat(att.eta_rad))
    return tuple(-att.thrust_n * r[i][2] for i in range(3))


def test_hover_at_the_set_point_is_level_with_weight_thrust():
    out = PositionController(AIRFRAME).step(*REST, PositionSetpoint((0.0, 0.0, -10.0), (0.0, 0.0, 0.0)), DT)
    assert out.finite and out.attitude.eta_rad == (0.0, 0.0, 0.0)
    assert out.attitude.thrust_n == pytest.approx(HOVER_N)


def test_tilt_limit():
    ctl = PositionController(AIRFRAME, PositionGains(tilt_max_deg=20.0))
    out = ctl.step(*REST, PositionSetpoint((0.0, 0.0, -10.0), acceleration_ned=(30.0, 0.0, 0.0)), DT)
    assert _tilt_deg(out) == pytest.approx(20.0, abs=1e-9)
    assert math.degrees(out.attitude.eta_rad[1]) == pytest.approx(-20.0, abs=1e-9)  # nose down to go north


def test_thrust_limits_and_vertical_priority():
    g = PositionGains()
    full = 3 * AIRFRAME.f_max_n
    ctl = PositionController(AIRFRAME, g)
    up = ctl.step(*REST, PositionSetpoint(acceleration_ned=(0.0, 0.0, -50.0)), DT)
    assert up.attitude.thrust_n == pytest.approx(g.thrust_max_frac * full)
    assert up.thrust_ned_n[0] == 0.0 and up.thrust_ned_n[1] == 0.0
    down = ctl.step(*REST, PositionSetpoint(acceleration_ned=(0.0, 0.0, 50.0)), DT)
    assert down.attitude.thrust_n == pytest.approx(g.thrust_min_frac * full)
    # climbing hard and flying sideways: the margin goes to xy, the rest to z, norm at the maximum
    both = ctl.step(*REST, PositionSetpoint(acceleration_ned=(8.0, 0.0, -50.0)), DT)
    t = both.thrust_ned_n
    assert math.sqrt(t[0] ** 2 + t[2] ** 2) == pytest.approx(g.thrust_max_frac * full)
    assert t[0] == pytest.approx(g.thrust_xy_margin_frac * full)


def test_speed_limits():
    g = PositionGains()
    ctl = PositionController(AIRFRAME, g)
    far = ctl.step(*REST, PositionSetpoint((300.0, 400.0, -10.0)), DT)
    assert math.hypot(*far.velocity_sp_ned[:2]) == pytest.approx(g.max_vel_xy_m_s)
    assert far.velocity_sp_ned[1] / far.velocity_sp_ned[0] == pytest.approx(4.0 / 3.0)
    assert ctl.step(*REST, PositionSetpoint((0.0, 0.0, -500.0)), DT).velocity_sp_ned[2] == -g.max_vel_up_m_s
    assert ctl.step(*REST, PositionSetpoint((0.0, 0.0, 500.0)), DT).velocity_sp_ned[2] == g.max_vel_down_m_s
    # the position P part has priority over the feed-forward (PX4 constrainXY)
    ff = ctl.step(*REST, PositionSetpoint((10.0, 0.0, -10.0), velocity_ned=(0.0, 50.0, 0.0)), DT)
    assert ff.velocity_sp_ned[0] == pytest.approx(10.0 * g.pos_p_xy)
    assert math.hypot(*ff.velocity_sp_ned[:2]) == pytest.approx(g.max_vel_xy_m_s)


def test_vertical_integral_stops_in_the_saturated_direction():
    ctl = PositionController(AIRFRAME)
    sp = PositionSetpoint((0.0, 0.0, -100.0), (0.0, 0.0, -100.0))  # far above: thrust pinned at max
    for _ in range(2000):
        out = ctl.step(*REST, sp, DT)
    assert out.attitude.thrust_n == pytest.approx(ctl.thrust_limits_n()[1])
    assert ctl.vel_int[2] == 0.0
    ctl.reset()
    sp = PositionSetpoint((0.0, 0.0, 100.0), (0.0, 0.0, 100.0))  # far below: 1.5 m/s down is only 6 m/s²,
    history = []  # so the integral grows until the thrust reaches its minimum, then stops
    for _ in range(2000):
        out = ctl.step(*REST, sp, DT)
        history.append(ctl.vel_int[2])
    assert out.attitude.thrust_n == pytest.approx(ctl.thrust_limits_n()[0])
    assert 0.0 < history[-1] == history[-1000] < GRAVITY_M_S2


def test_horizontal_integral_does_not_wind_up_while_saturated():
    ctl = PositionController(AIRFRAME, PositionGains(tilt_max_deg=10.0))
    sp = PositionSetpoint((100.0, 0.0, -10.0), (0.0, 0.0, 0.0))  # 12 m/s demanded, 10° of tilt allowed
    history = []
    for _ in range(5000):
        out = ctl.step(*REST, sp, DT)
        history.append(ctl.vel_int[0])
    assert _tilt_deg(out) == pytest.approx(10.0)
    assert max(history) <= 0.0  # never grows in the saturated (north) direction
    # without the tracking term it would: ∫ vel_i · 12 m/s dt over 10 s ≈ 48 m/s²
    assert ctl.gains.vel_i_xy * 12.0 * 10.0 > 40.0


def test_nan_axes_are_not_controlled():
    ctl = PositionController(AIRFRAME)
    pos, vel = (5.0, -3.0, -10.0), (1.0, 2.0, 0.5)
    only_ff = ctl.step(pos, vel, PositionSetpoint(acceleration_ned=(1.0, -2.0, 0.0)), DT)
    assert only_ff.acceleration_sp_ned == (1.0, -2.0, 0.0)  # no position or velocity feedback at all
    assert ctl.vel_int == (0.0, 0.0, 0.0)
    nothing = ctl.step(pos, vel, PositionSetpoint(), DT)
    assert nothing.attitude.eta_rad[:2] == (0.0, 0.0) and nothing.attitude.thrust_n == pytest.approx(HOVER_N)
    # position in z only, velocity in xy only
    mixed = ctl.step(pos, vel, PositionSetpoint((math.nan, math.nan, -12.0), (0.0, 0.0, math.nan)), DT)
    g = ctl.gains
    assert mixed.velocity_sp_ned == (0.0, 0.0, pytest.approx(-2.0 * g.pos_p_z))
    assert mixed.acceleration_sp_ned[0] == pytest.approx(-1.0 * g.vel_p_xy, rel=1e-6, abs=0.05)


def test_nan_yaw_keeps_the_last_yaw():
    ctl = PositionController(AIRFRAME)
    ctl.step(*REST, PositionSetpoint((0.0, 0.0, -10.0), yaw_rad=1.0), DT)
    out = ctl.step(*REST, PositionSetpoint((0.0, 0.0, -10.0)), DT)
    assert out.attitude.eta_rad[2] == pytest.approx(1.0)


finite_or_nan = st.one_of(st.just(math.nan), st.floats(-1e4, 1e4), st.just(math.inf))
vec = st.tuples(finite_or_nan, finite_or_nan, finite_or_nan)
state = st.tuples(st.floats(-1e4, 1e4), st.floats(-1e4, 1e4), st.floats(-1e4, 1e4))


@settings(max_examples=400, deadline=None)
@given(pos=state, vel=state, sp_pos=vec, sp_vel=vec, sp_acc=vec, yaw=finite_or_nan,
       tilt=st.floats(0.0, 89.0), bad_state=st.booleans())
def test_output_always_finite(pos, vel, sp_pos, sp_vel, sp_acc, yaw, tilt, bad_state):
    ctl = PositionController(AIRFRAME, PositionGains(tilt_max_deg=tilt))
    if bad_state:
        pos = (math.nan, pos[1], pos[2])
    for _ in range(3):
        out = ctl.step(pos, vel, PositionSetpoint(sp_pos, sp_vel, sp_acc, yaw), DT)
        values = (*out.attitude.eta_rad, out.attitude.thrust_n, *out.thrust_ned_n, *out.acceleration_sp_ned,
                  *out.velocity_sp_ned, *ctl.vel_int)
        assert all(math.isfinite(x) for x in values)
        assert out.finite != bad_state
        assert ctl.thrust_limits_n()[0] - 1e-9 <= out.attitude.thrust_n <= ctl.thrust_limits_n()[1] + 1e-9


@settings(max_examples=300, deadline=None)
@given(tx=st.floats(-20, 20), ty=st.floats(-20, 20), tz=st.floats(-30, -0.5), yaw=st.floats(-math.pi, math.pi))
def test_thrust_vector_attitude_round_trip(tx, ty, tz, yaw):
    att = thrust_to_attitude((tx, ty, tz), yaw)
    assert _body_thrust(att) == pytest.approx((tx, ty, tz), abs=1e-9)
    assert math.cos(att.eta_rad[2] - yaw) == pytest.approx(1.0)


# --- closed loop on the free-flight plant --------------------------------------------------------

def _xtrack(p, a, b):
    p, a, b = (np.asarray(x, float) for x in (p, a, b))
    d = b - a
    length = np.linalg.norm(d)
    if length < 1e-9:
        return np.linalg.norm(p - a)
    u = d / length
    s = np.clip((p - a) @ u, 0.0, length)
    return float(np.linalg.norm(p - (a + s * u)))


@pytest.fixture(scope="module")
def square_flight():
    """Take off to 10 m, hold 5 s, a 20 m square at 3 m/s, hold 5 s: truth state, ftc_wls, 2 ms."""
    from sim.world import World, WorldConfig

    profile = load_profile("tri1")
    world = World(profile.airframe, WorldConfig(plant="free"))
    attitude = make_controller("ftc_wls", profile)
    position = PositionController(profile.airframe)
    traj = Trajectory(TrajectoryLimits(), world.position_ned(), yaw_rad=0.0)
    corners = [(0.0, 0.0, -10.0), (20.0, 0.0, -10.0), (20.0, 20.0, -10.0), (0.0, 20.0, -10.0), (0.0, 0.0, -10.0)]
    plan = [("takeoff", corners[0], 3.0), ("hold", 5.0)] + [("leg", c, 3.0) for c in corners[1:]] + [("hold", 5.0)]
    rows = []
    for index, item in enumerate(plan):
        if item[0] == "hold":
            traj.hold()
            done = lambda t_end=world.t_s + item[1]: world.t_s >= t_end  # noqa: E731
        else:
            traj.start_leg(item[1], item[2])
            done = lambda: traj.arrived  # noqa: E731
        start, end = traj.origin, traj.end_ned
        while not done() and world.t_s < 120.0:
            sp = traj.step(DT)
            out = position.step(world.position_ned(), world.velocity_ned(), sp, DT)
            cmd = attitude.step(world.eta(), world.omega(), out.attitude, DT)
            world.step(cmd.forces_n, cmd.tilt_cmd_rad)
            assert out.finite and cmd.finite
            rows.append((index, item[0], world.t_s, _xtrack(world.position_ned(), start, end),
                         world.position_ned()[2], math.dist(world.position_ned(), traj.position_ned())))
    return rows


def _phase(rows, kind, t_from_start=0.0):
    picked = [r for r in rows if r[1] == kind]
    t0 = {}
    for r in picked:
        t0.setdefault(r[0], r[2])
    return np.array([(r[3], r[4], r[5]) for r in picked if r[2] - t0[r[0]] >= t_from_start])


def test_square_cross_track(square_flight):
    legs = _phase(square_flight, "leg")
    rms, worst = float(np.sqrt(np.mean(legs[:, 0] ** 2))), float(legs[:, 0].max())
    print(f"square 20 m at 3 m/s, 10 m: cross-track RMS {rms:.3f} m, max {worst:.3f} m (goal ≤ 0.3 / ≤ 1 m)")
    assert rms <= 0.25 and worst <= 0.75


def test_square_altitude(square_flight):
    legs = _phase(square_flight, "leg")
    alt_err = legs[:, 1] + 10.0
    print(f"altitude error in cruise: max |e| {np.abs(alt_err).max():.3f} m, RMS {np.sqrt(np.mean(alt_err ** 2)):.3f} m"
          " (goal ±0.3 m)")
    assert np.abs(alt_err).max() <= 0.15


def test_takeoff_and_hold(square_flight):
    takeoff = _phase(square_flight, "takeoff")
    hold = _phase(square_flight, "hold", t_from_start=2.0)
    print(f"takeoff to 10 m: max distance to the set-point {takeoff[:, 2].max():.3f} m; "
          f"hold (from 2 s in): max {hold[:, 2].max():.3f} m, RMS {np.sqrt(np.mean(hold[:, 2] ** 2)):.3f} m")
    assert takeoff[:, 0].max() <= 0.3  # straight up
    assert hold[:, 2].max() <= 0.15
    assert square_flight[-1][2] < 70.0  # the whole plan flew (nothing timed out)
