"""The free plant's rotor table against the paper's eq (9) and the closed-form body force."""
import dataclasses
import math

import numpy as np
import pytest

from autopilot.control import load_profile
from autopilot.control.model import torque_full
from autopilot.control.profiles import ProfileError
from sim.dynamics import body_force_n
from sim.rotors import rotor_geometry, rotor_wrench

AIRFRAME_TEXT = {name: (load_profile.__globals__["resources"].files("autopilot.airframes") / f"{name}.toml").read_text()
                 for name in ("paper", "tri1")}


def _random_inputs(n=200, seed=3):
    rng = np.random.default_rng(seed)
    return zip(rng.uniform(-10, 10, (n, 3)).tolist(), rng.uniform(-math.pi, math.pi, n).tolist())


@pytest.mark.parametrize("name", ["paper", "tri1"])
def test_rotor_table_reproduces_eq9_but_its_pitch_reaction_term(name):
    """Σ r × F + reaction torques equals eq (9) term by term, except −k f3 sinα in pitch: the tilted
    rotor's reaction torque −spin k f3 u(α) gives +k f3 sinα. No rigid layout gives eq (9)'s sign
    (τψ = −l3 f3 sinα ties the tilt's lateral force to −y, and that same tilt turns the reaction
    torque nose-up), so the free plant carries this 2 k f3 sinα pitch mismatch against the controller."""
    af = load_profile(name).airframe
    geometry = rotor_geometry(af.rotors)
    for f, alpha in _random_inputs():
        torque, force = rotor_wrench(geometry, f, alpha)
        paper = torque_full(f, alpha, af.l1_m, af.l2_m, af.l3_m, af.k_m)
        expected = (paper[0], paper[1] + 2.0 * af.k_m * f[2] * math.sin(alpha), paper[2])
        np.testing.assert_allclose(torque, expected, rtol=0, atol=1e-12)
        np.testing.assert_allclose(force, body_force_n(f, alpha), rtol=0, atol=1e-12)


def test_a_tilt_towards_plus_y_would_reverse_eq9s_yaw_lever():
    """The other sign of the tilt axis pushes +y for α > 0, and τψ becomes +l3 f3 sinα: the opposite of
    the dominant yaw term the controllers use. That is why body_force_n pushes −y."""
    af = load_profile("tri1").airframe
    flipped = (*af.rotors[:2], dataclasses.replace(af.rotors[2], tilt_axis=(1.0, 0.0, 0.0)))
    f, alpha = (0.0, 0.0, 3.0), math.radians(10.0)
    torque, force = rotor_wrench(rotor_geometry(flipped), f, alpha)
    assert force[1] == pytest.approx(3.0 * math.sin(alpha))
    assert torque[2] == pytest.approx(af.k_m * 3.0 * math.cos(alpha) + af.l3_m * 3.0 * math.sin(alpha))
    assert torque_full(f, alpha, af.l1_m, af.l2_m, af.l3_m, af.k_m)[2] == pytest.approx(
        af.k_m * 3.0 * math.cos(alpha) - af.l3_m * 3.0 * math.sin(alpha))


@pytest.mark.parametrize("old,new,match", [
    ("spin = 1\n", "spin = 2\n", r"#3.spin"),
    ("spin = 1\n", "spin = true\n", r"#3.spin"),
    ("tilt_axis = [-1.0, 0.0, 0.0]", "tilt_axis = [0.0, 0.0, 1.0]", r"#3.tilt_axis: must be perpendicular"),
    ("tilt_axis = [-1.0, 0.0, 0.0]", "tilt_axis = [-2.0, 0.0, 0.0]", r"#3.tilt_axis: expected a unit vector"),
    ("torque_coeff_m = 0.016\ndisk_area_m2 = 0.0507\ntilt", "torque_coeff_m = -0.016\ndisk_area_m2 = 0.0507\ntilt",
     r"#3.torque_coeff_m"),
    ("position_m = [0.2, 0.0, 0.0]", "position_m = [0.2, 0.0]", r"#3.position_m: expected a list of 3"),
    ("position_m = [0.2, 0.0, 0.0]", "", r"#3: missing key 'position_m'"),
    ("position_m = [0.2, 0.0, 0.0]", "positon_m = [0.2, 0.0, 0.0]", r"#3: unknown keys \['positon_m'\]"),
    ("linear_drag_n_s_m = [0.1, 0.1, 0.05]", "linear_drag_n_s_m = [0.1, 0.1, -0.05]", r"\[aero\]"),
    ("efficiency = 0.5", "efficiency = 1.5", r"\[battery\]"),
    ("cells = 3", "cells = 3.0", r"\[battery\]\.cells"),
])
def test_bad_rotor_aero_and_battery_tables_are_refused_naming_the_key(tmp_path, old, new, match):
    text = AIRFRAME_TEXT["tri1"]
    assert old in text
    path = tmp_path / "bad.toml"
    path.write_text(text.replace(old, new, 1))
    with pytest.raises(ProfileError, match=match):
        load_profile(str(path))


def test_a_rotor_table_needs_three_rotors(tmp_path):
    text = AIRFRAME_TEXT["tri1"]
    cut = text.index("[[rotors]]")
    path = tmp_path / "two.toml"
    path.write_text(text[:cut] + text[text.index("[[rotors]]", cut + 1):])
    with pytest.raises(ProfileError, match="expected 3 rotors"):
        load_profile(str(path))
