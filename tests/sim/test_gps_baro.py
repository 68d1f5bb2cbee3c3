"""Barometer (ISA) and GPS models: values, rates, seeds, latency, geodesy, loss of fix."""
import math

import numpy as np
import pytest

from autopilot.control import load_profile
from autopilot.geo import GeoPoint, ned_from_geodetic
from sim.faults import Fault, FaultSet
from sim.sensors import Gps, SensorNoise, isa_altitude_m, isa_pressure_pa, isa_temperature_c
from sim.world import World, WorldConfig

HOME = GeoPoint(47.397742, 8.545594, 488.0)


def _free(noise=None, faults=None, seed=0, home=HOME):
    af = load_profile("tri1").airframe
    world = World(af, WorldConfig(plant="free", noise=noise or SensorNoise(), seed=seed, home=home), faults=faults)
    world.params.linear_drag_n_s_m = world.params.quadratic_drag_n_s2_m2 = (0.0, 0.0, 0.0)
    return world


@pytest.mark.parametrize("alt_m,hpa", [(0.0, 1013.25), (1000.0, 898.746), (2000.0, 794.952), (5000.0, 540.199)])
def test_isa_pressure_matches_the_standard_atmosphere_table(alt_m, hpa):
    assert isa_pressure_pa(alt_m) / 100 == pytest.approx(hpa, abs=0.1)
    assert isa_altitude_m(isa_pressure_pa(alt_m)) == pytest.approx(alt_m, abs=1e-6)
    assert isa_temperature_c(alt_m) == pytest.approx(15.0 - 6.5 * alt_m / 1000)


def test_baro_reads_the_home_altitude_plus_height_at_50_hz():
    world = _free()
    world.state[2] = -100.0
    fresh = []
    for _ in range(50):
        reading, new = world.read_baro()
        fresh.append(new)
        world.step((0.0, 0.0, 0.0), 0.0)
        world.state[2], world.state[5] = -100.0, 0.0  # hold the height
    assert fresh == [k % 10 == 0 for k in range(50)]
    assert reading.pressure_hpa == pytest.approx(isa_pressure_pa(588.0) / 100, abs=1e-9)
    assert reading.pressure_alt_m == pytest.approx(588.0, abs=1e-6)


def test_baro_noise_is_seeded_with_the_asked_std():
    def series(seed):
        world = World(load_profile("tri1").airframe, WorldConfig(noise=SensorNoise(baro_hpa=0.05), seed=seed))
        out = []
        for _ in range(5000):
            out.append(world.read_baro()[0].pressure_hpa)
            world.steps += 10
        return np.array(out)

    a, b, c = series(3), series(3), series(4)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert a.std() == pytest.approx(0.05, rel=0.05) and a.mean() == pytest.approx(isa_pressure_pa(488) / 100, abs=0.01)


def _fly_gps(world, steps, velocity=(3.0, -4.0, -1.0)):
    """Coast at a constant velocity high up (gravity cancelled each step); GPS fixes by step."""
    world.state[2] = -200.0
    world.step((0.0, 0.0, 0.0), 0.0)  # the GPS has seen this state
    fixes, truth = {}, {}
    for k in range(1, steps):
        truth[k] = world.position_ned()
        if world.gps_due():
            fixes[k] = world.read_gps()
        world.state[3:6] = list(velocity)
        world.step((0.0, 0.0, 0.0), 0.0)
    return fixes, truth


def test_gps_at_10_hz_round_trips_through_geo_to_a_millimetre():
    world = _free()
    fixes, truth = _fly_gps(world, 500)
    assert sorted(fixes) == list(range(50, 500, 50))
    for k, g in fixes.items():
        assert g.fix_type == 3 and g.satellites >= 6
        ned = ned_from_geodetic(GeoPoint(g.lat_deg, g.lon_deg, g.alt_m), HOME)
        assert np.linalg.norm(np.subtract(ned, truth[k])) < 1e-3
    g = fixes[450]
    assert g.ground_speed_m_s == pytest.approx(5.0, abs=0.05)
    assert g.course_deg == pytest.approx(math.degrees(math.atan2(-4.0, 3.0)) % 360, abs=0.5)


def test_gps_latency_is_whole_periods():
    world = _free(SensorNoise(gps_delay_steps=7))
    fixes, truth = _fly_gps(world, 300)
    for k, g in fixes.items():
        ned = ned_from_geodetic(GeoPoint(g.lat_deg, g.lon_deg, g.alt_m), HOME)
        assert np.linalg.norm(np.subtract(ned, truth[max(1, k - 7)])) < 1e-3


def test_gps_noise_is_seeded_white_plus_random_walk():
    noise = SensorNoise(gps_pos_m=0.5, gps_walk_m_s=0.2, gps_vel_m_s=0.1)
    runs = [_fly_gps(_free(noise, seed=s), 20000, (0.0, 0.0, 0.0)) for s in (5, 5, 6)]
    lat = [np.array([g.lat_deg for g in fixes.values()]) for fixes, _ in runs]
    np.testing.assert_array_equal(lat[0], lat[1])
    assert not np.array_equal(lat[0], lat[2])
    fixes, truth = runs[0]
    err = np.array([np.subtract(ned_from_geodetic(GeoPoint(g.lat_deg, g.lon_deg, g.alt_m), HOME), truth[k])
                    for k, g in fixes.items()])
    white = np.diff(err, axis=0)  # a step of the walk plus two white samples: var = q² dt + 2 σ²
    assert white.std(axis=0) == pytest.approx([math.sqrt(0.2 ** 2 * 0.1 + 2 * 0.5 ** 2)] * 3, rel=0.1)
    vel = np.array([g.vel_ned_m_s for g in fixes.values()])
    assert vel.std(axis=0) == pytest.approx([0.1] * 3, rel=0.1)


def test_gps_loss_fault_takes_the_fix_away_while_active():
    world = _free(faults=FaultSet([Fault("gps_loss", start_s=0.5, end_s=1.0)]))
    fixes, _ = _fly_gps(world, 750)
    kinds = {round(k * 0.002, 3): g.fix_type for k, g in fixes.items()}
    assert [kinds[t] for t in (0.1, 0.4, 0.5, 0.9, 1.0, 1.4)] == [3, 3, 0, 0, 3, 3]
    assert fixes[300].satellites == 0


def test_a_fix_read_further_ahead_than_the_gps_delay_is_refused_and_draws_nothing():
    noise = SensorNoise(gps_pos_m=0.3, gps_walk_m_s=0.05, gps_vel_m_s=0.05, gps_delay_steps=5)
    gps, twin = (Gps(noise, GeoPoint(47.0, 8.0, 400.0), seed=2) for _ in range(2))
    for g in (gps, twin):
        for k in range(10):
            g.record((0.1 * k, 0.0, -1.0), (0.5, 0.0, 0.0))
    with pytest.raises(ValueError, match="not recorded yet"):
        gps.read(0.1, False, ahead=6)
    assert gps.read(0.1, False, ahead=5) == twin.read(0.1, False, ahead=5)
    assert gps.read(0.1, False) == twin.read(0.1, False)
