"""The law against the paper's own closed-loop equations (35), (30)–(39)."""
import math

import numpy as np
import pytest

from autopilot.control import AttitudeSetpoint, PaperFtc, load_profile
from autopilot.control.ftc import attitude_law, lambda_bounds, sgnpow
from autopilot.control.model import (
    euler_rate_matrix,
    euler_rate_matrix_dot,
    fault_lambdas,
    gyro_coupling,
    matvec,
    torque_map_lambda,
)
from sim.world import World, WorldConfig
from sim.disturbances import Disturbance
from sim.faults import Fault, FaultSet


def _s_dot_from_plant(ctl, eta, omega, sp, forces, lam_true, rho):
    """ṡ computed independently: ẋ1 = c1ė + c2e, ẋ2 = Ṙω + Rω̇ − ξ̇ with ω̇ from the plant (15)."""
    af, g = ctl.airframe, ctl.gains
    r = g.p / g.q
    J = af.inertia_kg_m2
    a_true = torque_map_lambda(*lam_true, af.l1_m, af.l2_m, af.k_m)
    tau = matvec(a_true, forces)
    G = gyro_coupling(omega, J)
    w_dot = [G[i] + tau[i] / J[i] + rho[i] for i in range(3)]
    R = euler_rate_matrix(eta)
    eta_dot = matvec(R, omega)
    Rdot = euler_rate_matrix_dot(eta, eta_dot)
    e = [eta[i] - sp.eta_rad[i] for i in range(3)]
    e_dot = [eta_dot[i] - sp.eta_dot_rad_s[i] for i in range(3)]
    out = []
    for i in range(3):
        ratio = g.c2[i] / g.c1[i]
        x2 = eta_dot[i] - (sp.eta_dot_rad_s[i] - ratio * e[i])
        xi_dot = sp.eta_ddot_rad_s2[i] - ratio * e_dot[i]
        x2_dot = sum(Rdot[i][j] * omega[j] + R[i][j] * w_dot[j] for j in range(3)) - xi_dot
        x1_dot = g.c1[i] * e_dot[i] + g.c2[i] * e[i]
        out.append(x1_dot + r * g.beta[i] * abs(x2) ** (r - 1) * x2_dot)
    return np.array(out)


def _s_dot_eq35(ctl, eta, omega, sp, forces, lam_true, rho, fstar):
    """Eq (35): ṡ = (p/q) β D R (−J⁻¹Ãf + ρ − f*)."""
    af, g = ctl.airframe, ctl.gains
    r = g.p / g.q
    J = af.inertia_kg_m2
    R = euler_rate_matrix(eta)
    eta_dot = matvec(R, omega)
    e = [eta[i] - sp.eta_rad[i] for i in range(3)]
    lam_err = (ctl.lambda_hat[0] - lam_true[0], ctl.lambda_hat[1] - lam_true[1])
    a_err_f = (0.0, lam_err[0] * forces[2], lam_err[1] * forces[2])  # Ã f, eq (29)
    inner = [-a_err_f[i] / J[i] + rho[i] - fstar[i] for i in range(3)]
    Rin = matvec(R, inner)
    out = []
    for i in range(3):
        x2 = eta_dot[i] - (sp.eta_dot_rad_s[i] - g.c2[i] / g.c1[i] * e[i])
        out.append(r * g.beta[i] * abs(x2) ** (r - 1) * Rin[i])
    return np.array(out)


@pytest.mark.parametrize("lam_offset", [(0.0, 0.0), (-0.004, 0.012)])
def test_s_dot_matches_eq35(lam_offset):
    profile = load_profile("paper")
    profile.ftc.fstar_max = 1e9  # the identity is about the unclamped law
    ctl = PaperFtc(profile.airframe, profile.ftc)
    rng = np.random.default_rng(3)
    for _ in range(200):
        eta = tuple(rng.uniform(-0.5, 0.5, 3))
        omega = tuple(rng.uniform(-2, 2, 3))
        sp = AttitudeSetpoint(tuple(rng.uniform(-0.2, 0.2, 3)), tuple(rng.uniform(-0.5, 0.5, 3)),
                              tuple(rng.uniform(-1, 1, 3)))
        ctl.integral_e = list(rng.uniform(-0.05, 0.05, 3))
        lam_true = (ctl.lambda_hat[0] - lam_offset[0], ctl.lambda_hat[1] - lam_offset[1])
        rho = tuple(rng.uniform(-0.3, 0.3, 3))
        integral_before = list(ctl.integral_e)
        out = ctl.step(eta, omega, sp, 0.0)  # dt = 0: no state change, the output at this state
        assert ctl.integral_e == integral_before
        direct = _s_dot_from_plant(ctl, eta, omega, sp, out.forces_n, lam_true, rho)
        predicted = _s_dot_eq35(ctl, eta, omega, sp, out.forces_n, lam_true, rho, out.fstar)
        np.testing.assert_allclose(direct, predicted, rtol=0, atol=1e-9 * max(1.0, np.abs(direct).max()))


