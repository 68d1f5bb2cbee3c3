"""The parameter registry: one source of truth, validated writes, fixed order."""
import math

import pytest

from autopilot.control import load_profile, make_controller
from autopilot.params import ParamError, ParamRegistry, Settings


@pytest.fixture
def registry():
    profile = load_profile("paper")
    return ParamRegistry(profile, Settings(hover_thrust_n=11.77)), profile


def test_a_write_reaches_the_controller_without_a_copy(registry):
    reg, profile = registry
    ctl = make_controller("ftc", profile)
    reg.set("FTC_C2_P", 4.2)
    assert ctl.gains.c2[1] == 4.2 and profile.ftc.c2[1] == 4.2
    reg.set("AF_JX", 0.02)
    assert ctl.airframe.inertia_kg_m2[0] == 0.02


@pytest.mark.parametrize("name,value,match", [
    ("FTC_C2_P", math.nan, "finite"), ("FTC_C2_P", math.inf, "finite"), ("FTC_B0", -1.0, "outside"),
    ("FTC_P", 6.0, "odd"), ("FTC_Q", 5.0, "1 < p/q < 2"), ("CTL_MODE", 0.5, "integer"), ("NOPE", 1.0, "unknown"),
    ("FTC_TILT_LO", -30.0, "det")])
def test_bad_writes_are_refused_and_change_nothing(registry, name, value, match):
    reg, profile = registry
    before = {n: reg.get(n) for n in reg.names()}
    with pytest.raises(ParamError, match=match):
        reg.set(name, value)
    assert {n: reg.get(n) for n in reg.names()} == before


def test_order_and_count_are_fixed(registry):
    reg, _ = registry
    names = reg.names()
    assert len(names) == reg.count() == len(set(names))
    assert all(len(n) <= 16 for n in names)
    reg.set("FTC_SIG1", 0.2)
    assert reg.names() == names and reg.index("FTC_SIG1") == names.index("FTC_SIG1")


def test_guard_blocks_controller_switch_while_armed(registry):
    reg, _ = registry
    armed = {"v": True}
    reg.guards["CTL_MODE"] = lambda v: "disarm first" if armed["v"] else None
    with pytest.raises(ParamError, match="disarm"):
        reg.set("CTL_MODE", 1)
    armed["v"] = False
    assert reg.set("CTL_MODE", 1) == 1
