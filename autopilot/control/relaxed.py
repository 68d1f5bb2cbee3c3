"""The relaxed-hover FTC: the paper's non-singular terminal sliding-mode law on the reduced attitude — flies
on when the tail servo sticks, with no fault flag (DESIGN §11, docs/physics.md item 10).

With the servo stuck there are three fixed thrust directions for four demands, so yaw must be given
up: the vehicle keeps the direction and size of its thrust and spins about it. This law is written so
that it stays valid at any spin rate:

* **Tilt (two axes), in the body frame.** h = Rᵀ n_d is the desired body z axis (thrust direction)
  seen from the body; its error e = (h_y, −h_x) ≈ (φ − φ_d, θ − θ_d) has the exact kinematics
  ė = h_z ω_xy + ω_z (e₂, −e₁) + (Rᵀ ṅ_d)_e — no Euler angles, no yaw, the spin coupling ω_z in the
  model, and ω × Jω in the torque. On e the paper's law applies unchanged: the integral sliding
  variable x1 = c1 e + c2 ∫e (eq 16), the virtual control ξ and x2 (eqs 17–18), the non-singular
  terminal sliding surface s = x1 + β x2^{p/q} (eq 19), the reaching law of eq (21) and the robust
  term f* (eq 22) — with ë = h_z ω̇_xy + q(h, ω) in place of η̈ = Rω̇ + Ṙω.
* **No adaptive λ̂.** With yaw given up the allocation asks the tail for no yaw torque, so its belief
  of the servo angle stays near the yaw-neutral one and the tail's pitch effectiveness is off by
  ≈ 0.005 N·m, which the sliding law absorbs; the paper's λ̂ gradient (eq 24) applied to it was
  measured to wander with the once-per-turn ripple and flipped the vehicle at touchdown
  (docs/physics.md item 10).
* **Yaw, relaxed passively (Beyer et al. 2022).** Healthy, the yaw axis runs the same NTSM on the
  Euler yaw error and the allocation turns the servo for it. Its weight w falls from 1 to 0 as the
  low-passed yaw rate error |ψ̇ − ψ̇_d| grows from `FTC_RLX_SPIN_LO` (1 rad/s) to `FTC_RLX_SPIN_HI`
  (3 rad/s) — what the sensors show when yaw no longer follows — so a stuck servo ends in a steady
  spin with zero yaw demand; the yaw integrator stops with it, and yaw control returns by itself when
  the spin dies away. Healthy, the same weight caps a large turn's yaw rate near 2 rad/s.
* **Allocation**: (τx, τy, w τz, F) by the box-constrained WLS of `allocation.py` (roll = pitch
  > thrust > yaw), then a lead of the motor lag τ_m × `FTC_RLX_LEAD` (the body-frame torques turn at
  the spin rate; 30 ms of lag is ≈ 40° of phase at 27 rad/s): f_cmd = f + τ_lead ḟ, clipped to [0, f_max].
"""
from __future__ import annotations

import math

from ..jit import njit

from ..kernel_call import DirectCall
from .allocation import wls_allocate
from .compiled import (euler_rate_matrix_inv, euler_to_quat, gyro_coupling, matTvec, matvec, quat_to_rotation,
                       wrap_pi)
from .ftc import WlsFtc, sgnpow
from .model import Vec3, float3
from .output import ControlOutput, safe_output
from .profiles import Airframe, FtcGains, RelaxedGains
from .setpoint import AttitudeSetpoint

SPIN_FILTER_S = 0.2  # low-pass of |ψ̇ − ψ̇_d| for the yaw weight
H_Z_MIN = 0.3  # below this the thrust points more than 73° away from its target: the inversion is clamped
LEAD_FILTER_S = 0.005  # low-pass of the force derivative in the motor-lag lead


