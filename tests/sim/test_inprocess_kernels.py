"""The in-process loop's compiled runs of steps (sim/inprocess_kernels.py): the same trace as the Python path,
bit for bit, for every law, both measurements, faults, set-point changes and divergence."""
import math

import numpy as np
import pytest

from autopilot.control import AttitudeSetpoint, load_profile, make_controller
from autopilot.control.setpoint import sine_setpoint
from sim.disturbances import Disturbance
from sim.faults import Fault, FaultSet
from sim.inprocess import closed_loop, mahony_measure
from sim.sensors import SensorNoise
from sim.wind import WindSpec
from sim.world import World, WorldConfig

FIELDS = ("t_s", "eta_deg", "eta_d_deg", "forces_n", "tilt_cmd_deg", "servo_deg", "lambda_hat", "sliding")
LAWS = (("ftc", "paper", "ideal"), ("smc", "paper", "ideal"), ("ftc_wls", "tri1", "stand"),
        ("ftc_relaxed", "tri1", "stand"))


def _world(airframe, plant: str, fault_s: float = 4.0):
    return World(airframe, WorldConfig(plant=plant, inertia_scale=(1.1, 1.1, 1.1), initial_eta_deg=(2, -2, 3),
                                       noise=SensorNoise(gyro_rad_s=0.005, accel_m_s2=0.1, mag_gauss=0.005), seed=3),
                 Disturbance(sines=[{"amplitude": [0.25, 0.2, 0.15], "freq_hz": 0.5}], random_std=(0.1, 0.1, 0.1),
                             seed=5),
                 FaultSet([Fault("servo_stuck", 1, fault_s, angle_deg=-2.5)]))


def _fly(controller, airframe, plant, compiled, mahony, setpoint=None, duration_s=8.0, diverge_deg=math.inf,
         fault_s=4.0):
    profile = load_profile(airframe)
    world = _world(profile.airframe, plant, fault_s)
    law = make_controller(controller, profile)
    measure = mahony_measure() if mahony else None
    if setpoint is None:
        level = AttitudeSetpoint(thrust_n=profile.airframe.mass_kg * 9.80665)
        rolled = AttitudeSetpoint((math.radians(4.0), 0.0, 0.0), thrust_n=level.thrust_n)
        setpoint = lambda t: rolled if 2.0 <= t < 3.0 else level  # noqa: E731 (piecewise constant)
    trace = closed_loop(world, law, setpoint, duration_s, diverge_deg=diverge_deg, measure=measure,
                        compiled=compiled)
    return trace, law, world, measure


def _assert_same(python, compiled):
    (a, law_a, world_a, measure_a), (b, law_b, world_b, measure_b) = python, compiled
    for name in FIELDS:
        assert np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True), name
    assert a.diverged_at_s == b.diverged_at_s
    assert world_a.steps == world_b.steps and world_a.t_s == world_b.t_s
    assert np.array_equal(world_a.state, world_b.state) and world_a.servo_rad == world_b.servo_rad
    assert vars(law_a).keys() == vars(law_b).keys()
    for key in ("_integral_e", "_lambda_hat", "spin_rad_s", "forces_n", "force_rate"):
        assert getattr(law_a, key, None) == getattr(law_b, key, None), key
    if measure_a is not None:
        assert measure_a.estimator.q == measure_b.estimator.q
        assert np.array_equal(measure_a.estimator.state_array, measure_b.estimator.state_array)


@pytest.mark.parametrize("mahony", [False, True], ids=["truth", "mahony"])
@pytest.mark.parametrize("controller,airframe,plant", LAWS, ids=[law[0] for law in LAWS])
def test_compiled_steps_fly_the_python_trace_bit_for_bit(controller, airframe, plant, mahony):
    """A roll set-point for a second and the tail servo stuck at 4 s, ρ with its random part, MEMS noise."""
    python = _fly(controller, airframe, plant, False, mahony)
    compiled = _fly(controller, airframe, plant, True, mahony)
    _assert_same(python, compiled)
    assert len(compiled[0].t_s) == 4000 and compiled[0].diverged_at_s is None
    rolled = compiled[0].window(2.0, 3.0)
    assert np.all(compiled[0].eta_d_deg[rolled, 0] == pytest.approx(4.0))  # the set-point change is recorded


def test_a_divergence_inside_a_compiled_run_stops_where_python_stops():
    """The SMC loses yaw after the fault (test_closed_loop): found on the same step either way."""
    python = _fly("smc", "paper", "ideal", False, False, duration_s=20.0, diverge_deg=20.0, fault_s=2.0)
    compiled = _fly("smc", "paper", "ideal", True, False, duration_s=20.0, diverge_deg=20.0, fault_s=2.0)
    _assert_same(python, compiled)
    assert compiled[0].diverged_at_s is not None and 2.0 < compiled[0].diverged_at_s < 20.0
    assert len(compiled[0].t_s) == round(compiled[0].diverged_at_s / 0.002)


