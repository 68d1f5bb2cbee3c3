"""`autopilot.jit`: the daemons' kernels load without scipy.linalg, and BLAS still works where asked for."""
import subprocess
import sys

PROBE = r"""
import sys
import numpy as np
import sim.physics as physics, autopilot.estimator_kernels, autopilot.control
from numba import njit

loaded_scipy_linalg = "scipy.linalg" in sys.modules
power = physics.rotor_power_w(8.0, 0.5, 2.0)  # a kernel loaded at import, called

@njit(cache=False)
def dot(a, b):
    return np.dot(a, b)

print(loaded_scipy_linalg, power, dot(np.arange(3.0), np.arange(3.0)))
"""


def test_kernels_load_without_scipy_linalg_and_np_dot_still_compiles():
    done = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    loaded, power, dot = done.stdout.split()
    assert loaded == "False"  # the import that cost each daemon ~0.3 s of its start
    assert float(power) == 16.0  # T^1.5 / sqrt(2 rho A) = 8^1.5 / sqrt(2)
    assert float(dot) == 5.0  # numba imported scipy's BLAS when a kernel needed it
