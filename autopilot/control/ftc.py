"""The adaptive robust fault-tolerant controller of Wang & Xian (2020), §3.

Adaptive backstepping + non-singular terminal sliding mode, no fault diagnosis: the
controller sees only attitude and rates; the stuck servo enters through the unknown
λ1 = l3 cosα_f, λ2 = k cosα_f − l3 sinα_f that λ̂ estimates.

Two allocations share one attitude law (`attitude_law`, eqs 16–22 and the first half of 21):
* `PaperFtc`: f = Â⁻¹ τ_d exactly as eq (21) with the adaptive Â of eqs (23)–(27);
* `WlsFtc` (the physical FTC, DESIGN §4): τ_d and a thrust demand allocated by
  box-constrained weighted least squares (`allocation.py`), motor limits respected.

Numerics the paper leaves out (DESIGN §3): sign-preserving fractional powers, ‖v‖²
regularised by `eps`, ‖f*‖ bounded by `fstar_max`, an optional boundary layer
(default 0 = the paper's f*), and a finite-output guard.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from ..jit import njit

from .allocation import WlsAllocator, wls_allocate
from .live import LiveArgs
from ..kernel_call import DirectCall
from .compiled import (euler_rate_matrix, euler_rate_matrix_dot, euler_rate_matrix_inv, gyro_coupling, matvec, solve3,
                       torque_map_lambda, wrap_pi)
from .model import Vec3, fault_lambdas, float3
from .output import ControlOutput, safe_output
from .profiles import Airframe, FtcGains
from .setpoint import AttitudeSetpoint

PITCH_LIMIT_RAD = math.radians(85.0)  # R(η) is singular at θ = ±90°; the law clamps θ here


@njit(cache=True)
def sgnpow(x: float, r: float) -> float:
    """x^{p/q} for odd p, q: sign(x)|x|^r (a plain ** of a negative float is complex)."""
    return math.copysign(abs(x) ** r, x)


@dataclass(slots=True)
class LawTerms:
    torque_n_m: Vec3  # τ_d = J R⁻¹ u
    sliding: Vec3  # s, eq (19)
    v: Vec3  # (sᵀ β D R)ᵀ, eq (22); also drives the adaptation, eq (24)
    fstar: Vec3
    error: Vec3  # e = η − η_d


def attitude_law(
    eta: Vec3, omega: Vec3, sp: AttitudeSetpoint, integral_e: Vec3, af: Airframe, g: FtcGains
) -> LawTerms:
    """Eqs (16)–(22) and τ_d = J R⁻¹ u of eq (21), for the current state: `law`, compiled."""
    return LawTerms(*law(float3(eta), float3(omega), float3(sp.eta_rad), float3(sp.eta_dot_rad_s),
                         float3(sp.eta_ddot_rad_s2), float3(integral_e), float3(af.inertia_kg_m2), *law_gains(g)))


def law_gains(g: FtcGains) -> tuple:
    """The gains as `law` takes them (plain floats, p/q as the exponent r)."""
    return (float3(g.c1), float3(g.c2), float3(g.beta), g.p / g.q, float(g.b0), float(g.b1), float(g.b2), float(g.eps),
            float(g.boundary_layer), float(g.fstar_max))


class FloatState:
    """A controller's state vector (∫e, λ̂): kept as the float tuple its kernel takes and returns, read and
    written from outside as a list."""

    def __set_name__(self, owner, name):
        self.attr = "_" + name

    def __get__(self, obj, objtype=None):
        return self if obj is None else list(getattr(obj, self.attr))

    def __set__(self, obj, value):
        setattr(obj, self.attr, tuple(float(v) for v in value))


@njit(cache=True)
def law(eta, omega, eta_d, eta_dot_d, eta_ddot_d, integral_e, inertia, c1, c2, beta, r, b0, b1, b2, eps,
        boundary_layer, fstar_max):
    """Eqs (16)–(22) and τ_d = J R⁻¹ u of eq (21) over plain 3-tuples: returns (τ_d, s, v, f*, e)."""
    eta = (eta[0], max(-PITCH_LIMIT_RAD, min(PITCH_LIMIT_RAD, eta[1])), eta[2])
    e = (eta[0] - eta_d[0], eta[1] - eta_d[1], wrap_pi(eta[2] - eta_d[2]))
    R = euler_rate_matrix(eta)
    eta_dot = matvec(R, omega)  # eq (2)
    x2 = np.zeros(3)
    xi_dot = np.zeros(3)
    s = np.zeros(3)
    d = np.zeros(3)
    for i in range(3):
        ratio = c2[i] / c1[i]
        x1 = c1[i] * e[i] + c2[i] * integral_e[i]  # eq (16)
        xi = eta_dot_d[i] - ratio * e[i]  # eq (18)
        x2[i] = eta_dot[i] - xi  # eq (17)
        xi_dot[i] = eta_ddot_d[i] - ratio * (eta_dot[i] - eta_dot_d[i])
        s[i] = x1 + beta[i] * sgnpow(x2[i], r)  # eq (19)
        d[i] = abs(x2[i]) ** (r - 1.0)  # diag{x2^{p/q-1}} ≥ 0
    # M = β D R; v = Mᵀ s (eq 22). ‖M‖ is the Frobenius norm: an upper bound of the
    # induced norm, so the Lyapunov inequality (39) still holds.
    v = np.zeros(3)
    norm_m2 = 0.0
    for i in range(3):
        for j in range(3):
            m_ij = beta[i] * d[i] * R[i][j]
            v[j] += m_ij * s[i]
            norm_m2 += m_ij * m_ij
    norm_s = math.sqrt(s[0] * s[0] + s[1] * s[1] + s[2] * s[2])
    rho_bar = (
        b0
        + b1 * math.sqrt(eta[0] ** 2 + eta[1] ** 2 + eta[2] ** 2)
        + b2 * (omega[0] ** 2 + omega[1] ** 2 + omega[2] ** 2)
    )  # assumption 1, eq (6)
    norm_v = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    gain = norm_s * math.sqrt(norm_m2) * rho_bar / (norm_v * max(norm_v, boundary_layer) + eps)  # eq (22)
    if gain * norm_v > fstar_max:
        gain = fstar_max / norm_v
    fstar = (gain * v[0], gain * v[1], gain * v[2])
    G = gyro_coupling(omega, inertia)  # eq (8)
    RG = matvec(R, G)
    Rdot_w = matvec(euler_rate_matrix_dot(eta, eta_dot), omega)
    Rf = matvec(R, fstar)
    u = np.zeros(3)
    for i in range(3):
        u[i] = -RG[i] - Rdot_w[i] + xi_dot[i] - c1[i] / (r * beta[i]) * sgnpow(x2[i], 2.0 - r) - Rf[i]  # eq (21)
    w_dot = matvec(euler_rate_matrix_inv(eta), (u[0], u[1], u[2]))
    tau = (inertia[0] * w_dot[0], inertia[1] * w_dot[1], inertia[2] * w_dot[2])  # τ_d = J R⁻¹ u
    return tau, (s[0], s[1], s[2]), (v[0], v[1], v[2]), fstar, e


def lambda_bounds(af: Airframe, g: FtcGains) -> tuple[tuple[float, float], tuple[float, float]]:
    """Projection box (eqs 26–27) from the tilt interval [tilt_lo, tilt_hi].

    λ2(α) is monotone on any interval inside ±70° for these geometries, λ1 = l3 cosα
    peaks at α = 0. Raises if a corner of the box comes near det Â = 0 (eq 25).
    """
    lo, hi = math.radians(g.tilt_lo_deg), math.radians(g.tilt_hi_deg)
    l3, k = af.l3_m, af.k_m
    cos_max = 1.0 if lo <= 0.0 <= hi else max(math.cos(lo), math.cos(hi))
    lam1 = (l3 * min(math.cos(lo), math.cos(hi)), l3 * cos_max)
    lam2_ends = (fault_lambdas(lo, l3, k)[1], fault_lambdas(hi, l3, k)[1])
    lam2 = (min(lam2_ends), max(lam2_ends))
    dets = [k * a - af.l2_m * b for a in lam1 for b in lam2]
    margin = 0.05 * k * l3
    if not (min(dets) > margin or max(dets) < -margin):
        trim = math.degrees(af.trim_tilt_rad)
        raise ValueError(
            f"tilt range [{g.tilt_lo_deg}, {g.tilt_hi_deg}] deg lets det Â reach 0 (eq 25): "
            f"the hover trim angle α* = {trim:.1f} deg must lie outside it with margin"
        )
    return lam1, lam2


class PaperFtc:
    """The paper-faithful FTC: eq (21) with f = Â⁻¹ τ_d and the adaptive law (24)–(27).

    Tilt command before (and after) a fault — the paper leaves it open (DESIGN §4 item 5):
    the servo is commanded to the angle λ̂ implies, cosα = λ̂1/l3, sinα = (kλ̂1/l3 − λ̂2)/l3,
    so with a healthy servo Â matches the real map and λ̂ is the controller's belief of α.
    """

    name = "ftc"
    integral_e = FloatState()
    lambda_hat = FloatState()

    def __init__(self, airframe: Airframe, gains: FtcGains, initial_tilt_rad: float = 0.0):
        self.airframe = airframe
        self.gains = gains
        self.initial_tilt_rad = initial_tilt_rad
        self._args = LiveArgs(self._kernel_args, airframe, gains)
        self.reset()

    def reset(self) -> None:
        self.integral_e = [0.0, 0.0, 0.0]
        self.lambda_hat = list(fault_lambdas(self.initial_tilt_rad, self.airframe.l3_m, self.airframe.k_m))

    def tilt_from_lambda(self) -> float:
        af = self.airframe
        return tilt_from_lambda(self.lambda_hat[0], self.lambda_hat[1], af.l3_m, af.k_m, math.radians(af.tilt_max_deg))

    def _kernel_args(self) -> tuple:
        """(J, gains, σ, the projection box of eqs 26–27, geometry) as `paper_ftc_step` takes them."""
        af, g = self.airframe, self.gains
        geometry = (float(af.l1_m), float(af.l2_m), float(af.l3_m), float(af.k_m), math.radians(af.tilt_max_deg))
        return (float3(af.inertia_kg_m2), law_gains(g), (float(g.sigma1), float(g.sigma2)), lambda_bounds(af, g),
                geometry)

    def step(self, eta: Vec3, omega: Vec3, sp: AttitudeSetpoint, dt_s: float) -> ControlOutput:
        inertia, gains, sigmas, bounds, geometry = self._args.get()
        return self.take(PAPER_FTC_STEP.call(
            float3(eta), float3(omega), sp.eta_rad, sp.eta_dot_rad_s, sp.eta_ddot_rad_s2, self._integral_e,
            self._lambda_hat, float(dt_s), inertia, gains, sigmas, bounds, geometry))

    def answer_args(self, sp: AttitudeSetpoint) -> tuple:
        """`paper_ftc_step`'s arguments but η, ω and dt, which the lockstep's compiled answer reads from the
        sensor datagram (`answer_kernels`); its result comes back through `take`."""
        return (sp.eta_rad, sp.eta_dot_rad_s, sp.eta_ddot_rad_s2, self._integral_e, self._lambda_hat,
                *self._args.get())

    def take(self, result: tuple) -> ControlOutput:
        """The step kernel's result: the output, and the new state when it is finite."""
        forces, tilt, tau, s, fstar, lambda_hat, integral, finite = result
        if not finite:
            return safe_output(self._lambda_hat)
        out = ControlOutput(forces, tilt, tau, s, self._lambda_hat, fstar)
        self.take_state((integral, lambda_hat))
        return out

    def take_state(self, state: tuple) -> None:
        """(∫e, λ̂) as the step kernel returns them: `take`, and the in-process loop's compiled steps
        (`sim.inprocess_kernels`)."""
        self._integral_e, self._lambda_hat = state


