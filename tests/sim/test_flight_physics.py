"""Free-flight physics beyond the rigid body: drag, wind, gusts, the ground and touchdown, the battery."""
import math

import numpy as np
import pytest

from autopilot.control import load_profile
from sim.battery import BatteryModel, cell_ocv_v, rotor_power_w
from sim.dynamics import GRAVITY_M_S2
from sim.wind import Wind, WindSpec
from sim.world import World, WorldConfig


def _free(wind=None, drag=True, **kw):
    af = load_profile("tri1").airframe
    world = World(af, WorldConfig(plant="free", wind=wind or WindSpec(), **kw))
    if not drag:
        world.params.linear_drag_n_s_m = world.params.quadratic_drag_n_s2_m2 = (0.0, 0.0, 0.0)
    return world


def test_drag_decelerates_a_coasting_body_as_the_closed_form_solution():
    """m v̇ = −(c1 v + c2 |v| v) per body axis: v(t) = a v0 e^{−at} / (a + b v0 (1 − e^{−at})), a = c1/m, b = c2/m."""
    world = _free()
    world.state[2] = -1000.0  # falling freely, level: the body-x axis is north and decoupled from the fall
    world.state[3] = v0 = 12.0
    c1, c2 = world.params.linear_drag_n_s_m[0], world.params.quadratic_drag_n_s2_m2[0]
    a, b = c1 / world.params.mass_kg, c2 / world.params.mass_kg
    for _ in range(1000):
        world.step((0.0, 0.0, 0.0), 0.0)
    t = world.t_s
    expected = a * v0 * math.exp(-a * t) / (a + b * v0 * (1.0 - math.exp(-a * t)))
    assert world.velocity_ned()[0] == pytest.approx(expected, abs=1e-6)
    assert expected < 0.9 * v0  # the drag did act


def test_a_body_at_rest_in_mean_wind_is_carried_to_the_wind_velocity():
    world = _free(WindSpec(mean_ned_m_s=(5.0, -3.0, 0.0)))
    world.params.linear_drag_n_s_m = (1.0, 1.0, 1.0)  # τ = m / c1 = 1.2 s: terminal within the test
    world.state[2] = -5000.0
    vn = []
    for _ in range(10000):  # 20 s
        world.step((0.0, 0.0, 0.0), 0.0)
        vn.append(world.velocity_ned()[0])
    assert np.all(np.diff(vn) > 0) and vn[0] > 0  # accelerates towards the wind, never beyond
    assert world.velocity_ned()[:2] == pytest.approx((5.0, -3.0), abs=1e-6)


def test_gusts_are_seeded_and_have_the_asked_std_and_correlation():
    spec, dt = WindSpec(mean_ned_m_s=(1.0, 2.0, 0.0), gust_std_m_s=2.0, gust_corr_s=1.5), 0.05

    def series(seed, n=100_000):
        wind = Wind(spec, seed)
        return np.array([wind.advance(dt) for _ in range(n)])

    a, b, c = series(1, 2000), series(1, 2000), series(2, 2000)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 0.5
    g = series(7) - np.array(spec.mean_ned_m_s)
    assert g.mean(axis=0) == pytest.approx((0, 0, 0), abs=0.2)  # 4σ of a 5000 s mean
    assert g.std(axis=0) == pytest.approx((2.0, 2.0, 2.0), rel=0.06)
    lag = int(round(spec.gust_corr_s / dt))
    corr = [np.corrcoef(g[:-lag, i], g[lag:, i])[0, 1] for i in range(3)]
    assert corr == pytest.approx([math.exp(-1)] * 3, abs=0.05)


def test_the_ground_holds_the_idle_vehicle_without_sinking_or_spinning():
    world = _free(WindSpec(mean_ned_m_s=(8.0, 0.0, 0.0)))
    q0 = world.quaternion()
    for _ in range(1000):  # 2 s of a yawing, rolling thrust below the weight, in wind
        world.step((1.0, 3.0, 2.0), math.radians(20.0))
        assert world.position_ned() == (0.0, 0.0, 0.0) and world.omega() == (0.0, 0.0, 0.0)
    assert world.quaternion() == q0
    assert world.take_touchdown() is None and world.last_touchdown_speed_m_s is None


@pytest.mark.parametrize("height_m,hard", [(5.0, True), (0.1, False)])
def test_touchdown_speed_of_a_drop_is_sqrt_2gh(height_m, hard):
    world = _free(drag=False)
    world.state[2] = -height_m
    for _ in range(int(2.0 / 0.002)):
        world.step((0.0, 0.0, 0.0), 0.0)
    assert world.last_touchdown_speed_m_s == pytest.approx(math.sqrt(2 * GRAVITY_M_S2 * height_m), rel=0.01)
    assert world.hard_landing is hard
    assert world.take_touchdown() == world.last_touchdown_speed_m_s and world.take_touchdown() is None
    assert world.position_ned()[2] == 0.0


def test_battery_sags_under_load_and_drains_by_the_integrated_current():
    spec = load_profile("tri1").airframe.battery
    bat = BatteryModel(spec)
    rest_v = bat.open_circuit_v()
    assert rest_v == pytest.approx(spec.cells * 4.2)
    power = 3 * rotor_power_w(3.92, 0.0507, 1.225)  # hover of 1.2 kg on three 10" rotors
    charge_mah, remaining, dt = 0.0, [], 0.002
    bat.step(dt, power)
    assert bat.current_a == pytest.approx(spec.avionics_current_a + power / spec.efficiency / bat.voltage_v)
    assert rest_v - bat.voltage_v == pytest.approx(spec.internal_resistance_ohm * bat.current_a, rel=1e-9)
    assert 8.0 < bat.current_a < 16.0  # a plausible hover current
    charge_mah += bat.current_a * dt / 3.6
    bat.drain_factor = 50.0  # SIM_BAT_DRAIN: minutes in seconds
    for _ in range(5000):
        bat.step(dt, power)
        charge_mah += bat.current_a * dt * 50.0 / 3.6
        remaining.append(bat.remaining_pct)
    assert bat.consumed_mah == pytest.approx(charge_mah, rel=0.01)
    assert np.all(np.diff(remaining) <= 0) and remaining[-1] < 60
    assert bat.voltage_v < spec.cells * cell_ocv_v(bat.soc)  # still under load
    assert bat.open_circuit_v() < rest_v


def test_world_battery_follows_the_motors():
    world = _free()
    world.step((0.0, 0.0, 0.0), 0.0)
    idle = world.battery.current_a
    assert idle == pytest.approx(world.airframe.battery.avionics_current_a)
    for _ in range(50):
        world.step((4.0, 4.0, 4.0), 0.0)
    assert world.battery.current_a > 10 * idle and world.battery.consumed_mah > 0
