"""The Mahony filter against the simulator's sensors."""
import math

import numpy as np

from autopilot.control import load_profile
from autopilot.estimator import MahonyEstimator
from sim.sensors import SensorNoise
from sim.world import World, WorldConfig


def _track(noise, initial_deg=(10.0, -8.0, 40.0), seconds=10.0, spin=(0.3, -0.2, 0.5)):
    af = load_profile("paper").airframe
    world = World(af, WorldConfig(plant="ideal", initial_eta_deg=initial_deg, noise=noise, seed=3))
    world.state[3:6] = list(spin)  # a torque-free tumble the filter must follow
    est = MahonyEstimator()
    errors = []
    for _ in range(int(seconds / 0.002)):
        r = world.read_sensors()
        eta, omega = est.update(r.gyro, r.accel, r.mag, 0.002)
        world.step((0.0, 0.0, 0.0), 0.0)
        err = (np.degrees(np.array(eta) - np.array(world.eta())) + 180) % 360 - 180
        errors.append(err)
    return np.array(errors)


def test_initialises_from_accel_and_mag_and_follows_without_noise():
    err = _track(SensorNoise())
    assert np.abs(err[0]).max() < 0.5  # first sample: the initial attitude from gravity and north
    assert np.abs(err).max() < 1.0


def test_noise_stays_at_testbed_accuracy():
    err = _track(SensorNoise(gyro_rad_s=0.01, accel_m_s2=0.3, mag_gauss=0.01), spin=(0.0, 0.0, 0.0))
    settled = np.abs(err[1000:]).max(axis=0)
    assert settled[0] < 0.5 and settled[1] < 0.5 and settled[2] < 2.0  # the paper's ±0.5°/±2° testbed


def test_gyro_bias_is_learned():
    err = _track(SensorNoise(gyro_bias_rad_s=(0.02, -0.02, 0.01)), spin=(0.0, 0.0, 0.0), seconds=60.0)
    assert np.abs(err[-5000:]).max() < 0.3


def test_nan_sensor_values_do_not_poison_the_estimate():
    est = MahonyEstimator()
    est.update((0.0, 0.0, 0.0), (0.0, 0.0, -9.81), (0.21, 0.0, 0.43), 0.002)
    eta, omega = est.update((math.nan, 0.0, 0.0), (0.0, 0.0, -9.81), (0.21, 0.0, 0.43), 0.002)
    assert all(math.isfinite(x) for x in (*eta, *omega))