@njit(cache=True)
def tilt_from_lambda(lambda1, lambda2, l3, k, tilt_max_rad):
    """The servo command λ̂ implies: cosα = λ̂1/l3, sinα = (kλ̂1/l3 − λ̂2)/l3, within the servo's range."""
    return max(-tilt_max_rad, min(tilt_max_rad, math.atan2(k * lambda1 / l3 - lambda2, lambda1)))


@njit(cache=True)
def paper_ftc_step(eta, omega, eta_d, eta_dot_d, eta_ddot_d, integral_e, lambda_hat, dt_s, inertia, gains, sigmas,
                   bounds, geometry):
    """One paper-FTC step in one call: `law`, f = Â⁻¹ τ_d (eqs 21, 23), the adaptive law (24) with its
    projection (26)–(27), ∫e dt. Returns (f, α, τ_d, s, f*, the new λ̂, the new ∫e, finite)."""
    c1, c2, beta, r, b0, b1, b2, eps, boundary_layer, fstar_max = gains
    l1, l2, l3, k, tilt_max_rad = geometry
    tau, s, v, fstar, e = law(eta, omega, eta_d, eta_dot_d, eta_ddot_d, integral_e, inertia, c1, c2, beta, r, b0,
                              b1, b2, eps, boundary_layer, fstar_max)
    forces = solve3(torque_map_lambda(lambda_hat[0], lambda_hat[1], l1, l2, k), tau)  # f = Â⁻¹ τ_d, eq (21)
    tilt = tilt_from_lambda(lambda_hat[0], lambda_hat[1], l3, k, tilt_max_rad)
    finite = math.isfinite(tilt)
    for x in (forces[0], forces[1], forces[2], tau[0], tau[1], tau[2], s[0], s[1], s[2], fstar[0], fstar[1],
              fstar[2]):
        finite = finite and math.isfinite(x)
    f3 = forces[2]
    rates = (sigmas[0] * r * v[1] * f3 / inertia[1],  # eq (24), λ̂1: sᵀβDR J⁻¹ [0, f3, 0]ᵀ
             sigmas[1] * r * v[2] * f3 / inertia[2])  # eq (24), λ̂2: sᵀβDR J⁻¹ [0, 0, f3]ᵀ
    # projection, eqs (26)–(27): clipping the Euler step is its discrete form
    new_lambda = (max(bounds[0][0], min(bounds[0][1], lambda_hat[0] + dt_s * rates[0])),
                  max(bounds[1][0], min(bounds[1][1], lambda_hat[1] + dt_s * rates[1])))
    integral = (integral_e[0] + e[0] * dt_s, integral_e[1] + e[1] * dt_s, integral_e[2] + e[2] * dt_s)
    return forces, tilt, tau, s, fstar, new_lambda, integral, finite


