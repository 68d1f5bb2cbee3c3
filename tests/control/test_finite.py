"""No NaN or inf ever leaves a controller (DESIGN §3), including the singular corners of f*."""
import math

from hypothesis import given, settings
from hypothesis import strategies as st

from autopilot.control import AttitudeSetpoint, load_profile, make_controller

angle = st.floats(min_value=-math.radians(60), max_value=math.radians(60), allow_nan=False)
rate = st.floats(min_value=-10.0, max_value=10.0, allow_nan=False)
small = st.floats(min_value=-0.5, max_value=0.5, allow_nan=False)
triple = lambda s: st.tuples(s, s, s)  # noqa: E731


def _finite(out):
    return all(math.isfinite(x) for x in (*out.forces_n, out.tilt_cmd_rad, *out.torque_n_m, *out.sliding,
                                            *out.fstar, *out.lambda_hat))


@settings(max_examples=300, deadline=None)
@given(eta=triple(angle), omega=triple(rate), eta_d=triple(angle), integral=triple(small),
       name=st.sampled_from(["ftc", "smc", "ftc_wls", "ftc_relaxed"]), airframe=st.sampled_from(["paper", "tri1"]))
def test_outputs_finite_over_the_envelope(eta, omega, eta_d, integral, name, airframe):
    profile = load_profile(airframe)
    ctl = make_controller(name, profile)
    if hasattr(ctl, "integral_e"):
        ctl.integral_e = list(integral)
    out = ctl.step(eta, omega, AttitudeSetpoint(eta_d, thrust_n=11.8), 0.002)
    assert out.finite and _finite(out)


@settings(max_examples=200, deadline=None)
@given(eta=triple(angle), integral=triple(small), name=st.sampled_from(["ftc", "ftc_wls"]))
def test_x2_exactly_zero(eta, integral, name):
    """ω = 0, η_d = η, η̇_d = 0 gives x2 = 0 exactly: D = 0, v = 0, ‖v‖² = 0 in eq (22)."""
    ctl = make_controller(name, load_profile("paper"))
    ctl.integral_e = list(integral)
    out = ctl.step(eta, (0.0, 0.0, 0.0), AttitudeSetpoint(eta), 0.002)
    assert out.finite and _finite(out)
    assert out.fstar == (0.0, 0.0, 0.0)


@settings(max_examples=200, deadline=None)
@given(eta=triple(angle), omega=triple(rate), name=st.sampled_from(["ftc", "ftc_wls"]))
def test_s_orthogonal_to_columns_of_beta_d_r(eta, omega, name):
    """s = 0 exactly (integral chosen to cancel x1 + βx2^{p/q}) makes v = 0 with D ≠ 0."""
    from autopilot.control.ftc import attitude_law, sgnpow

    profile = load_profile("paper")
    ctl = make_controller(name, profile)
    g = profile.ftc
    terms = attitude_law(eta, omega, AttitudeSetpoint(), (0.0, 0.0, 0.0), profile.airframe, g)
    # choose ∫e so that s_i = 0: c2 ∫e = −(c1 e + β x2^{p/q}) = −s_i(∫e = 0)
    ctl.integral_e = [-terms.sliding[i] / g.c2[i] for i in range(3)]
    out = ctl.step(eta, omega, AttitudeSetpoint(), 0.002)
    assert out.finite and _finite(out)
    assert max(abs(x) for x in out.sliding) < 1e-9
    assert sgnpow(-1.0, 5 / 3) == -1.0


@settings(max_examples=200, deadline=None)
@given(eta=triple(angle), omega=triple(rate), s_roll=small, name=st.sampled_from(["ftc", "ftc_wls"]))
def test_nonzero_s_orthogonal_to_beta_d_r(eta, omega, s_roll, name):
    """x2_φ = 0 exactly zeroes row 1 of βDR; s = (s_φ, 0, 0) ≠ 0 is then orthogonal to every column."""
    from autopilot.control.ftc import attitude_law
    from autopilot.control.model import euler_rate_matrix, matvec

    profile = load_profile("paper")
    g = profile.ftc
    eta_dot = matvec(euler_rate_matrix(eta), omega)
    sp = AttitudeSetpoint(eta, (eta_dot[0], 0.0, 0.0))  # e = 0 and x2_φ = (Rω)_φ − η̇_d,φ = 0
    terms = attitude_law(eta, omega, sp, (0.0, 0.0, 0.0), profile.airframe, g)
    ctl = make_controller(name, profile)
    ctl.integral_e = [s_roll / g.c2[0], -terms.sliding[1] / g.c2[1], -terms.sliding[2] / g.c2[2]]
    out = ctl.step(eta, omega, sp, 0.002)
    assert out.finite and _finite(out)
    assert abs(out.sliding[0] - s_roll) < 1e-12 and max(abs(out.sliding[1]), abs(out.sliding[2])) < 1e-9


def test_nan_input_gives_safe_finite_output():
    ctl = make_controller("ftc", load_profile("paper"))
    out = ctl.step((float("nan"), 0.0, 0.0), (0.0, 0.0, 0.0), AttitudeSetpoint(), 0.002)
    assert not out.finite and _finite(out)
    assert out.forces_n == (0.0, 0.0, 0.0)
    assert all(math.isfinite(x) for x in ctl.integral_e)  # the state was not poisoned
