"""Control allocation: torque (and thrust) demand -> rotor forces and tail tilt.

The full torque map (9) is linear in the virtual inputs v = (f1, f2, f3 cosα, f3 sinα):

    τφ = l1 f1 − l1 f2
    τθ = −l2 f1 − l2 f2 + l3 a − k b          (a = f3 cosα, b = f3 sinα)
    τψ = −k f1 − k f2 + k a − l3 b
    F  = f1 + f2 + a

so [τ; F] = B v with a constant, invertible B. Both the SMC's allocation (49) and the
physical FTC's weighted least squares work on it; α = atan2(b, a), f3 = hypot(a, b).
Unlike Â⁻¹ of the paper this map is well conditioned at the hover trim angle α*.
"""
from __future__ import annotations

import math

import numpy as np

from .model import Vec3
from .profiles import Airframe


def smc_allocation(torque_n_m: Vec3, thrust_n: float, af: Airframe) -> tuple[Vec3, float]:
    """Eq (49) with the throttle thrust F (the paper's "2L1" is l1). Returns (f, α)."""
    tau_r, tau_p, tau_y = torque_n_m
    l1, l2, l3, k = af.l1_m, af.l2_m, af.l3_m, af.k_m
    pair = (l3 * thrust_n - tau_p) / (l2 + l3)  # S = f1 + f2
    f1 = pair / 2.0 + tau_r / (2.0 * l1)
    f2 = pair / 2.0 - tau_r / (2.0 * l1)
    a = thrust_n - pair  # f3 cosα
    b = (k * a - tau_y - k * pair) / l3  # f3 sinα
    return (f1, f2, math.hypot(a, b)), math.atan2(b, a)


def virtual_input_matrix(af: Airframe) -> np.ndarray:
    l1, l2, l3, k = af.l1_m, af.l2_m, af.l3_m, af.k_m
    return np.array(
        [[l1, -l1, 0.0, 0.0], [-l2, -l2, l3, -k], [-k, -k, k, -l3], [1.0, 1.0, 1.0, 0.0]]
    )


class WlsAllocator:
    """Box-constrained allocation over [τφ, τθ, τψ, F], priorities roll = pitch > thrust > yaw.

    Unsaturated demands are met exactly (B is square). When a bound is hit:
    1. yaw first gives way: with roll, pitch and thrust met exactly, v is affine in the yaw
       torque y, v(y) = v0 + y d, and every bound is linear in y, so the feasible y form an
       interval; the yaw demand is clipped into it (exact for the lowest priority);
    2. if no yaw torque makes roll, pitch and thrust feasible, weighted least squares with the
       most violated input fixed at its bound, re-solved at most four times (active set).
    Bounds: f1, f2, f3 cosα in [0, f_max]; |f3 sinα| ≤ f3 cosα · tan α_max.
    """

    def __init__(self, af: Airframe, weights: list[float]):
        self.af = af
        self.weights = weights
        self._geometry = None
        self._refresh()

    def _refresh(self) -> None:
        af = self.af
        key = (af.l1_m, af.l2_m, af.l3_m, af.k_m)
        if key != self._geometry:
            self._b = virtual_input_matrix(af)
            self._b_inv = tuple(tuple(row) for row in np.linalg.inv(self._b).tolist())
            self._geometry = key

    def allocate(self, torque_n_m: Vec3, thrust_n: float) -> tuple[Vec3, float]:
        self._refresh()
        demand = (torque_n_m[0], torque_n_m[1], torque_n_m[2], thrust_n)
        v = self._solve(demand)
        if not self._violations(v):
            return self._to_forces(v)
        yaw = self._feasible_yaw(demand)
        if yaw is not None:
            return self._to_forces(self._solve((demand[0], demand[1], yaw, demand[3])))
        return self._to_forces(self._active_set(np.array(demand)))

    def _solve(self, demand) -> list[float]:
        """B⁻¹ [τφ, τθ, τψ, F]: the exact virtual inputs of an unsaturated demand."""
        return [sum(self._b_inv[i][j] * demand[j] for j in range(4)) for i in range(4)]

    def _feasible_yaw(self, demand) -> float | None:
        """The yaw torque closest to the demand that keeps roll, pitch and thrust exact; None if none does."""
        v0 = self._solve((demand[0], demand[1], 0.0, demand[3]))
        d = [self._b_inv[i][2] for i in range(4)]
        tan_max = math.tan(math.radians(self.af.tilt_max_deg))
        f_max = self.af.f_max_n
        # each constraint c·v ≤ h, written as c·v0 + y c·d ≤ h
        rows = [((-1, 0, 0, 0), 0.0), ((1, 0, 0, 0), f_max), ((0, -1, 0, 0), 0.0), ((0, 1, 0, 0), f_max),
                ((0, 0, -1, 0), 0.0), ((0, 0, 1, 0), f_max), ((0, 0, -tan_max, 1), 0.0), ((0, 0, -tan_max, -1), 0.0)]
        lo, hi = -math.inf, math.inf
        for c, h in rows:
            base = sum(ci * vi for ci, vi in zip(c, v0))
            slope = sum(ci * di for ci, di in zip(c, d))
            if abs(slope) < 1e-15:
                if base > h + 1e-12:
                    return None
            elif slope > 0:
                hi = min(hi, (h - base) / slope)
            else:
                lo = max(lo, (h - base) / slope)
        if lo > hi:
            return None
        return min(max(demand[2], lo), hi)

    def _bounds(self, v) -> list[tuple[float, float]]:
        f_max = self.af.f_max_n
        lateral = max(v[2], 0.0) * math.tan(math.radians(self.af.tilt_max_deg))
        return [(0.0, f_max), (0.0, f_max), (0.0, f_max), (-lateral, lateral)]

    def _violations(self, v) -> list[tuple[float, int, float]]:
        out = []
        for i, (lo, hi) in enumerate(self._bounds(v)):
            if v[i] < lo - 1e-12:
                out.append((lo - v[i], i, lo))
            elif v[i] > hi + 1e-12:
                out.append((v[i] - hi, i, hi))
        return out

    def _active_set(self, demand: np.ndarray) -> list[float]:
        sqrt_w = np.sqrt(np.asarray(self.weights, dtype=float))
        fixed: dict[int, float] = {}
        v = np.linalg.solve(self._b, demand)
        for _ in range(4):
            violations = self._violations(v)
            if not violations:
                break
            _, index, bound = max(violations)
            fixed[index] = bound
            free = [i for i in range(4) if i not in fixed]
            residual = demand - self._b[:, list(fixed)] @ np.array(list(fixed.values()))
            v = np.zeros(4)
            for i, value in fixed.items():
                v[i] = value
            if free:
                a = self._b[:, free] * sqrt_w[:, None]
                v[free] = np.linalg.lstsq(a, residual * sqrt_w, rcond=None)[0]
        lo_hi = self._bounds(v)
        return [min(max(v[i], lo_hi[i][0]), lo_hi[i][1]) for i in range(4)]

    def _to_forces(self, v) -> tuple[Vec3, float]:
        f1, f2, a, b = (float(x) for x in v)
        f3 = math.hypot(a, b)
        if f3 > self.af.f_max_n:  # the tail's thrust limit is on |f3|, not on its vertical part
            f3 = self.af.f_max_n
        return (f1, f2, f3), math.atan2(b, a) if a > 0.0 or b != 0.0 else 0.0