PAPER_FTC_STEP = DirectCall(paper_ftc_step)


class WlsFtc:
    """The physical FTC: the same attitude law, thrust-aware box-constrained allocation (`wls_ftc_step`)."""

    name = "ftc_wls"
    integral_e = FloatState()

    def __init__(self, airframe: Airframe, gains: FtcGains, weights: list[float]):
        self.airframe = airframe
        self.gains = gains
        self.allocator = WlsAllocator(airframe, weights)
        self._args = LiveArgs(self._kernel_args, *self._arg_sources())  # one comparison per step for all
        self.reset()

    def reset(self) -> None:
        self.integral_e = [0.0, 0.0, 0.0]

    def _arg_sources(self) -> tuple:
        """The parameter objects `_kernel_args` reads."""
        return self.airframe, self.gains, self.allocator.weights

    def _kernel_args(self) -> tuple:
        """(J, gains, the allocator's arguments) as `wls_ftc_step` takes them."""
        return float3(self.airframe.inertia_kg_m2), law_gains(self.gains), self.allocator.build_kernel_args()

    def step(self, eta: Vec3, omega: Vec3, sp: AttitudeSetpoint, dt_s: float) -> ControlOutput:
        inertia, gains, alloc = self._args.get()
        return self.take(WLS_FTC_STEP.call(
            float3(eta), float3(omega), sp.eta_rad, sp.eta_dot_rad_s, sp.eta_ddot_rad_s2, sp.thrust_n, self._integral_e,
            float(dt_s), inertia, gains, alloc))

    def answer_args(self, sp: AttitudeSetpoint) -> tuple:
        """`wls_ftc_step`'s arguments but η, ω and dt (`PaperFtc.answer_args`)."""
        return (sp.eta_rad, sp.eta_dot_rad_s, sp.eta_ddot_rad_s2, sp.thrust_n, self._integral_e, *self._args.get())

    def take(self, result: tuple) -> ControlOutput:
        forces, tilt, tau, s, fstar, integral, finite = result
        if not finite:
            return safe_output((0.0, 0.0))
        self.take_state(integral)
        return ControlOutput(forces, tilt, tau, s, (0.0, 0.0), fstar)

    def take_state(self, state: tuple) -> None:
        """∫e as the step kernel returns it (`PaperFtc.take_state`)."""
        self._integral_e = state