class RelaxedFtc(WlsFtc):
    """The physical FTC that flies on after the servo sticks: WlsFtc's gains and allocator, its own law
    (`relaxed_step`); state ∫e, the low-passed yaw rate error that sets the yaw weight, the lead's filter."""

    name = "ftc_relaxed"

    def __init__(self, airframe: Airframe, gains: FtcGains, weights: list[float], relaxed: RelaxedGains):
        self.relaxed = relaxed
        super().__init__(airframe, gains, weights)

    def reset(self) -> None:
        super().reset()
        self.spin_rad_s = 0.0
        self.forces_n = (0.0, 0.0, 0.0)
        self.force_rate = (0.0, 0.0, 0.0)

    def step(self, eta: Vec3, omega: Vec3, sp: AttitudeSetpoint, dt_s: float) -> ControlOutput:
        inertia, gains, alloc, knobs = self._args.get()
        return self.take(RELAXED_STEP.call(
            float3(eta), float3(omega), sp.eta_rad, sp.eta_dot_rad_s, sp.eta_ddot_rad_s2, sp.body_z_ned,
            sp.body_z_rate_ned, sp.thrust_n, self._state(), float(dt_s), inertia, gains, knobs, alloc))

    def _state(self) -> tuple:
        return self._integral_e, float(self.spin_rad_s), self.forces_n, self.force_rate

    def answer_args(self, sp: AttitudeSetpoint) -> tuple:
        """`relaxed_step`'s arguments but η, ω and dt (`PaperFtc.answer_args`)."""
        inertia, gains, alloc, knobs = self._args.get()
        return (sp.eta_rad, sp.eta_dot_rad_s, sp.eta_ddot_rad_s2, sp.body_z_ned, sp.body_z_rate_ned, sp.thrust_n,
                self._state(), inertia, gains, knobs, alloc)

    def take(self, result: tuple) -> ControlOutput:
        forces, tilt, tau, s, fstar, new_state, finite = result
        if not finite:
            return safe_output((0.0, 0.0))
        self.take_state(new_state)
        return ControlOutput(forces, tilt, tau, s, (0.0, 0.0), fstar)

    def take_state(self, state: tuple) -> None:
        """(∫e, the yaw weight's filtered spin, the lead's forces and rates) as `relaxed_step` returns them
        (`PaperFtc.take_state`)."""
        self._integral_e, self.spin_rad_s, self.forces_n, self.force_rate = state

    def _arg_sources(self) -> tuple:
        return (*super()._arg_sources(), self.relaxed)

    def _kernel_args(self) -> tuple:
        """WlsFtc's arguments and the knobs (spin_lo, spin_hi, lead_s) as `relaxed_step` takes them."""
        rx = self.relaxed
        knobs = float(rx.spin_lo_rad_s), float(rx.spin_hi_rad_s), float(rx.lead_scale * self.airframe.motor_tau_s)
        return (*super()._kernel_args(), knobs)


@njit(cache=True)
def yaw_weight(spin_rad_s, spin_lo, spin_hi):
    """1 while yaw follows, 0 once the yaw rate error shows a spin; linear in between."""
    return min(1.0, max(0.0, (spin_hi - spin_rad_s) / (spin_hi - spin_lo)))


@njit(cache=True)
def euler_to_rotation(eta):
    """R(η), body → NED, of ZYX Euler angles (model.py's quaternion route, compiled)."""
    return quat_to_rotation(euler_to_quat(eta))


@njit(cache=True)
def body_z_in_world(eta):
    """Third column of R(η): where the body z axis points, and with it the thrust."""
    r = euler_to_rotation(eta)
    return (r[0][2], r[1][2], r[2][2])


@njit(cache=True)
def body_z_rate(eta, eta_dot):
    """d/dt of `body_z_in_world` along η̇: Ṙe3 = R (ω × e3) with the body rates ω = R(η)⁻¹ η̇ of eq (3)."""
    w = matvec(euler_rate_matrix_inv(eta), eta_dot)
    return matvec(euler_to_rotation(eta), (w[1], -w[0], 0.0))


@njit(cache=True)
def cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@njit(cache=True)
def _tilt_surface(e, e_dot, integral_e, c1, c2, beta, r):
    """One tilt axis' x2, sliding surface s and |x2|^(r−1) (`relaxed_step`)."""
    x1 = c1 * e + c2 * integral_e  # eq (16)
    x2 = e_dot + c2 / c1 * e  # eqs (17)–(18): ξ = ė_d − (c2/c1) e with ė_d in e_dot
    return x2, x1 + beta * sgnpow(x2, r), abs(x2) ** (r - 1.0)  # eq (19)


