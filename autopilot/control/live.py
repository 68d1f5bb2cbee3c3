"""Kernel arguments built from live parameters, rebuilt only when one of them changed.

The parameter registry writes gains and airframe values in place, so a PARAM_SET reaches the law on its
next step with no copy in between (profiles.py): a controller cannot convert them once for good. Converting
them into the kernel's plain floats every 2 ms step cost more than the compiled law itself; comparing the
parameter objects' fields with a snapshot of them is one C-level comparison per object (dicts and lists
compare item by item, identical objects at once), a tenth of that.
"""
from __future__ import annotations

from typing import Any, Callable


def _snapshot(obj) -> dict:
    """The object's fields now, lists copied: an in-place write to a gain list shows as a difference."""
    return {name: value.copy() if isinstance(value, list) else value for name, value in vars(obj).items()}


class LiveArgs:
    """`build()` over `sources` (dataclass instances or lists), cached until a field of a source changes."""

    __slots__ = ("_build", "_sources", "_live", "_seen", "_value")

    def __init__(self, build: Callable[[], Any], *sources):
        self._build = build
        self._sources = sources
        self._live = [s if isinstance(s, list) else vars(s) for s in sources]  # the objects' own field dicts
        self._seen: list | None = None
        self._value = None

    def get(self):
        """The arguments for the current parameter values."""
        if self._live != self._seen:
            snapshot = [s.copy() if isinstance(s, list) else _snapshot(s) for s in self._sources]
            self._value = self._build()  # may raise (an inconsistent value): then it is tried again next call
            self._seen = snapshot
        return self._value
