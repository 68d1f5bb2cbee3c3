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

from .allocation import WlsAllocator
from .model import (
    Vec3,
    euler_rate_matrix,
    euler_rate_matrix_dot,
    euler_rate_matrix_inv,
    fault_lambdas,
    gyro_coupling,
    matvec,
    solve3,
    torque_map_lambda,
    wrap_pi,
)
from .output import ControlOutput, all_finite, safe_output
from .profiles import Airframe, FtcGains
from .setpoint import AttitudeSetpoint

PITCH_LIMIT_RAD = math.radians(85.0)  # R(η) is singular at θ = ±90°; the law clamps θ here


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
    """Eqs (16)–(22) and τ_d = J R⁻¹ u of eq (21), for the current state."""
    eta = (eta[0], max(-PITCH_LIMIT_RAD, min(PITCH_LIMIT_RAD, eta[1])), eta[2])
    c1, c2, beta = g.c1, g.c2, g.beta
    r = g.p / g.q
    e = (eta[0] - sp.eta_rad[0], eta[1] - sp.eta_rad[1], wrap_pi(eta[2] - sp.eta_rad[2]))
    R = euler_rate_matrix(eta)
    eta_dot = matvec(R, omega)  # eq (2)
    x1 = [0.0, 0.0, 0.0]
    x2 = [0.0, 0.0, 0.0]
    xi_dot = [0.0, 0.0, 0.0]
    s = [0.0, 0.0, 0.0]
    d = [0.0, 0.0, 0.0]
    for i in range(3):
        ratio = c2[i] / c1[i]
        x1[i] = c1[i] * e[i] + c2[i] * integral_e[i]  # eq (16)
        xi = sp.eta_dot_rad_s[i] - ratio * e[i]  # eq (18)
        x2[i] = eta_dot[i] - xi  # eq (17)
        xi_dot[i] = sp.eta_ddot_rad_s2[i] - ratio * (eta_dot[i] - sp.eta_dot_rad_s[i])
        s[i] = x1[i] + beta[i] * sgnpow(x2[i], r)  # eq (19)
        d[i] = abs(x2[i]) ** (r - 1.0)  # diag{x2^{p/q-1}} ≥ 0
    # M = β D R; v = Mᵀ s (eq 22). ‖M‖ is the Frobenius norm: an upper bound of the
    # induced norm, so the Lyapunov inequality (39) still holds.
    m = [[beta[i] * d[i] * R[i][j] for j in range(3)] for i in range(3)]
    v = (
        m[0][0] * s[0] + m[1][0] * s[1] + m[2][0] * s[2],
        m[0][1] * s[0] + m[1][1] * s[1] + m[2][1] * s[2],
        m[0][2] * s[0] + m[1][2] * s[1] + m[2][2] * s[2],
    )
    norm_m = math.sqrt(sum(m[i][j] * m[i][j] for i in range(3) for j in range(3)))
    norm_s = math.sqrt(s[0] * s[0] + s[1] * s[1] + s[2] * s[2])
    rho_bar = (
        g.b0
        + g.b1 * math.sqrt(eta[0] ** 2 + eta[1] ** 2 + eta[2] ** 2)
        + g.b2 * (omega[0] ** 2 + omega[1] ** 2 + omega[2] ** 2)
    )  # assumption 1, eq (6)
    norm_v = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    gain = norm_s * norm_m * rho_bar / (norm_v * max(norm_v, g.boundary_layer) + g.eps)  # eq (22)
    fstar = [gain * v[0], gain * v[1], gain * v[2]]
    norm_f = gain * norm_v
    if norm_f > g.fstar_max:
        scale = g.fstar_max / norm_f
        fstar = [fs * scale for fs in fstar]
    G = gyro_coupling(omega, af.inertia_kg_m2)  # eq (8)
    RG = matvec(R, G)
    Rdot_w = matvec(euler_rate_matrix_dot(eta, eta_dot), omega)
    Rf = matvec(R, fstar)
    qp = g.q / g.p
    u = tuple(
        -RG[i] - Rdot_w[i] + xi_dot[i] - c1[i] * qp / beta[i] * sgnpow(x2[i], 2.0 - r) - Rf[i] for i in range(3)
    )  # eq (21), the bracket
    w_dot = matvec(euler_rate_matrix_inv(eta), u)
    J = af.inertia_kg_m2
    tau = (J[0] * w_dot[0], J[1] * w_dot[1], J[2] * w_dot[2])  # τ_d = J R⁻¹ u
    return LawTerms(tau, (s[0], s[1], s[2]), v, (fstar[0], fstar[1], fstar[2]), e)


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

    def __init__(self, airframe: Airframe, gains: FtcGains, initial_tilt_rad: float = 0.0):
        self.airframe = airframe
        self.gains = gains
        self.initial_tilt_rad = initial_tilt_rad
        self._bounds_key = None
        self.reset()

    def reset(self) -> None:
        self.integral_e = [0.0, 0.0, 0.0]
        self.lambda_hat = list(fault_lambdas(self.initial_tilt_rad, self.airframe.l3_m, self.airframe.k_m))

    def tilt_from_lambda(self) -> float:
        af = self.airframe
        l1h, l2h = self.lambda_hat
        alpha = math.atan2(af.k_m * l1h / af.l3_m - l2h, l1h)
        lim = math.radians(af.tilt_max_deg)
        return max(-lim, min(lim, alpha))

    def step(self, eta: Vec3, omega: Vec3, sp: AttitudeSetpoint, dt_s: float) -> ControlOutput:
        af, g = self.airframe, self.gains
        terms = attitude_law(eta, omega, sp, self.integral_e, af, g)
        a_hat = torque_map_lambda(self.lambda_hat[0], self.lambda_hat[1], af.l1_m, af.l2_m, af.k_m)  # eq (23)
        forces = solve3(a_hat, terms.torque_n_m)  # f = Â⁻¹ τ_d, eq (21)
        r = g.p / g.q
        f3 = forces[2]
        J = af.inertia_kg_m2
        rates = (
            g.sigma1 * r * terms.v[1] * f3 / J[1],  # eq (24), λ̂1: sᵀβDR J⁻¹ [0, f3, 0]ᵀ
            g.sigma2 * r * terms.v[2] * f3 / J[2],  # eq (24), λ̂2: sᵀβDR J⁻¹ [0, 0, f3]ᵀ
        )
        out = ControlOutput(forces, self.tilt_from_lambda(), terms.torque_n_m, terms.sliding,
                            (self.lambda_hat[0], self.lambda_hat[1]), terms.fstar)
        if not all_finite(out):
            return safe_output(self.lambda_hat)
        key = (af.l2_m, af.l3_m, af.k_m, g.tilt_lo_deg, g.tilt_hi_deg)
        if key != self._bounds_key:  # recomputed only when a parameter it depends on changed
            self._bounds, self._bounds_key = lambda_bounds(af, g), key
        bounds = self._bounds
        for i in range(2):  # projection, eqs (26)–(27): clipping the Euler step is its discrete form
            lo, hi = bounds[i]
            self.lambda_hat[i] = max(lo, min(hi, self.lambda_hat[i] + dt_s * rates[i]))
        _integrate_error(self.integral_e, terms.error, dt_s)
        return out


class WlsFtc:
    """The physical FTC: the same attitude law, thrust-aware box-constrained allocation."""

    name = "ftc_wls"

    def __init__(self, airframe: Airframe, gains: FtcGains, weights: list[float]):
        self.airframe = airframe
        self.gains = gains
        self.allocator = WlsAllocator(airframe, weights)
        self.reset()

    def reset(self) -> None:
        self.integral_e = [0.0, 0.0, 0.0]

    def step(self, eta: Vec3, omega: Vec3, sp: AttitudeSetpoint, dt_s: float) -> ControlOutput:
        terms = attitude_law(eta, omega, sp, self.integral_e, self.airframe, self.gains)
        forces, tilt = self.allocator.allocate(terms.torque_n_m, sp.thrust_n)
        out = ControlOutput(forces, tilt, terms.torque_n_m, terms.sliding, (0.0, 0.0), terms.fstar)
        if not all_finite(out):
            return safe_output((0.0, 0.0))
        _integrate_error(self.integral_e, terms.error, dt_s)
        return out


def _integrate_error(integral_e: list[float], error: Vec3, dt_s: float) -> None:
    for i in range(3):
        integral_e[i] += error[i] * dt_s  # ∫e dt of eq (16)
