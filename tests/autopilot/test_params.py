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


def test_the_sims_parameters_reach_a_gcs_as_echoes_and_changes_not_as_repeated_lists():
    """A relayed PARAM_SET's echo goes to the ground stations, accepted or refused, as does a value the sim changed
    itself; the same list again (the autopilot asks until the sim answers, so a sim may send it twice) does not:
    `tri-gcs params set` once read such a repeat, SIM_SPEEDUP 0, as its set's refusal (a CI run)."""
    import socket

    from autopilot.mavio import EndpointSpec, UdpLink, mav
    from autopilot.mavlink.server import GcsLink
    from tests.autopilot.test_answer_kernels import _close, _pair

    sim, ap = _pair("ftc", "mahony", True, "paper", "ideal")
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.setblocking(False)
    g = GcsLink(UdpLink(EndpointSpec("udpout", "127.0.0.1", sock.getsockname()[1]), 1, 1))
    parser = mav.MAVLink(None)

    def sim_says(value: float) -> list[float]:
        ap._on_sim_message(mav.MAVLink_param_value_message(b"SIM_SPEEDUP", value, mav.MAV_PARAM_TYPE_REAL32, 9, 3))
        said = []
        while True:
            try:
                data = sock.recv(65535)
            except BlockingIOError:
                return said
            said += [m.param_value for m in parser.parse_buffer(data) or [] if m.get_type() == "PARAM_VALUE"
                     and m.param_id == "SIM_SPEEDUP"]

    try:
        ap.server.links.append(g)
        assert sim_says(0.0) == []  # the list's first time: known from now on, nothing to tell
        assert sim_says(0.0) == []  # the same list again
        ap.relay_param_set("SIM_SPEEDUP", -1.0, mav.MAV_PARAM_TYPE_REAL32)
        assert sim_says(0.0) == [0.0]  # the sim's answer to the set: refused, the old value, echoed
        ap.relay_param_set("SIM_SPEEDUP", 2.0, mav.MAV_PARAM_TYPE_REAL32)
        assert sim_says(2.0) == [2.0] and ap.params.remote["SIM_SPEEDUP"] == 2.0  # accepted
        assert sim_says(2.0) == []
        assert sim_says(5.0) == [5.0]  # changed by the sim itself
    finally:
        g.link.close()
        sock.close()
        _close(sim, ap)
