"""The compiled physics step (sim/physics.py): the same numbers as its source interpreted, faults resolved
before the call as they act per sub-step, and the World around it."""
import math

import numpy as np
import pytest

from tests.kernels import assert_compiled_once, script_output

from autopilot.control import load_profile
from sim import physics
from sim.faults import Fault, FaultSet
from sim.wind import WindSpec
from sim.world import World, WorldConfig


# Run by this test in-process (compiled) and in a child with NUMBA_DISABLE_JIT=1 (interpreted): every plant,
# motor lag, the servo rate limit, faults that start inside a period, wind gusts, the ground and a touchdown.
TRAJECTORIES = r'''
import json, math
from autopilot.control import load_profile
from sim.disturbances import Disturbance
from sim.faults import Fault, FaultSet
from sim.wind import WindSpec
from sim.world import World, WorldConfig

def trajectories(steps=250):
    out = {}
    for plant, airframe in (("ideal", "paper"), ("stand", "tri1"), ("free", "tri1")):
        faults = FaultSet([Fault("servo_drift", 1, 0.1003, 0.3, rate_deg_s=20.0),
                           Fault("motor_loss", 2, 0.2001, factor=0.5)])
        config = WorldConfig(plant=plant, initial_eta_deg=(3, -2, 1), wind=WindSpec((2.0, -1.0, 0.0), 1.0, 0.5), seed=4)
        disturbance = Disturbance(sines=[{"amplitude": [0.2, 0.1, 0.1], "freq_hz": 2.0}], random_std=(0.1, 0.1, 0.1))
        world = World(load_profile(airframe).airframe, config, disturbance, faults)
        if plant == "free":
            world.state[2] = -0.3  # drops and lands within the run
        rows = []
        for _ in range(steps):
            t = world.t_s
            world.step((3.0 + math.sin(9 * t), 3.0 + math.cos(7 * t), 3.5), 0.3 * math.sin(5 * t))
            rows.append([*world.state.tolist(), *world.motor_force_n, world.servo_rad, *world.specific_force_ned(),
                         world.battery.consumed_mah if world.battery else 0.0, world.last_touchdown_speed_m_s or 0.0])
        out[plant] = [[v.hex() for v in row] for row in rows]
    return out

print(json.dumps(trajectories()))
'''


def test_the_step_is_compiled_and_loaded_once():
    """The world steps through the compiled kernel (explicit signatures: no recompile for other types)."""
    assert_compiled_once(physics.physics_step, physics.specific_force_ned, physics.derivative, physics.rk4_step)


def test_compiled_and_interpreted_source_agree_bit_for_bit():
    """No fastmath and the same operation order: NUMBA_DISABLE_JIT=1 runs physics.py as Python with the same
    results to the last bit (ideal, stand and free, through faults, gusts and a landing)."""
    interpreted = script_output(TRAJECTORIES, jit=False)
    compiled = script_output(TRAJECTORIES, jit=True)
    assert compiled.keys() == interpreted.keys()
    for plant in compiled:
        assert compiled[plant] == interpreted[plant], plant
    landed = [float.fromhex(v) for v in compiled["free"][-1]]
    assert landed[2] == 0.0 and landed[-1] > 0.0  # the drop did land


def _naive_rows(faults, t0, h, n, servo_now):
    """What the per-sub-step Python did: each sub-step asks the faults."""
    rows = []
    for k in range(n):
        t = t0 + k * h
        held = faults.servo_angle(t, servo_now)
        rows.append([faults.motor_factor(0, t), faults.motor_factor(1, t), faults.motor_factor(2, t),
                     0.0 if held is None else 1.0, 0.0 if held is None else held])
    return rows


@pytest.mark.parametrize("fault_list", [
    [Fault("servo_stuck", 1, 0.0101, 0.0149, angle_deg=3.0), Fault("motor_off", 3, 0.0121)],
    [Fault("servo_oscillation", 1, 0.004, angle_deg=1.0, amplitude_deg=2.0, freq_hz=40.0)],
    [Fault("motor_loss", 1, 0.0, 0.0103, factor=0.3), Fault("motor_loss", 1, 0.008, factor=0.5),
     Fault("gps_loss", 1, 0.0)],
])
def test_fault_schedule_matches_asking_the_faults_every_sub_step(fault_list):
    h, n = 0.0005, 4
    schedule = np.zeros((n, physics.S_SIZE))
    fast, naive = FaultSet([Fault(**vars(f)) for f in fault_list]), FaultSet([Fault(**vars(f)) for f in fault_list])
    for period in [*range(12), 3, 3, 11]:  # (and again, out of order)
        t0 = period * 0.002
        assert fast.schedule(t0, h, 0, n, 0.0, schedule) == n
        np.testing.assert_array_equal(schedule, _naive_rows(naive, t0, h, n, 0.0))
    other = np.ones((n, physics.S_SIZE))  # another world's schedule, sharing the faults
    fast.schedule(11 * 0.002, h, 0, n, 0.0, other)
    np.testing.assert_array_equal(other, schedule)


