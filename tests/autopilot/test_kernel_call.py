"""Kernels called through their compiled entry point: the same results as through Numba's dispatcher, and
the dispatcher kept wherever the entry point could be the wrong one."""
import os

import numpy as np
import pytest
from numba import njit

from autopilot.kernel_call import DirectCall, entry_point

pytestmark = pytest.mark.skipif(os.environ.get("NUMBA_DISABLE_JIT") == "1", reason="JIT disabled")


@njit("float64(float64, UniTuple(float64, 3), float64[:])")
def _explicit(a, t, arr):
    return a * t[0] + t[2] - arr[1]


@njit
def _lazy(a, t):
    return a * t[0] + t[1]


@njit
def _two_signatures(x):
    return x + 1


def test_the_entry_point_of_a_compiled_signature_computes_what_the_dispatcher_does():
    call = entry_point(_explicit)
    assert call is not _explicit and call.__class__.__name__ == "builtin_function_or_method"
    arr = np.array([1.0, 2.0, 3.0])
    assert call(2.0, (1.5, 0.0, 4.0), arr) == _explicit(2.0, (1.5, 0.0, 4.0), arr) == 5.0
    assert call(2, (1, 0, 4), arr) == 4.0  # ints unboxed as floats, as the signature says
    with pytest.raises(TypeError):
        call(2.0, (1.5, 0.0), arr)  # a tuple of the wrong length
    with pytest.raises(TypeError):
        call(2.0, (1.5, 0.0, 4.0), arr.astype(np.float32))  # an array of the wrong dtype


def test_a_lazy_kernel_is_called_directly_once_its_first_call_compiled_it():
    direct = DirectCall(_lazy)
    assert direct.call(2.0, (3.0, 1.0)) == 7.0  # through the dispatcher: compiles
    assert direct.call is not _lazy and direct.call.__class__.__name__ == "builtin_function_or_method"
    assert direct.call(0.5, (4.0, -1.0)) == _lazy(0.5, (4.0, -1.0)) == 1.0


def test_a_kernel_with_several_signatures_keeps_its_dispatcher():
    assert _two_signatures(1) == 2 and _two_signatures(1.5) == 2.5
    assert entry_point(_two_signatures) is _two_signatures
    direct = DirectCall(_two_signatures)
    assert direct.call(2.5) == 3.5 and direct.call(2) == 3 and direct.call is _two_signatures


def test_plain_python_is_its_own_entry_point():
    def plain(x):
        return 2 * x

    assert entry_point(plain) is plain
    direct = DirectCall(plain)
    assert direct.call(4) == 8 and direct.call is plain
