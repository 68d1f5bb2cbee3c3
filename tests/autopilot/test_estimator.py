"""The Mahony filter against the simulator's sensors; its compiled kernel against the same source interpreted."""
import math

import numpy as np
import pytest

from tests.kernels import assert_compiled_once, script_output

from autopilot import estimator_kernels as K
from autopilot.control import load_profile, model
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


def test_kernels_are_compiled_once():
    """The filter runs in the compiled kernel (explicit signatures: loaded at import, never recompiled)."""
    assert_compiled_once(K.mahony_update, K.quat_to_rotation, K.quat_to_euler, K.euler_to_quat)


def test_the_compiled_model_functions_agree_with_model_py_bit_for_bit():
    """The kernels call `njit(model.quat_to_rotation)` etc.: the same source, compiled without fastmath."""
    rng = np.random.default_rng(4)
    for eta in rng.uniform(-3.0, 3.0, (200, 3)).tolist():
        eta = (eta[0], eta[1] / 2.0, eta[2])
        q = model.euler_to_quat(eta)
        assert K.euler_to_quat(eta) == q
        assert K.quat_to_rotation(q) == model.quat_to_rotation(q)
        assert K.quat_to_euler(q) == model.quat_to_euler(q)


def test_outputs_are_tuples_of_python_floats_and_any_sequence_is_taken():
    est = MahonyEstimator()
    eta, omega = est.update([0.0, 0.0, 0.0], np.array([0.0, 0.0, -9.81]), (0, 0.0, 0.4), 0.002)
    for values in (eta, omega, est.q, est.bias):
        assert type(values) is tuple and all(type(v) is float for v in values)
    assert est.elapsed_s == pytest.approx(0.002) and type(est.elapsed_s) is float
    est.kp_acc = 3.0  # the gains are read at every update
    assert est.kp_acc == 3.0 and MahonyEstimator().kp_acc == 2.0


# Run in-process (compiled) and in a child with NUMBA_DISABLE_JIT=1 (interpreted): alignment, a tumble with
# noise and bias, the vehicle's own acceleration taken out, a NaN restart.
TRACK = r'''
import json, math
import numpy as np
from autopilot.control.model import matTvec, quat_to_rotation
from autopilot.estimator import MahonyEstimator
est = MahonyEstimator()
rng = np.random.default_rng(11)
noise = rng.normal(0.0, 1.0, (3000, 9)).tolist()
q, out = (0.96, 0.2, -0.1, 0.17), []
for k in range(3000):
    w = (0.3 * math.sin(0.002 * k), -0.2, 0.5 * math.cos(0.003 * k))
    rot = quat_to_rotation(q)
    f = matTvec(rot, (0.2, 0.0, -9.8))
    m = matTvec(rot, (0.21, 0.0, 0.43))
    z = noise[k]
    gyro = (w[0] + 0.01 + 0.01 * z[0], w[1] - 0.02 + 0.01 * z[1], w[2] + 0.01 * z[2])
    if k == 2000:
        gyro = (math.nan, 0.0, 0.0)
    eta, omega = est.update(gyro, tuple(f[i] + 0.3 * z[3 + i] for i in range(3)),
                            tuple(m[i] + 0.01 * z[6 + i] for i in range(3)), 0.002, (0.2, 0.0, 0.0), 0.2)
    out.append([*eta, *omega, *(est.q or ()), est.elapsed_s])
    qw, qx, qy, qz = q
    h = 0.001
    q = (qw + h * (-qx * w[0] - qy * w[1] - qz * w[2]), qx + h * (qw * w[0] + qy * w[2] - qz * w[1]),
         qy + h * (qw * w[1] - qx * w[2] + qz * w[0]), qz + h * (qw * w[2] + qx * w[1] - qy * w[0]))
    n = math.sqrt(sum(c * c for c in q))
    q = tuple(c / n for c in q)
print(json.dumps(out))
'''


def test_compiled_and_interpreted_source_agree_bit_for_bit():
    """No fastmath and the same operation order: NUMBA_DISABLE_JIT=1 runs estimator_kernels.py as Python with
    the same results to the last bit."""
    interpreted = script_output(TRACK, jit=False)
    compiled = script_output(TRACK, jit=True)
    assert len(compiled) == 3000 and compiled == interpreted
    assert len(compiled[2000]) == 7 and len(compiled[2001]) == 11  # the NaN restarted the filter
