"""The relaxed-hover envelope against the plant itself: a solution is an equilibrium of the free body."""
import math

import pytest

from autopilot.control import load_profile
from sim.dynamics import PlantParams, free_derivative, plant_wrench
from sim.relaxed_hover import envelope, relaxed_hover
from sim.sensors import Imu, SensorNoise

TRI1 = load_profile("tri1").airframe


@pytest.mark.parametrize("stuck_deg", [-14.0, -2.5, 0.0, 2.0, 25.0])
def test_the_solution_is_an_equilibrium_of_the_free_plant(stuck_deg):
    """Level, spinning at r about body z, with the solved thrusts: no angular acceleration, no vertical
    acceleration; only the tail's side force, turning with the body, is left (the small circle)."""
    h = relaxed_hover(TRI1, stuck_deg)
    params = PlantParams.from_airframe(TRI1)
    torque, force = plant_wrench("free", h.forces_n, math.radians(stuck_deg), params)
    state = [0.0, 0.0, -10.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, h.spin_rad_s]
    d = free_derivative(state, (torque, force, (0.0, 0.0, 0.0)), (0.0, 0.0, 0.0), params)
    assert max(abs(x) for x in d[10:13]) < 1e-9  # ω̇ = 0: the yaw drag meets the residual yaw torque
    assert abs(d[5]) < 1e-9  # the weight is carried
    assert math.hypot(d[3], d[4]) == pytest.approx(h.side_force_n / TRI1.mass_kg, rel=1e-9)


def test_tri1_has_a_hover_at_every_stuck_angle_and_the_gyro_bounds_it():
    """DESIGN §11: a hover for every α_f in ±30°; about 18 rad/s at −2.5°, ≈ 3.9 rad/s more per degree."""
    rows = envelope(TRI1, [float(a) for a in range(-30, 31, 2)])
    assert all(r.exists for r in rows)
    at = relaxed_hover(TRI1, -2.5)
    assert 15.0 < abs(at.spin_rad_s) < 20.0
    slope = (relaxed_hover(TRI1, 0.0).spin_rad_s - relaxed_hover(TRI1, -2.0).spin_rad_s) / 2.0
    assert abs(slope) == pytest.approx(3.9, rel=0.1)
    flyable = [r.stuck_deg for r in rows if r.flyable]
    assert flyable == [float(a) for a in range(-14, 3, 2)]  # |r| ≤ 2000 °/s ≈ 34.9 rad/s
    assert all(abs(r.spin_rad_s) <= math.radians(2000.0) for r in rows if r.flyable)


def test_more_yaw_drag_spins_slower_and_too_much_mass_has_no_hover():
    base = relaxed_hover(TRI1, -2.5)
    assert relaxed_hover(TRI1, -2.5, yaw_drag_scale=2.0).spin_rad_s == pytest.approx(base.spin_rad_s / 2.0)
    heavy = relaxed_hover(TRI1, -2.5, mass_scale=2.0)
    assert heavy.forces_n == pytest.approx(tuple(2.0 * f for f in base.forces_n))
    assert not relaxed_hover(TRI1, -2.5, mass_scale=4.0).exists  # beyond f_max = 8 N
    windy = relaxed_hover(TRI1, -2.5, wind_m_s=5.0)
    assert windy.tilt_deg > 0.0 and sum(windy.forces_n) > sum(base.forces_n)


def test_the_gyro_saturates_at_its_range():
    imu = Imu(SensorNoise(gyro_range_deg_s=2000.0))
    reading = imu.read(0, ((1, 0, 0), (0, 1, 0), (0, 0, 1)), (0.5, -40.0, 50.0), (0.0, 0.0, -9.8))
    top = math.radians(2000.0)
    assert reading.gyro == pytest.approx((0.5, -top, top))


def test_a_nan_rate_stays_nan_through_the_saturation():
    reading = Imu(SensorNoise()).read(0, ((1, 0, 0), (0, 1, 0), (0, 0, 1)), (math.nan, 0.0, 0.0), (0.0, 0.0, -9.8))
    assert math.isnan(reading.gyro[0])
