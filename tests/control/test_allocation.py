"""Allocation: eq (49) inverts the full map; the WLS respects limits and priorities."""
import math

import numpy as np
import pytest

from autopilot.control import load_profile
from autopilot.control.allocation import WlsAllocator, smc_allocation
from autopilot.control.model import torque_full, total_thrust, torque_map_simplified


def test_eq49_inverts_the_simplified_map():
    af = load_profile("paper").airframe
    tau, thrust = (0.02, -0.03, 0.01), 11.0
    f, alpha = smc_allocation(tau, thrust, af)
    a = np.array(torque_map_simplified(alpha, af.l1_m, af.l2_m, af.l3_m, af.k_m))
    np.testing.assert_allclose(a @ np.array(f), tau, atol=1e-12)
    assert total_thrust(f, alpha) == pytest.approx(thrust)


def test_wls_meets_feasible_demands_exactly_with_the_full_map():
    af = load_profile("tri1").airframe
    alloc = WlsAllocator(af, [1000.0, 1000.0, 1.0, 10.0])
    tau, thrust = (0.05, -0.1, 0.02), 11.77
    f, alpha = alloc.allocate(tau, thrust)
    np.testing.assert_allclose(torque_full(f, alpha, af.l1_m, af.l2_m, af.l3_m, af.k_m), tau, atol=1e-12)
    assert total_thrust(f, alpha) == pytest.approx(thrust)


def test_wls_gives_up_yaw_first_and_stays_within_limits():
    af = load_profile("tri1").airframe
    alloc = WlsAllocator(af, [1000.0, 1000.0, 1.0, 10.0])
    tau, thrust = (0.05, -0.1, 2.0), 11.77  # 2 N·m of yaw is far beyond what the tail can give
    f, alpha = alloc.allocate(tau, thrust)
    assert all(0.0 <= x <= af.f_max_n + 1e-9 for x in f)
    assert abs(alpha) <= math.radians(af.tilt_max_deg) + 1e-12
    got = torque_full(f, alpha, af.l1_m, af.l2_m, af.l3_m, af.k_m)
    assert got[0] == pytest.approx(tau[0], abs=1e-9) and got[1] == pytest.approx(tau[1], abs=1e-9)
    assert total_thrust(f, alpha) == pytest.approx(thrust, abs=1e-9)
    assert 0.0 < got[2] < tau[2]  # as much yaw as the bounds allow, in the right direction


def test_wls_is_well_conditioned_at_the_trim_angle():
    """Where the paper's Â⁻¹ explodes (α*), the 4×4 virtual-input map is fine."""
    af = load_profile("tri1").airframe
    alloc = WlsAllocator(af, [1000.0, 1000.0, 1.0, 10.0])
    f, alpha = alloc.allocate((0.0, 0.0, 0.0), 11.77)
    assert math.degrees(alpha) == pytest.approx(math.degrees(af.trim_tilt_rad), abs=0.5)
    assert max(f) < af.f_max_n and min(f) > 0


def test_wls_with_infeasible_thrust_uses_weighted_least_squares():
    af = load_profile("tri1").airframe
    alloc = WlsAllocator(af, [1000.0, 1000.0, 1.0, 10.0])
    f, alpha = alloc.allocate((0.0, 0.0, 0.0), 100.0)  # more than 3 f_max
    assert all(0.0 <= x <= af.f_max_n + 1e-9 for x in f)
    assert total_thrust(f, alpha) > 2.5 * af.f_max_n


def _active_set_with_lapack(b, demand, f_max, tan_max, sqrt_w):
    """Step 2 as it was written with LAPACK's solve and lstsq: the oracle for the hand-written QR."""
    from autopilot.control.allocation import _bounds, _worst_violation

    fixed, values = np.zeros(4, dtype=bool), np.zeros(4)
    v = np.linalg.solve(b, demand)
    for _ in range(4):
        index, bound = _worst_violation(v, f_max, tan_max)
        if index < 0:
            break
        fixed[index], values[index] = True, bound
        residual = demand - b @ (values * fixed)
        v = values * fixed
        free = np.where(~fixed)[0]
        if len(free):
            v[free] = np.linalg.lstsq(b[:, free] * sqrt_w[:, None], residual * sqrt_w, rcond=None)[0]
    lo, hi = _bounds(v, f_max, tan_max)
    return np.minimum(np.maximum(v, lo), hi)


def test_wls_active_set_solves_its_least_squares_as_lapack_does():
    """Demands no yaw makes feasible (thrust beyond the motors, torques beyond the arms), random weights:
    the compiled Householder QR gives LAPACK's least-squares inputs to rounding."""
    from autopilot.control.allocation import _active_set, _feasible_yaw, _times, _worst_violation

    af = load_profile("tri1").airframe
    rng = np.random.default_rng(3)
    checked = 0
    for _ in range(400):
        alloc = WlsAllocator(af, list(10.0 ** rng.uniform(-2, 3, 4)))
        b, b_inv, f_max, tan_max, sqrt_w = alloc.kernel_args()
        demand = np.array([*rng.normal(0.0, 0.6, 3), rng.uniform(0.0, 40.0)])
        if (_worst_violation(_times(b_inv, demand), f_max, tan_max)[0] < 0
                or _feasible_yaw(b_inv, demand, f_max, tan_max)[0]):
            continue
        np.testing.assert_allclose(_active_set(b, b_inv, demand.copy(), f_max, tan_max, sqrt_w),
                                   _active_set_with_lapack(b, demand, f_max, tan_max, sqrt_w), rtol=1e-9, atol=1e-9)
        checked += 1
    assert checked > 100
