"""Numba twins of `model.py`'s functions, for the compiled kernels (`ftc.py`, `allocation.py`).

The same source compiled, not a second copy: each name here is `njit(model.<name>)`, so a test of the
model function tests the math the kernels run. Python callers keep using `model.py` directly (a JIT
called per 3-vector from Python costs more than it saves); kernels call these.
"""
from __future__ import annotations

from pathlib import Path

from ..jit import njit

from ..kernel_cache import cache_dir_of, drop_stale_cache
from . import model

HERE = Path(__file__).resolve().parent
# the sources compiled into the kernels of ftc.py, allocation.py, smc.py and relaxed.py (each calls into the others)
KERNEL_SOURCES = tuple(HERE / name for name in ("model.py", "compiled.py", "ftc.py", "allocation.py", "smc.py",
                                                "relaxed.py"))
for _stem in ("ftc", "allocation", "smc", "relaxed"):
    drop_stale_cache(cache_dir_of(model.matvec), _stem, KERNEL_SOURCES)


def _compiled(fn):
    return njit(cache=True)(fn)


gyro_coupling = _compiled(model.gyro_coupling)
euler_rate_matrix = _compiled(model.euler_rate_matrix)
euler_rate_matrix_dot = _compiled(model.euler_rate_matrix_dot)
euler_rate_matrix_inv = _compiled(model.euler_rate_matrix_inv)
matvec = _compiled(model.matvec)
matTvec = _compiled(model.matTvec)
euler_to_quat = _compiled(model.euler_to_quat)
quat_to_rotation = _compiled(model.quat_to_rotation)
solve3 = _compiled(model.solve3)
torque_map_lambda = _compiled(model.torque_map_lambda)
wrap_pi = _compiled(model.wrap_pi)