def test_sliding_surface_eq19():
    profile = load_profile("paper")
    g = profile.ftc
    terms = attitude_law((0.1, -0.2, 0.05), (0.3, -0.1, 0.2), AttitudeSetpoint(), (0.01, 0.0, -0.02),
                         profile.airframe, g)
    R = euler_rate_matrix((0.1, -0.2, 0.05))
    eta_dot = matvec(R, (0.3, -0.1, 0.2))
    e = (0.1, -0.2, 0.05)
    for i, ie in enumerate((0.01, 0.0, -0.02)):
        x1 = g.c1[i] * e[i] + g.c2[i] * ie
        x2 = eta_dot[i] + g.c2[i] / g.c1[i] * e[i]
        assert terms.sliding[i] == pytest.approx(x1 + g.beta[i] * math.copysign(abs(x2) ** (5 / 3), x2), abs=1e-12)


def test_sgnpow_is_sign_preserving_and_real():
    assert sgnpow(-8.0, 1 / 3) == pytest.approx(-2.0)
    assert sgnpow(8.0, 1 / 3) == pytest.approx(2.0)
    assert sgnpow(-0.0, 5 / 3) == 0.0


def _lyapunov(ctl, s, lam_true):
    g = ctl.gains
    l1e = ctl.lambda_hat[0] - lam_true[0]
    l2e = ctl.lambda_hat[1] - lam_true[1]
    return 0.5 * float(np.dot(s, s)) + 0.5 * l1e * l1e / g.sigma1 + 0.5 * l2e * l2e / g.sigma2  # eq (30)


def test_lyapunov_function_does_not_increase_outside_boundary_layer():
    """Along a run with a stuck servo (Ã ≠ 0) and ρ within assumption 1, V (30) decreases
    wherever ‖s‖ is outside the layer where the 500 Hz sampling of the switching f* dominates."""
    profile = load_profile("paper")
    profile.ftc.fstar_max = 1e9
    af = profile.airframe
    alpha_f = math.radians(-2.5)
    lam_true = fault_lambdas(alpha_f, af.l3_m, af.k_m)
    dist = Disturbance(sines=[{"amplitude": [0.2, 0.15, 0.1], "freq_hz": 0.7}])
    world = World(af, WorldConfig(plant="ideal", dt_s=0.0002, substeps=1, initial_eta_deg=(8, -6, 5)),
                  dist, FaultSet([Fault("servo_stuck", 1, 0.0, angle_deg=-2.5)]))
    ctl = PaperFtc(af, profile.ftc)
    values, norms = [], []
    for _ in range(10000):
        out = ctl.step(world.eta(), world.omega(), AttitudeSetpoint(), world.config.dt_s)
        values.append(_lyapunov(ctl, np.array(out.sliding), lam_true))
        norms.append(np.linalg.norm(out.sliding))
        world.step(out.forces_n, out.tilt_cmd_rad)
    values, norms = np.array(values), np.array(norms)
    outside = norms[:-1] > 0.02
    assert outside.sum() > 500, "the run must spend time outside the boundary layer to test anything"
    # Where x2 crosses 0, D = 0 and V̇ = 0 exactly (the paper's non-attracting x2 = 0): there the
    # sampled law leaves a discretisation residue of O(dt²), bounded here relative to V.
    relative_increase = (np.diff(values) / values[:-1])[outside]
    assert relative_increase.max() <= 1e-6, f"V grew by {relative_increase.max():.3e} × V outside the layer"
    assert values[-1] < 0.9 * values[0]


def test_projection_keeps_lambda_in_bounds_and_a_hat_invertible():
    profile = load_profile("paper")
    af, g = profile.airframe, profile.ftc
    g.sigma1, g.sigma2 = 50.0, 50.0  # aggressive adaptation pushes λ̂ against the bounds
    ctl = PaperFtc(af, g)
    (lo1, hi1), (lo2, hi2) = lambda_bounds(af, g)
    rng = np.random.default_rng(11)
    hits = 0
    min_det = np.inf
    for _ in range(20000):
        out = ctl.step(tuple(rng.uniform(-1, 1, 3)), tuple(rng.uniform(-10, 10, 3)), AttitudeSetpoint(), 0.002)
        l1h, l2h = ctl.lambda_hat
        assert lo1 <= l1h <= hi1 and lo2 <= l2h <= hi2
        hits += l1h in (lo1, hi1) or l2h in (lo2, hi2)
        min_det = min(min_det, abs(np.linalg.det(np.array(
            torque_map_lambda(l1h, l2h, af.l1_m, af.l2_m, af.k_m)))))
        assert all(math.isfinite(x) for x in out.forces_n)
    assert hits > 100, "the bounds were never reached: the test did not exercise the projection"
    assert min_det > 0.5 * 2 * af.l1_m * (af.k_m * lo1 - af.l2_m * hi2)


def test_bounds_that_contain_the_trim_angle_are_refused():
    profile = load_profile("tri1")
    profile.ftc.tilt_lo_deg = -10.0  # α* = −6.8° for tri1
    with pytest.raises(ValueError, match="det"):
        lambda_bounds(profile.airframe, profile.ftc)


def test_tilt_command_follows_lambda_hat():
    """DESIGN §4 item 5: the servo is commanded to the angle λ̂ implies."""
    profile = load_profile("paper")
    ctl = PaperFtc(profile.airframe, profile.ftc)
    for deg in (-7.0, -2.5, 0.0, 4.0):
        ctl.lambda_hat = list(fault_lambdas(math.radians(deg), profile.airframe.l3_m, profile.airframe.k_m))
        assert math.degrees(ctl.tilt_from_lambda()) == pytest.approx(deg, abs=1e-9)
