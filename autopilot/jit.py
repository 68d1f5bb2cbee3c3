"""Numba for every kernel module here: import `njit` and the types from this module, not from numba.

Numba's first compilation (or cache load) imports `numba.np.arraymath`, which imports scipy.linalg only to
see whether a BLAS is there for `np.dot` and the like: about 0.3 s of each daemon's start, for nothing, as no
kernel here calls them. So that probe is made to fail at once. Numba then sums the few inner products that
would have used BLAS (np.correlate, np.convolve) in its own loop; a kernel that did call `np.dot` would still
get BLAS, as numba imports scipy again when it types one (tests/autopilot/test_jit.py).
"""
from __future__ import annotations

import sys

from numba import boolean, float64, int64, njit, types, void


def _skip_blas_probe() -> None:
    if "numba.np.arraymath" in sys.modules or "scipy.linalg" in sys.modules:
        return
    sys.modules["scipy.linalg"] = None  # `import scipy.linalg.cython_blas` raises ImportError
    try:
        import numba.np.arraymath  # noqa: F401
    finally:
        del sys.modules["scipy.linalg"]


_skip_blas_probe()

__all__ = ["boolean", "float64", "int64", "njit", "types", "void"]