@njit(cache=True)
def wls_ftc_step(eta, omega, eta_d, eta_dot_d, eta_ddot_d, thrust_n, integral_e, dt_s, inertia, gains, alloc):
    """One physical-FTC step in one call: `law`, `wls_allocate`, the finite guard and ∫e dt of eq (16).
    Returns (f, α, τ_d, s, f*, the new ∫e, finite)."""
    c1, c2, beta, r, b0, b1, b2, eps, boundary_layer, fstar_max = gains
    b, b_inv, f_max, tan_max, sqrt_w = alloc
    tau, s, _, fstar, e = law(eta, omega, eta_d, eta_dot_d, eta_ddot_d, integral_e, inertia, c1, c2, beta, r, b0,
                              b1, b2, eps, boundary_layer, fstar_max)
    f1, f2, f3, alpha = wls_allocate(b, b_inv, tau[0], tau[1], tau[2], thrust_n, f_max, tan_max, sqrt_w)
    finite = True
    for x in (f1, f2, f3, alpha, tau[0], tau[1], tau[2], s[0], s[1], s[2], fstar[0], fstar[1], fstar[2]):
        finite = finite and math.isfinite(x)
    integral = (integral_e[0] + e[0] * dt_s, integral_e[1] + e[1] * dt_s, integral_e[2] + e[2] * dt_s)
    return (f1, f2, f3), alpha, tau, s, fstar, integral, finite


WLS_FTC_STEP = DirectCall(wls_ftc_step)