def test_a_set_point_made_every_step_takes_the_python_path_alike():
    def sine(t):
        return sine_setpoint(t, (3.0, -2.0, 0.0), 0.5, thrust_n=9.81)

    _assert_same(_fly("ftc", "paper", "ideal", False, True, sine, duration_s=2.0),
                 _fly("ftc", "paper", "ideal", True, True, sine, duration_s=2.0))


def test_periods_ahead_stop_before_a_fault_and_draw_rho_as_the_periods_do():
    profile = load_profile("tri1")
    world, twin = _world(profile.airframe, "stand", fault_s=0.5), _world(profile.airframe, "stand", fault_s=0.5)
    count, _, (rho, _, _, _), _ = world.periods_ahead(1000, False)
    assert count == 250  # the periods before the one the servo sticks in
    for k in range(count):
        assert tuple(rho[k]) == twin.begin_period()[0]
        twin.step((3.0, 3.0, 3.0), 0.0)


@pytest.mark.parametrize("gust_m_s", [0.0, 0.7], ids=["calm", "gusts"])
def test_periods_ahead_on_the_free_plant_draw_the_wind_as_the_periods_do(gust_m_s):
    profile = load_profile("tri1")
    world, twin = (World(profile.airframe, WorldConfig(plant="free", wind=WindSpec((1.0, 2.0, 0.0), gust_m_s, 1.5),
                                                       seed=2)) for _ in range(2))
    for mean in ((1.0, 2.0, 0.0), (3.0, 0.0, -1.0)):  # and again after SIM_WIND_N/E/D changed the mean
        world.wind.spec.mean_ned_m_s = twin.wind.spec.mean_ned_m_s = mean
        count, _, (_, wind, _, _), _ = world.periods_ahead(40, False)
        assert count == 40
        assert tuple(wind[0]) == twin.wind.velocity_ned_m_s  # what the first period's IMU sees
        for k in range(count):
            assert tuple(wind[k + 1]) == twin.begin_period()[1]
            twin.step((0.0, 0.0, 0.0), 0.0)
        world.end_periods(count)
        assert world.wind.velocity_ned_m_s == twin.wind.velocity_ned_m_s
        assert len({tuple(row) for row in wind[1:count + 1]}) == (1 if gust_m_s == 0.0 else 40)


def test_next_rows_take_what_next_normals_would():
    world, twin = (World(load_profile("tri1").airframe, WorldConfig(plant="stand", seed=9)) for _ in range(2))
    taken = []
    while len(taken) < 1500:
        block, row, count = world.imu.next_rows(700)
        assert 1 <= count <= 700
        taken += [block[row + k].tolist() for k in range(count)]
    for normals in taken:
        block, row = twin.imu.next_normals()
        assert block[row].tolist() == normals


def test_a_law_s_subclass_keeps_its_own_step():
    """The compiled runs are for the four laws as they are: a subclass with another `step` is flown by it."""
    from autopilot.control.ftc import PaperFtc

    class Idle(PaperFtc):
        def step(self, eta, omega, sp, dt_s):
            out = super().step(eta, omega, sp, dt_s)
            out.forces_n = (0.0, 0.0, 0.0)
            return out

    profile = load_profile("paper")
    law = Idle(profile.airframe, profile.ftc)
    trace = closed_loop(_world(profile.airframe, "ideal"), law, lambda t: AttitudeSetpoint(thrust_n=9.81), 0.2,
                        diverge_deg=math.inf)
    assert np.all(trace.forces_n == 0.0) and len(trace.t_s) == 100


def test_a_set_point_that_tells_when_it_changes_gives_the_same_trace():
    """`holds_until` (as a scenario's schedule has it) instead of asking the set-point step by step."""
    level, rolled = AttitudeSetpoint(thrust_n=9.81), AttitudeSetpoint((math.radians(4.0), 0.0, 0.0), thrust_n=9.81)

    def schedule(t):
        return rolled if 1.0 <= t < 1.5 else level

    def told(t):
        return schedule(t)

    told.holds_until = lambda t: 1.0 if t < 1.0 else 1.5 if t < 1.5 else math.inf
    python = _fly("ftc", "paper", "ideal", False, True, schedule, duration_s=3.0)
    compiled = _fly("ftc", "paper", "ideal", True, True, told, duration_s=3.0)
    _assert_same(python, compiled)
    assert np.count_nonzero(compiled[0].eta_d_deg[:, 0]) == 250


def test_a_scenario_s_schedule_tells_when_it_changes():
    from sim.scenario import Scenario

    sc = Scenario(name="s", setpoints=[{"t_s": 2.0, "eta_deg": [5, 0, 0]}, {"t_s": 1.0, "eta_deg": [1, 0, 0]}])
    assert [sc.setpoint_holds_until(t) for t in (0.0, 1.0, 1.5, 2.0)] == [1.0, 2.0, 2.0, math.inf]