def test_rows_kept_between_periods_give_the_run_of_asking_the_faults_every_period(monkeypatch):
    """World reuses a period's fault rows while nothing can change them (`_keep_rows`): a fault that starts
    later, one added or cleared live, a stuck servo that ends and a reset must act as if it asked every time."""
    af = load_profile("tri1").airframe

    def run(keep: bool) -> np.ndarray:
        if not keep:
            monkeypatch.setattr(World, "_keep_rows", lambda self, rows, until: None)
        world = World(af, WorldConfig(plant="stand"), faults=FaultSet([
            Fault("servo_stuck", 1, 0.1001, 0.2, angle_deg=-4.0), Fault("motor_loss", 2, 0.25, factor=0.5)]))
        rows = []
        for k in range(400):
            if k == 150:
                world.faults.add(Fault("servo_stuck", 1, world.t_s, angle_deg=5.0))
            if k == 200:
                world.faults.clear(world.t_s)
            if k == 300:
                world.reset()
            t = world.t_s
            world.step((3.0 + math.sin(9 * t), 3.0, 3.5), 0.3 * math.sin(5 * t))
            rows.append([world.servo_rad, *world.motor_force_n, *world.state])
        monkeypatch.undo()
        return np.array(rows)

    kept, asked = run(True), run(False)
    np.testing.assert_array_equal(kept, asked)
    servo = np.degrees(kept[:, 0])
    assert servo[60] == pytest.approx(-4.0) and servo[160] == pytest.approx(5.0)  # the faults did act
    assert abs(servo[210] - 5.0) > 0.1 and abs(servo[320]) < 30.0


def test_a_servo_fault_starting_inside_a_period_anchors_where_the_servo_is_then():
    """A drift without an angle starts from the servo's position at its first sub-step: the step pauses
    there (FaultSet.schedule), so the anchor is the rate-limited servo after 21 sub-steps, not 20 or 24."""
    af = load_profile("tri1").airframe
    start = 0.0104  # between sub-steps 20 (0.0100) and 21 (0.0105): period 5, sub-step 1
    world = World(af, WorldConfig(plant="stand"), faults=FaultSet([Fault("servo_drift", 1, start, rate_deg_s=10.0)]))
    max_step = math.radians(af.tilt_rate_deg_s) * 0.0005
    for _ in range(6):
        world.step((1.0, 1.0, 1.0), math.radians(af.tilt_max_deg))  # ramping at the rate limit throughout
    anchor = world.faults.faults[0]._anchor_rad
    assert anchor == pytest.approx(21 * max_step, rel=1e-12)
    t_last = 5 * 0.002 + 3 * 0.0005  # the held angle of the period's last sub-step
    assert world.servo_rad == pytest.approx(anchor + math.radians(10.0) * (t_last - start), rel=1e-12)


def test_world_state_is_a_live_array_and_actuators_are_settable():
    world = World(load_profile("tri1").airframe, WorldConfig(plant="free"))
    world.state[2] = -5.0
    assert world.position_ned() == (0.0, 0.0, -5.0)
    world.state = [0.0, 0.0, -2.0, 1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    assert world.velocity_ned() == (1.0, 0.0, 0.0) and isinstance(world.velocity_ned()[0], float)
    world.motor_force_n = [1.0, 2.0, 3.0]
    world.servo_rad = 0.1
    assert world.motor_force_n == [1.0, 2.0, 3.0] and world.servo_rad == 0.1
    world.params.mass_kg *= 2.0  # re-packed for the kernel
    assert world.params.packed()[physics.P_MASS] == world.params.mass_kg


def test_gusty_wind_moves_the_free_body_through_the_kernel():
    calm = World(load_profile("tri1").airframe, WorldConfig(plant="free"))
    gusty = World(load_profile("tri1").airframe, WorldConfig(plant="free", wind=WindSpec(gust_std_m_s=3.0)))
    for world in (calm, gusty):
        world.state[2] = -100.0
        for _ in range(200):
            world.step((0.0, 0.0, 0.0), 0.0)
    assert calm.velocity_ned()[:2] == (0.0, 0.0) and max(map(abs, gusty.velocity_ned()[:2])) > 1e-3
