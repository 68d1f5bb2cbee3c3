import math

import pytest

from autopilot.control import load_profile
from autopilot.control.profiles import ProfileError


def test_paper_profile_has_the_papers_numbers():
    p = load_profile("paper")
    assert p.airframe.inertia_kg_m2 == [0.01, 0.015, 0.008]
    assert (p.airframe.l1_m, p.airframe.l2_m, p.airframe.l3_m, p.airframe.k_m) == (0.14, 0.08, 0.2, 0.05)
    assert p.ftc.c2 == [9.63, 2.64, 1.22] and (p.ftc.p, p.ftc.q) == (5, 3)
    assert p.smc.lam == [32.0, 25.0, 25.0]
    assert math.degrees(p.airframe.trim_tilt_rad) == pytest.approx(-20.6, abs=0.05)


def test_tri1_trim_angle():
    assert math.degrees(load_profile("tri1").airframe.trim_tilt_rad) == pytest.approx(-6.8, abs=0.05)


def test_bad_profiles_are_refused_with_a_reason(tmp_path):
    text = (load_profile.__globals__["resources"].files("autopilot.airframes") / "paper.toml").read_text()
    bad = tmp_path / "even.toml"
    bad.write_text(text.replace("p = 5", "p = 4"))
    with pytest.raises(ProfileError, match="odd"):
        load_profile(str(bad))
    missing = tmp_path / "missing.toml"
    missing.write_text(text.replace("l1_m = 0.14", ""))
    with pytest.raises(ProfileError, match="l1_m"):
        load_profile(str(missing))
    with pytest.raises(ProfileError, match="unknown airframe"):
        load_profile("nosuch")


def test_each_load_is_a_profile_of_its_own():
    """A file is parsed once per process (campaigns load many profiles); what a parameter writes into one
    profile never reaches the next one loaded."""
    first, second = load_profile("tri1"), load_profile("tri1")
    first.ftc.c1[0] = 99.0
    first.airframe.mass_kg = 9.0
    assert second.ftc.c1[0] != 99.0 and second.airframe.mass_kg != 9.0
    assert load_profile("tri1").ftc.c1 == second.ftc.c1
