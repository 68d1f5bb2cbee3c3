"""Scenario files: the shipped ones load, bad ones say what is wrong, sweeps expand."""
from pathlib import Path

import pytest

from sim.scenario import ScenarioError, load_scenario, scenario_from_dict

SCENARIOS = sorted((Path(__file__).resolve().parents[2] / "scenarios").glob("*.toml"))


@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: p.stem)
def test_shipped_scenarios_load(path):
    sc = load_scenario(path)
    assert sc.controllers and sc.duration_s > 0
    assert sc.world_config().plant == sc.plant


def test_paper_scenario_is_the_papers_run():
    sc = load_scenario(SCENARIOS[0].parent / "paper_table1.toml")
    assert (sc.airframe, sc.plant, sc.duration_s, sc.fault_time_s) == ("paper", "ideal", 60.0, 30.0)
    assert [(f.kind, f.t_s, f.angle_deg) for f in sc.faults] == [("servo_stuck", 30.0, -2.5)]
    assert sc.world["inertia_scale"] == [1.1, 1.1, 1.1]


def test_sim_faults_and_sweep_cases():
    sc = scenario_from_dict({
        "name": "x", "faults": [{"t_s": 5.0, "kind": "servo_stuck", "angle_deg": -2.5}],
        "sim_faults": [{"kind": "servo_drift", "start_s": 2.0, "rate_deg_s": 0.5}],
        "sweep": {"stuck_angle_deg": [-5.0, 5.0], "fault_time_s": [3.0, 4.0]}})
    (drift,) = sc.make_sim_faults()
    assert drift.kind == "servo_drift" and drift.rate_deg_s == 0.5
    cases = sc.sweep_cases()
    assert len(cases) == 4
    varied = sc.with_case({"stuck_angle_deg": 5.0, "fault_time_s": 4.0})
    assert (varied.faults[0].angle_deg, varied.faults[0].t_s, varied.fault_time_s) == (5.0, 4.0, 4.0)
    assert sc.faults[0].angle_deg == -2.5  # the original is untouched


@pytest.mark.parametrize("data,match", [
    ({"name": "x", "plant": "moon"}, "plant"),
    ({"name": "x", "estimator": "ekf"}, "estimator"),
    ({"name": "x", "duration_s": -1}, "duration"),
    ({"name": "x", "faults": [{"t_s": 1, "kind": "explode"}]}, "explode"),
    ({"name": "x", "faults": [{"t_s": 1, "kind": "servo_stuck", "wrong": 1}]}, "faults"),
    ({"name": "x", "sim_faults": [{"kind": "motor_loss", "instance": 9}]}, "instance"),
    ({"name": "x", "sweep": {"gain": [1, 2]}}, "sweep"),
    ({"name": "x", "colour": "red"}, "unknown keys"),
    ({}, "name"),
])
def test_bad_scenarios_are_refused_with_a_reason(data, match):
    with pytest.raises(ScenarioError, match=match):
        scenario_from_dict(data)
