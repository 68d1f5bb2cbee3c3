"""Plant physics: conservation, integrator accuracy, trim, the stand, the ground, faults, sensors."""
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import fsolve

from autopilot.control import load_profile
from autopilot.control.model import quat_to_rotation
from sim.dynamics import GRAVITY_M_S2, PlantParams, ideal_derivative, plant_wrench
from sim.faults import Fault, FaultSet
from sim.integrate import rk4_step
from sim.world import World, WorldConfig


def _momentum_and_energy(world):
    J = np.array(world.params.inertia_kg_m2)
    w = np.array(world.omega())
    rot = np.array(quat_to_rotation(world.quaternion()))
    return rot @ (J * w), 0.5 * float(w @ (J * w))


@pytest.mark.parametrize("plant", ["ideal", "free"])
def test_torque_free_rotation_conserves_momentum_and_energy(plant):
    af = load_profile("paper").airframe
    world = World(af, WorldConfig(plant=plant, initial_eta_deg=(10, -5, 20)))
    world.params.linear_drag_n_s_m = world.params.quadratic_drag_n_s2_m2 = (0.0, 0.0, 0.0)
    world.params.yaw_drag_n_m_s = 0.0
    world.state[-3:] = [1.5, -2.0, 3.0]  # tumbling about all axes (Jx ≠ Jy ≠ Jz)
    if plant == "free":
        world.state[2] = -100.0  # high above the ground, falling freely
    h0, e0 = _momentum_and_energy(world)
    for _ in range(1000):  # 2 s
        world.step((0.0, 0.0, 0.0), 0.0)
    h1, e1 = _momentum_and_energy(world)
    assert np.linalg.norm(h1 - h0) / np.linalg.norm(h0) < 1e-7
    assert abs(e1 - e0) / e0 < 1e-7


def test_rk4_agrees_with_solve_ivp():
    af = load_profile("paper").airframe
    params = PlantParams.from_airframe(af)
    wrench = plant_wrench("ideal", (0.3, -0.2, 0.4), math.radians(3.0), params)
    rho = (0.1, -0.05, 0.02)
    x0 = [0.1, -0.05, 0.2, 0.5, -0.3, 0.2]
    ref = solve_ivp(lambda t, x: ideal_derivative(list(x), wrench, rho, params), (0, 1.0), x0,
                    rtol=1e-12, atol=1e-12, method="DOP853")
    x = x0
    for _ in range(2000):  # 0.5 ms steps = the sim's 2 kHz
        x = rk4_step(ideal_derivative, x, 0.0005, wrench, rho, params)
    np.testing.assert_allclose(x, ref.y[:, -1], rtol=0, atol=1e-9)


def _hover_trim(af):
    """f1, f2, f3, α, φ with zero torque (full map 9) and a net force of exactly m g upwards."""
    params = PlantParams.from_airframe(af)

    def residual(z):
        f = (z[0], z[1], z[2])
        torque, fb = plant_wrench("free", f, z[3], params)
        phi = z[4]
        world_y = math.cos(phi) * fb[1] - math.sin(phi) * fb[2]
        world_z = math.sin(phi) * fb[1] + math.cos(phi) * fb[2]
        return [*torque, world_y, world_z + af.mass_kg * GRAVITY_M_S2]

    z = fsolve(residual, [4.0, 4.0, 4.0, af.trim_tilt_rad, 0.0], xtol=1e-14)
    assert max(abs(r) for r in residual(z)) < 1e-10
    return z


def test_free_vehicle_with_trim_forces_stays_put():
    af = load_profile("tri1").airframe
    f1, f2, f3, alpha, phi = _hover_trim(af)
    world = World(af, WorldConfig(plant="free", initial_eta_deg=(math.degrees(phi), 0.0, 0.0)))
    world.state[2] = -10.0  # 10 m up
    world.motor_force_n = [f1, f2, f3]
    world.servo_rad = alpha
    for _ in range(1000):  # 2 s
        world.step((f1, f2, f3), alpha)
    pos = np.array(world.position_ned()) - np.array([0.0, 0.0, -10.0])
    assert np.linalg.norm(pos) < 1e-3
    assert np.degrees(np.abs(np.array(world.eta()) - np.array([phi, 0.0, 0.0]))).max() < 0.01


def test_free_vehicle_rests_on_the_ground_when_idle():
    af = load_profile("tri1").airframe
    world = World(af, WorldConfig(plant="free"))
    for _ in range(500):
        world.step((0.0, 0.0, 0.0), 0.0)
    assert world.position_ned()[2] == 0.0 and world.velocity_ned() == (0.0, 0.0, 0.0)
    reading = world.read_sensors()
    assert reading.accel == pytest.approx((0.0, 0.0, -GRAVITY_M_S2))


def test_stand_pivot_carries_thrust_and_gravity():
    """On the stand a pure collective (zero torque, non-zero thrust) does not move the vehicle."""
    af = load_profile("tri1").airframe
    alpha = af.trim_tilt_rad
    # zero torque at α* with the simplified map: f1 = f2, l2(f1+f2) = l3 f3 cosα; the full map's
    # −k f3 sinα pitch term is then cancelled by a small extra f3 — solve both together
    params = PlantParams.from_airframe(af)
    sol = fsolve(lambda z: plant_wrench("stand", (z[0], z[0], z[1]), z[2], params)[0], [3.0, 3.0, alpha])
    world = World(af, WorldConfig(plant="stand", initial_eta_deg=(0.0, 0.0, 0.0)))
    world.motor_force_n = [sol[0], sol[0], sol[1]]
    world.servo_rad = sol[2]
    for _ in range(1000):
        world.step((sol[0], sol[0], sol[1]), sol[2])
    assert np.degrees(np.abs(world.eta())).max() < 1e-6
    assert world.position_ned() == (0.0, 0.0, 0.0)


