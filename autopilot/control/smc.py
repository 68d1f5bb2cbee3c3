"""The sliding-mode baseline of the paper's comparison (§5.3, eqs 47–49)."""
from __future__ import annotations

import math

from .allocation import smc_allocation
from .ftc import PITCH_LIMIT_RAD
from .model import (
    Vec3,
    euler_rate_matrix,
    euler_rate_matrix_dot,
    euler_rate_matrix_inv,
    gyro_coupling,
    matvec,
    wrap_pi,
)
from .output import ControlOutput, all_finite, safe_output
from .profiles import Airframe, SmcGains
from .setpoint import AttitudeSetpoint


class SmcBaseline:
    """s0 = ė + Λe (47); τ = J R⁻¹(−Ṙω − RG + η̈_d − Λė − K1 sgn s0 − K2 s0) (48); allocation (49)."""

    name = "smc"

    def __init__(self, airframe: Airframe, gains: SmcGains):
        self.airframe = airframe
        self.gains = gains

    def reset(self) -> None:
        """Stateless; present so every controller can be reset alike."""

    def step(self, eta: Vec3, omega: Vec3, sp: AttitudeSetpoint, dt_s: float) -> ControlOutput:
        af, g = self.airframe, self.gains
        eta = (eta[0], max(-PITCH_LIMIT_RAD, min(PITCH_LIMIT_RAD, eta[1])), eta[2])
        e = (eta[0] - sp.eta_rad[0], eta[1] - sp.eta_rad[1], wrap_pi(eta[2] - sp.eta_rad[2]))
        R = euler_rate_matrix(eta)
        eta_dot = matvec(R, omega)
        e_dot = tuple(eta_dot[i] - sp.eta_dot_rad_s[i] for i in range(3))
        s0 = tuple(e_dot[i] + g.lam[i] * e[i] for i in range(3))  # eq (47)
        RG = matvec(R, gyro_coupling(omega, af.inertia_kg_m2))
        Rdot_w = matvec(euler_rate_matrix_dot(eta, eta_dot), omega)
        bracket = tuple(
            -Rdot_w[i] - RG[i] + sp.eta_ddot_rad_s2[i] - g.lam[i] * e_dot[i]
            - g.k1[i] * math.copysign(1.0, s0[i]) * (s0[i] != 0.0) - g.k2[i] * s0[i]
            for i in range(3)
        )
        w_dot = matvec(euler_rate_matrix_inv(eta), bracket)
        J = af.inertia_kg_m2
        tau = (J[0] * w_dot[0], J[1] * w_dot[1], J[2] * w_dot[2])  # eq (48)
        forces, tilt = smc_allocation(tau, sp.thrust_n, af)  # eq (49)
        out = ControlOutput(forces, tilt, tau, s0, (0.0, 0.0))
        return out if all_finite(out) else safe_output((0.0, 0.0))