@njit(cache=True)
def relaxed_step(eta, omega, eta_d, eta_dot_d, eta_ddot_d, n_d, n_dot_d, thrust_n, state, dt_s, inertia, gains,
                 knobs, alloc):
    """One step: reduced-attitude NTSM (tilt), NTSM with passive weight (yaw), WLS, lead.
    Returns (f, α, τ_d, s, f*, the new state, finite)."""
    c1, c2, beta, r, b0, b1, b2, eps, boundary_layer, fstar_max = gains
    integral_e, spin, f_prev, f_rate = state
    spin_lo, spin_hi, lead_s = knobs
    b, b_inv, f_max, tan_max, sqrt_w = alloc
    wx, wy, wz = omega

    # --- tilt: the reduced attitude in the body frame ---------------------------------------------------
    rot = euler_to_rotation(eta)
    if math.isfinite(n_d[0]) and math.isfinite(n_d[1]) and math.isfinite(n_d[2]):
        h = matTvec(rot, n_d)  # desired body z (the position loop's thrust direction), seen from the body
        g = matTvec(rot, n_dot_d)  # its feed-forward motion
    else:  # an attitude set-point: the direction of η_d
        h = matTvec(rot, body_z_in_world(eta_d))
        g = matTvec(rot, body_z_rate(eta_d, eta_dot_d))
    hw = cross(h, omega)
    h_dot = (hw[0] + g[0], hw[1] + g[1], hw[2] + g[2])  # ḣ = h × ω + Rᵀṅ_d
    e = (h[1], -h[0])
    e_dot = (h_dot[1], -h_dot[0])
    hz = max(h[2], H_Z_MIN)
    q3 = cross(h_dot, omega)  # ḧ = ḣ × ω + h × ω̇ − ω × g: the ω̇-free part, q
    wg = cross(omega, g)
    q = (q3[0] - wg[0], q3[1] - wg[1])
    q_e = (q[1], -q[0])  # ë = h_z ω̇_xy + q_e (ω̇_z, unmeasured, multiplies e: left to the robust term)

    # Spinning, the body x and y axes trade places at the spin rate: both tilt axes get the same
    # dynamics, the roll axis' gains (J enters through the inversion below, not the gains).
    ct1, ct2, bt = c1[0], c2[0], beta[0]
    x2_x, s_x, d_x = _tilt_surface(e[0], e_dot[0], integral_e[0], ct1, ct2, bt, r)
    x2_y, s_y, d_y = _tilt_surface(e[1], e_dot[1], integral_e[1], ct1, ct2, bt, r)
    x2, s, d = (x2_x, x2_y), (s_x, s_y), (d_x, d_y)
    v = (bt * d[0] * s[0], bt * d[1] * s[1])  # (sᵀβD)ᵀ: eq (22) with the identity for R
    norm_m = bt * math.sqrt(d[0] ** 2 + d[1] ** 2)
    norm_s = math.sqrt(s[0] * s[0] + s[1] * s[1])
    norm_v = math.sqrt(v[0] * v[0] + v[1] * v[1])
    rho_bar = b0 + b1 * math.sqrt(e[0] * e[0] + e[1] * e[1]) + b2 * (wx * wx + wy * wy)  # eq (6), tilt states
    gain = norm_s * norm_m * rho_bar / (norm_v * max(norm_v, boundary_layer) + eps)  # eq (22)
    if gain * norm_v > fstar_max:
        gain = fstar_max / norm_v
    fstar = (gain * v[0], gain * v[1], 0.0)
    u = (-ct2 / ct1 * e_dot[0] - ct1 / (r * bt) * sgnpow(x2[0], 2.0 - r) - fstar[0],  # eq (21)
         -ct2 / ct1 * e_dot[1] - ct1 / (r * bt) * sgnpow(x2[1], 2.0 - r) - fstar[1])
    gyro = gyro_coupling(omega, inertia)  # −J⁻¹ ω × Jω
    w_dot_x = (u[0] - q_e[0]) / hz
    w_dot_y = (u[1] - q_e[1]) / hz

    # --- yaw: the same law on the Euler yaw error, weighted down as the spin grows ----------------------
    sf, cf = math.sin(eta[0]), math.cos(eta[0])
    ct = max(math.cos(eta[1]), 0.1)
    e_psi = wrap_pi(eta[2] - eta_d[2])
    e_psi_dot = (sf * wy + cf * wz) / ct - eta_dot_d[2]
    x2_psi = e_psi_dot + c2[2] / c1[2] * e_psi
    s_psi = c1[2] * e_psi + c2[2] * integral_e[2] + beta[2] * sgnpow(x2_psi, r)
    u_psi = eta_ddot_d[2] - c2[2] / c1[2] * e_psi_dot - c1[2] / (r * beta[2]) * sgnpow(x2_psi, 2.0 - r)
    spin = spin + min(1.0, dt_s / SPIN_FILTER_S) * (abs(e_psi_dot) - spin)  # the yaw rate error, not x2_ψ:
    # with a large yaw error x2_ψ = ė_ψ + (c2/c1) e_ψ alone would pass spin_hi and freeze a healthy turn
    weight = yaw_weight(spin, spin_lo, spin_hi)

    tau = (inertia[0] * (w_dot_x - gyro[0]), inertia[1] * (w_dot_y - gyro[1]), inertia[2] * (u_psi - gyro[2]))

    # --- allocation, then the lead of the motor lag -----------------------------------------------------
    f1, f2, f3, alpha = wls_allocate(b, b_inv, tau[0], tau[1], weight * tau[2], thrust_n, f_max, tan_max, sqrt_w)
    forces = (f1, f2, f3)
    k = min(1.0, dt_s / LEAD_FILTER_S)
    new_rate = (f_rate[0] + k * ((f1 - f_prev[0]) / dt_s - f_rate[0]),
                f_rate[1] + k * ((f2 - f_prev[1]) / dt_s - f_rate[1]),
                f_rate[2] + k * ((f3 - f_prev[2]) / dt_s - f_rate[2]))
    command = (min(f_max, max(0.0, f1 + lead_s * new_rate[0])), min(f_max, max(0.0, f2 + lead_s * new_rate[1])),
               min(f_max, max(0.0, f3 + lead_s * new_rate[2])))

    integral = (integral_e[0] + e[0] * dt_s, integral_e[1] + e[1] * dt_s, integral_e[2] + weight * e_psi * dt_s)

    finite = math.isfinite(alpha) and math.isfinite(spin)
    for x in (command[0], command[1], command[2], tau[0], tau[1], tau[2], s[0], s[1], s_psi, fstar[0], fstar[1],
              new_rate[0], new_rate[1], new_rate[2], integral[0], integral[1], integral[2]):
        finite = finite and math.isfinite(x)
    return (command, alpha, tau, (s[0], s[1], s_psi), fstar, (integral, spin, forces, new_rate), finite)


RELAXED_STEP = DirectCall(relaxed_step)