def test_stand_motor_lag_and_servo_limits():
    af = load_profile("tri1").airframe
    world = World(af, WorldConfig(plant="stand"))
    world.step((20.0, -3.0, 4.0), math.radians(80.0))  # beyond f_max, below 0, beyond the tilt range
    assert 0.0 < world.motor_force_n[0] < af.f_max_n and world.motor_force_n[1] == 0.0
    assert math.degrees(world.servo_rad) == pytest.approx(af.tilt_rate_deg_s * 0.002, rel=1e-9)  # rate limit
    for _ in range(500):
        world.step((20.0, -3.0, 4.0), math.radians(80.0))
    assert world.motor_force_n[0] == pytest.approx(af.f_max_n, rel=1e-6)
    assert math.degrees(world.servo_rad) == pytest.approx(af.tilt_max_deg)


def _actuators_over_time(faults, plant="stand", tilt_deg=lambda t: 10 * math.sin(3 * t)):
    af = load_profile("tri1").airframe
    af.motor_tau_s = 0.0
    world = World(af, WorldConfig(plant=plant), faults=FaultSet(faults))
    rows = []
    for _ in range(1000):
        t = world.t_s
        world.step((4.0, 5.0, 6.0), math.radians(tilt_deg(t)))
        rows.append((world.t_s, *world.motor_force_n, math.degrees(world.servo_rad)))
    return np.array(rows)


def test_servo_stuck_changes_only_the_servo_at_its_time():
    healthy = _actuators_over_time([])
    faulty = _actuators_over_time([Fault("servo_stuck", 1, start_s=1.0)])
    before, after = faulty[:, 0] <= 1.0, faulty[:, 0] > 1.002
    np.testing.assert_array_equal(faulty[before], healthy[before])
    np.testing.assert_array_equal(faulty[:, 1:4], healthy[:, 1:4])  # motors untouched
    assert np.ptp(faulty[after, 4]) == 0.0 and np.ptp(healthy[after, 4]) > 5.0


def test_servo_stuck_at_a_given_angle_then_drift_and_oscillation():
    stuck = _actuators_over_time([Fault("servo_stuck", 1, start_s=0.5, end_s=1.0, angle_deg=-2.5)], plant="ideal")
    window = (stuck[:, 0] > 0.502) & (stuck[:, 0] <= 1.0)
    assert np.all(stuck[window, 4] == pytest.approx(-2.5))
    assert np.ptp(stuck[stuck[:, 0] > 1.01, 4]) > 5.0  # released at end_s
    drift = _actuators_over_time([Fault("servo_drift", 1, start_s=0.0, angle_deg=0.0, rate_deg_s=2.0)], plant="ideal")
    np.testing.assert_allclose(drift[:, 4], 2.0 * (drift[:, 0] - 0.0005), atol=2e-3)
    osc = _actuators_over_time([Fault("servo_oscillation", 1, angle_deg=1.0, amplitude_deg=3.0, freq_hz=1.0)],
                               plant="ideal")
    assert osc[:, 4].max() == pytest.approx(4.0, abs=0.01) and osc[:, 4].min() == pytest.approx(-2.0, abs=0.01)


@pytest.mark.parametrize("kind,factor,expected", [("motor_loss", 0.4, 0.4), ("motor_off", 1.0, 0.0)])
def test_motor_faults_change_only_their_motor(kind, factor, expected):
    healthy = _actuators_over_time([])
    faulty = _actuators_over_time([Fault(kind, 2, start_s=1.0, factor=factor)])
    after = faulty[:, 0] > 1.002
    np.testing.assert_array_equal(faulty[:, [1, 3, 4]], healthy[:, [1, 3, 4]])
    np.testing.assert_allclose(faulty[after, 2], healthy[after, 2] * expected)
    np.testing.assert_array_equal(faulty[~after, 2][:-1], healthy[~after, 2][:-1])


def test_bad_faults_are_refused():
    with pytest.raises(ValueError, match="instance"):
        Fault("motor_loss", 4)
    with pytest.raises(ValueError, match="unknown fault"):
        Fault("servo_melted")


def test_accelerometer_and_magnetometer_at_rest():
    af = load_profile("paper").airframe
    world = World(af, WorldConfig(plant="stand", initial_eta_deg=(0.0, 0.0, 90.0)))
    r = world.read_sensors()
    assert r.accel == pytest.approx((0.0, 0.0, -GRAVITY_M_S2), abs=1e-9)
    assert r.mag[0] == pytest.approx(0.0, abs=1e-9) and r.mag[1] < 0  # north is to the left facing east


def test_sensor_delay_shifts_readings_by_whole_periods():
    from sim.sensors import SensorNoise

    af = load_profile("paper").airframe
    delayed = World(af, WorldConfig(plant="ideal", noise=SensorNoise(delay_steps=3)))
    prompt = World(af, WorldConfig(plant="ideal"))
    for world in (delayed, prompt):
        world.state[3:6] = [0.5, 0.0, 0.0]
    late, now = [], []
    for _ in range(20):
        late.append(delayed.read_sensors())
        now.append(prompt.read_sensors())
        delayed.step((0.1, 0.0, 0.0), 0.0)
        prompt.step((0.1, 0.0, 0.0), 0.0)
    # stamped when delivered (the lockstep echoes the current sensor time), the values 3 periods old
    assert [r.time_usec for r in late] == [r.time_usec for r in now] == [2000 * k for k in range(20)]
    assert [r.gyro for r in late[3:]] == [r.gyro for r in now[:-3]]
    assert [r.gyro for r in late[:3]] == [now[0].gyro] * 3 and now[3].gyro != now[0].gyro
