"""What every controller step returns, and the guard that keeps NaN and inf out of it."""
from __future__ import annotations

import math
from dataclasses import dataclass

from .model import Vec3


@dataclass(slots=True)
class ControlOutput:
    """What a controller step produces; every field finite (the guard below enforces it)."""

    forces_n: Vec3
    tilt_cmd_rad: float
    torque_n_m: Vec3
    sliding: Vec3
    lambda_hat: tuple[float, float]
    fstar: Vec3 = (0.0, 0.0, 0.0)
    finite: bool = True


def all_finite(out: ControlOutput) -> bool:
    return all(math.isfinite(x) for x in (*out.forces_n, out.tilt_cmd_rad, *out.torque_n_m, *out.sliding,
                                          *out.fstar, *out.lambda_hat))


def safe_output(lambda_hat) -> ControlOutput:
    """Zero forces and level tilt: what a guard emits instead of a NaN (and state is not advanced)."""
    zero = (0.0, 0.0, 0.0)
    return ControlOutput(zero, 0.0, zero, zero, (lambda_hat[0], lambda_hat[1]), zero, finite=False)
