"""The sliding-mode baseline of the paper's comparison (§5.3, eqs 47–49)."""
from __future__ import annotations

import math

from ..jit import njit

from ..kernel_call import DirectCall
from .allocation import smc_allocate
from .compiled import euler_rate_matrix, euler_rate_matrix_dot, euler_rate_matrix_inv, gyro_coupling, matvec, wrap_pi
from .ftc import PITCH_LIMIT_RAD
from .live import LiveArgs
from .model import Vec3, float3
from .output import ControlOutput, safe_output
from .profiles import Airframe, SmcGains
from .setpoint import AttitudeSetpoint


class SmcBaseline:
    """s0 = ė + Λe (47); τ = J R⁻¹(−Ṙω − RG + η̈_d − Λė − K1 sgn s0 − K2 s0) (48); allocation (49)."""

    name = "smc"

    def __init__(self, airframe: Airframe, gains: SmcGains):
        self.airframe = airframe
        self.gains = gains
        self._args = LiveArgs(lambda: (float3(airframe.inertia_kg_m2), (float3(gains.lam), float3(gains.k1), float3(gains.k2)),
                                       (float(airframe.l1_m), float(airframe.l2_m), float(airframe.l3_m),
                                        float(airframe.k_m))), airframe, gains)

    def reset(self) -> None:
        """Stateless; present so every controller can be reset alike."""

    def step(self, eta: Vec3, omega: Vec3, sp: AttitudeSetpoint, dt_s: float) -> ControlOutput:
        inertia, gains, geometry = self._args.get()
        return self.take(SMC_STEP.call(float3(eta), float3(omega), sp.eta_rad, sp.eta_dot_rad_s, sp.eta_ddot_rad_s2,
                                       sp.thrust_n, inertia, gains, geometry))

    def answer_args(self, sp: AttitudeSetpoint) -> tuple:
        """`smc_step`'s arguments but η and ω (`PaperFtc.answer_args`)."""
        return (sp.eta_rad, sp.eta_dot_rad_s, sp.eta_ddot_rad_s2, sp.thrust_n, *self._args.get())

    def take_state(self, state: tuple) -> None:
        """Stateless (`PaperFtc.take_state`)."""

    def take(self, result: tuple) -> ControlOutput:
        forces, tilt, tau, s0, finite = result
        return ControlOutput(forces, tilt, tau, s0, (0.0, 0.0)) if finite else safe_output((0.0, 0.0))


@njit(cache=True)
def _bracket(rdot_w, rg, eta_ddot_d, lam, e_dot, k1, k2, s0):
    """One axis of eq (48)'s bracket, −Ṙω − RG + η̈_d − λ ė − k1 sgn(s0) − k2 s0 (ω̇ is R⁻¹ times it)."""
    sgn = math.copysign(1.0, s0) if s0 != 0.0 else 0.0
    return -rdot_w - rg + eta_ddot_d - lam * e_dot - k1 * sgn - k2 * s0


@njit(cache=True)
def smc_step(eta, omega, eta_d, eta_dot_d, eta_ddot_d, thrust_n, inertia, gains, geometry):
    """Eqs (47)–(49) in one call: returns (f, α, τ, s0, finite)."""
    lam, k1, k2 = gains
    eta = (eta[0], max(-PITCH_LIMIT_RAD, min(PITCH_LIMIT_RAD, eta[1])), eta[2])
    e = (eta[0] - eta_d[0], eta[1] - eta_d[1], wrap_pi(eta[2] - eta_d[2]))
    R = euler_rate_matrix(eta)
    eta_dot = matvec(R, omega)
    e_dot = (eta_dot[0] - eta_dot_d[0], eta_dot[1] - eta_dot_d[1], eta_dot[2] - eta_dot_d[2])
    s0 = (e_dot[0] + lam[0] * e[0], e_dot[1] + lam[1] * e[1], e_dot[2] + lam[2] * e[2])  # eq (47)
    RG = matvec(R, gyro_coupling(omega, inertia))
    Rdot_w = matvec(euler_rate_matrix_dot(eta, eta_dot), omega)
    bracket = (_bracket(Rdot_w[0], RG[0], eta_ddot_d[0], lam[0], e_dot[0], k1[0], k2[0], s0[0]),
               _bracket(Rdot_w[1], RG[1], eta_ddot_d[1], lam[1], e_dot[1], k1[1], k2[1], s0[1]),
               _bracket(Rdot_w[2], RG[2], eta_ddot_d[2], lam[2], e_dot[2], k1[2], k2[2], s0[2]))
    w_dot = matvec(euler_rate_matrix_inv(eta), bracket)
    tau = (inertia[0] * w_dot[0], inertia[1] * w_dot[1], inertia[2] * w_dot[2])  # eq (48)
    f1, f2, f3, alpha = smc_allocate(tau[0], tau[1], tau[2], thrust_n, *geometry)  # eq (49)
    finite = math.isfinite(alpha)
    for x in (f1, f2, f3, tau[0], tau[1], tau[2], s0[0], s0[1], s0[2]):
        finite = finite and math.isfinite(x)
    return (f1, f2, f3), alpha, tau, s0, finite


SMC_STEP = DirectCall(smc_step)
