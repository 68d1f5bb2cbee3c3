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
