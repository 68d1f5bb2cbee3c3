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
from ..jit import njit

from .live import LiveArgs
from .model import Vec3
from .profiles import Airframe


def smc_allocation(torque_n_m: Vec3, thrust_n: float, af: Airframe) -> tuple[Vec3, float]:
    """Eq (49) with the throttle thrust F (the paper's "2L1" is l1). Returns (f, α)."""
    f1, f2, f3, alpha = smc_allocate(float(torque_n_m[0]), float(torque_n_m[1]), float(torque_n_m[2]),
                                     float(thrust_n), af.l1_m, af.l2_m, af.l3_m, af.k_m)
    return (f1, f2, f3), alpha


@njit(cache=True)
def smc_allocate(tau_r, tau_p, tau_y, thrust_n, l1, l2, l3, k):
    """Eq (49): (f1, f2, f3, α)."""
    pair = (l3 * thrust_n - tau_p) / (l2 + l3)  # S = f1 + f2
    f1 = pair / 2.0 + tau_r / (2.0 * l1)
    f2 = pair / 2.0 - tau_r / (2.0 * l1)
    a = thrust_n - pair  # f3 cosα
    b = (k * a - tau_y - k * pair) / l3  # f3 sinα
    return f1, f2, math.hypot(a, b), math.atan2(b, a)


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
    Bounds: f1, f2, f3 cosα in [0, f_max]; |f3 sinα| ≤ f3 cosα · tan α_max. The work is `wls_allocate`,
    compiled; this class keeps B and its inverse in step with the airframe's parameters.
    """

    def __init__(self, af: Airframe, weights: list[float]):
        self.af = af
        self.weights = weights
        self._args = LiveArgs(self.build_kernel_args, af, weights)

    def build_kernel_args(self) -> tuple:
        """`kernel_args()` computed afresh (for a controller that caches them with its own arguments)."""
        af = self.af
        b = virtual_input_matrix(af)
        return (b, np.linalg.inv(b), float(af.f_max_n), math.tan(math.radians(af.tilt_max_deg)),
                np.sqrt(np.asarray(self.weights, dtype=np.float64)))

    def kernel_args(self) -> tuple:
        """(B, B⁻¹, f_max, tan α_max, √w): what `wls_allocate` takes after the demand, up to date."""
        return self._args.get()

    def allocate(self, torque_n_m: Vec3, thrust_n: float) -> tuple[Vec3, float]:
        b, b_inv, f_max, tan_max, sqrt_w = self.kernel_args()
        f1, f2, f3, alpha = wls_allocate(b, b_inv, float(torque_n_m[0]), float(torque_n_m[1]), float(torque_n_m[2]),
                                         float(thrust_n), f_max, tan_max, sqrt_w)
        return (f1, f2, f3), alpha


_FEASIBLE_ROWS = np.array([[-1.0, 0, 0, 0], [1, 0, 0, 0], [0, -1, 0, 0], [0, 1, 0, 0], [0, 0, -1, 0], [0, 0, 1, 0],
                           [0, 0, -1, 1], [0, 0, -1, -1]])  # c·v ≤ h; the last two rows' −1 is scaled by tan α_max


@njit(cache=True)
def wls_allocate(b, b_inv, tau_roll, tau_pitch, tau_yaw, thrust, f_max, tan_max, sqrt_w):
    """(f1, f2, f3, α) for the demand [τφ, τθ, τψ, F] (the class docstring's steps 1 and 2)."""
    demand = np.array([tau_roll, tau_pitch, tau_yaw, thrust])
    v = _times(b_inv, demand)
    if _worst_violation(v, f_max, tan_max)[0] < 0:
        return _to_forces(v, f_max)
    yaw_ok, yaw = _feasible_yaw(b_inv, demand, f_max, tan_max)
    if yaw_ok:
        demand[2] = yaw
        return _to_forces(_times(b_inv, demand), f_max)
    return _to_forces(_active_set(b, b_inv, demand, f_max, tan_max, sqrt_w), f_max)


@njit(cache=True)
def _times(m, x):
    """m x for the 4×4 B or B⁻¹ (a loop: cheaper than a BLAS call at this size)."""
    out = np.zeros(4)
    for i in range(4):
        for j in range(4):
            out[i] += m[i, j] * x[j]
    return out


@njit(cache=True)
def _feasible_yaw(b_inv, demand, f_max, tan_max):
    """The yaw torque closest to the demand that keeps roll, pitch and thrust exact; (False, 0) if none does."""
    v0 = _times(b_inv, np.array([demand[0], demand[1], 0.0, demand[3]]))
    lo, hi = -np.inf, np.inf
    for row in range(8):  # each constraint c·v ≤ h, written as c·v0 + y c·d ≤ h, d = B⁻¹'s yaw column
        scale = tan_max if row >= 6 else 1.0
        h = f_max if row in (1, 3, 5) else 0.0
        base = slope = 0.0
        for i in range(4):
            c = _FEASIBLE_ROWS[row, i] * (scale if i == 2 else 1.0)
            base += c * v0[i]
            slope += c * b_inv[i, 2]
        if abs(slope) < 1e-15:
            if base > h + 1e-12:
                return False, 0.0
        elif slope > 0:
            hi = min(hi, (h - base) / slope)
        else:
            lo = max(lo, (h - base) / slope)
    if lo > hi:
        return False, 0.0
    return True, min(max(demand[2], lo), hi)


@njit(cache=True)
def _bounds(v, f_max, tan_max):
    lateral = max(v[2], 0.0) * tan_max
    return (0.0, 0.0, 0.0, -lateral), (f_max, f_max, f_max, lateral)


@njit(cache=True)
def _worst_violation(v, f_max, tan_max):
    """(index, bound) of the input furthest outside its bounds; index −1 when all are inside."""
    lo, hi = _bounds(v, f_max, tan_max)
    worst, index, bound = 0.0, -1, 0.0
    for i in range(4):
        if v[i] < lo[i] - 1e-12 and lo[i] - v[i] > worst:
            worst, index, bound = lo[i] - v[i], i, lo[i]
        elif v[i] > hi[i] + 1e-12 and v[i] - hi[i] > worst:
            worst, index, bound = v[i] - hi[i], i, hi[i]
    return index, bound


@njit(cache=True)
def _active_set(b, b_inv, demand, f_max, tan_max, sqrt_w):
    """Step 2: fix the most violated input at its bound, weighted least squares for the free ones; at most
    four times (each pass fixes one more)."""
    fixed = np.zeros(4, dtype=np.bool_)
    v = _times(b_inv, demand)
    for _ in range(4):
        index, bound = _worst_violation(v, f_max, tan_max)
        if index < 0:
            break
        fixed[index] = True
        v[index] = bound
        free = np.zeros(4, dtype=np.int64)
        k = 0
        for j in range(4):
            if fixed[j]:
                continue
            free[k] = j
            k += 1
            v[j] = 0.0
        residual = demand - _times(b, v)  # what the fixed inputs leave for the free ones
        a = np.empty((4, k))
        for i in range(4):
            residual[i] *= sqrt_w[i]
            for c in range(k):
                a[i, c] = b[i, free[c]] * sqrt_w[i]
        x = _least_squares(a, residual, k)
        for c in range(k):
            v[free[c]] = x[c]
    lo, hi = _bounds(v, f_max, tan_max)
    return np.minimum(np.maximum(v, np.array(lo)), np.array(hi))


@njit(cache=True)
def _least_squares(a, y, k):
    """x minimising |a x − y| for the 4×k matrix a of full column rank (k ≤ 3, B's columns weighted):
    Householder QR, then R x = Qᵀy. In place on a and y (a LAPACK call would cost ten times more)."""
    for j in range(k):
        norm = 0.0
        for i in range(j, 4):
            norm += a[i, j] * a[i, j]
        norm = math.sqrt(norm)
        if norm == 0.0:
            continue
        alpha = -norm if a[j, j] >= 0.0 else norm
        a[j, j] -= alpha  # the reflector's vector u = a[j:, j] − α e_j, with |u|² = 2 norm (norm + |a_jj|)
        u2 = 2.0 * norm * (norm + abs(a[j, j] + alpha))
        for c in range(j + 1, k):
            dot = 0.0
            for i in range(j, 4):
                dot += a[i, j] * a[i, c]
            scale = 2.0 * dot / u2
            for i in range(j, 4):
                a[i, c] -= scale * a[i, j]
        dot = 0.0
        for i in range(j, 4):
            dot += a[i, j] * y[i]
        scale = 2.0 * dot / u2
        for i in range(j, 4):
            y[i] -= scale * a[i, j]
        a[j, j] = alpha  # R's diagonal
    x = np.zeros(k)
    for j in range(k - 1, -1, -1):
        acc = y[j]
        for c in range(j + 1, k):
            acc -= a[j, c] * x[c]
        x[j] = acc / a[j, j] if a[j, j] != 0.0 else 0.0
    return x


@njit(cache=True)
def _to_forces(v, f_max):
    f1, f2, a, b = v[0], v[1], v[2], v[3]
    f3 = min(math.hypot(a, b), f_max)  # the tail's thrust limit is on |f3|, not on its vertical part
    return f1, f2, f3, math.atan2(b, a) if a > 0.0 or b != 0.0 else 0.0
