"""Calling a compiled kernel without Numba's dispatcher.

Before every call, Numba's dispatcher works out the types of the arguments in Python to pick the compiled
signature: about 1 µs for a kernel with a dozen tuple arguments, as much as the whole attitude law. A kernel
with one compiled signature has one entry point, the compiled wrapper that unboxes the arguments by that
signature (converting an int to a float, raising TypeError on a tuple of the wrong length or an array of
the wrong dtype). The hot per-step callers, whose argument types are fixed by construction, call it
directly; everything else keeps the dispatcher.
"""
from __future__ import annotations


def entry_point(kernel):
    """The compiled entry of `kernel`'s only signature; the kernel itself when it is not compiled yet, has
    several signatures, or runs as plain Python (NUMBA_DISABLE_JIT)."""
    overloads = getattr(kernel, "overloads", None)
    if overloads is not None and len(overloads) == 1:
        return next(iter(overloads.values())).entry_point
    return kernel


class DirectCall:
    """A lazily compiled kernel (no explicit signature): `call` is the dispatcher until the first call has
    compiled (or loaded) it, its entry point from then on."""

    __slots__ = ("kernel", "call")

    def __init__(self, kernel):
        self.kernel = kernel
        resolved = entry_point(kernel)
        self.call = self._first if resolved is kernel else resolved

    def _first(self, *args):
        result = self.kernel(*args)
        self.call = entry_point(self.kernel)
        return result
