"""Campaign files: cases built from the axes, seeded by index, checked like scenario files before anything flies."""
import math
from pathlib import Path

import pytest

from gcs_tools.campaign.plan import CampaignError, apply_case, campaign_from_dict, load_campaign

ROOT = Path(__file__).resolve().parents[3]
BASE = """
name = "t"
seed = 5
scenario = "paper_table1"
controllers = ["ftc", "smc"]
"""


def campaign(text: str, tmp_path: Path):
    import tomllib

    path = tmp_path / "c.toml"
    path.write_text(text)
    return campaign_from_dict(tomllib.loads(text), path)


def test_small_campaign_cases_are_paired_and_reproducible():
    c = load_campaign(ROOT / "scenarios" / "campaign_small.toml")
    again = load_campaign("campaign_small")  # the shipped name resolves too
    assert len(c.cases) == 8 and [x.index for x in c.cases] == list(range(8))
    assert c.digest == again.digest and [x.values for x in c.cases] == [x.values for x in again.cases]
    ideal = [x for x in c.cases if x.group == "ideal"]
    # each draw is flown by both controllers with the same noise seed and mismatch (a paired comparison)
    assert ideal[0].values == ideal[1].values and (ideal[0].controller, ideal[1].controller) == ("ftc", "smc")
    assert ideal[0].values["seed"] != ideal[2].values["seed"]
    assert all(0.8 <= x.values["inertia_scale"] <= 1.2 for x in c.cases)
    sc = c.cases[4].scenario()
    assert sc.plant == "stand" and sc.controllers == ["ftc_relaxed"] and sc.duration_s == 20.0
    assert sc.faults[0].angle_deg == -25.0 and sc.faults[0].t_s == 10.0 and sc.fault_time_s == 10.0
    assert sc.world["inertia_scale"] == [c.cases[4].values["inertia_scale"]] * 3


def test_campaign_seed_changes_the_draws(tmp_path):
    text = BASE + "[random]\nsamples = 3\ninertia_scale = {uniform = [0.8, 1.2]}\n"
    a, b = campaign(text, tmp_path), campaign(text.replace("seed = 5", "seed = 6"), tmp_path)
    assert [x.values["inertia_scale"] for x in a.cases] != [x.values["inertia_scale"] for x in b.cases]
    assert len(a.cases) == 6


def test_grid_ranges_and_fault_kinds(tmp_path):
    c = campaign(BASE + """
[grid]
stuck_angle_deg = {from = -30.0, to = 30.0, step = 15.0}
fault_kind = ["servo_stuck", "servo_drift", "motor_loss", "none"]
""", tmp_path)
    assert len(c.cases) == 5 * 4 * 2
    kinds = {}
    for case in c.cases:
        sc = case.scenario()
        kinds.setdefault(case.values["fault_kind"], sc)
    assert kinds["servo_stuck"].faults[0].kind == "servo_stuck" and not kinds["servo_stuck"].sim_faults
    drift = kinds["servo_drift"]
    assert not drift.faults and drift.sim_faults[0]["kind"] == "servo_drift"
    assert drift.sim_faults[0]["start_s"] == 30.0 and drift.sim_faults[0]["rate_deg_s"] == 0.5
    loss = kinds["motor_loss"]
    assert loss.faults[0].kind == "motor_loss" and loss.faults[0].factor == 0.5 and loss.faults[0].instance == 1
    assert not kinds["none"].faults and kinds["none"].fault_time_s is None


def test_apply_case_wind_mismatch_and_params():
    base = {"plant": "free", "wind": {"mean_ned_m_s": [3.0, 0.0, 0.0], "gust_std_m_s": 1.0}, "params": {"A": 1.0}}
    data = apply_case(base, {"wind_m_s": 5.0, "wind_dir_deg": 90.0, "mass_scale": 1.2, "inertia_scale": 0.8,
                             "params.FTC_SIG1": 0.2}, "free")
    north, east, down = data["wind"]["mean_ned_m_s"]
    assert math.isclose(north, 0.0, abs_tol=1e-9) and math.isclose(east, 5.0) and down == 0.0
    assert data["wind"]["gust_std_m_s"] == 1.0  # kept from the base
    assert data["world"] == {"mass_scale": 1.2, "inertia_scale": [0.8, 0.8, 0.8]}
    assert data["params"] == {"A": 1.0, "FTC_SIG1": 0.2}
    assert base["wind"]["mean_ned_m_s"] == [3.0, 0.0, 0.0]  # the base is not touched
    kept_direction = apply_case(base, {"wind_m_s": 6.0}, "free")["wind"]["mean_ned_m_s"]
    assert kept_direction[:2] == [6.0, 0.0]


@pytest.mark.parametrize("extra, message", [
    ("colour = 1\n", "unknown key 'colour'"),
    ("[grid]\nstuck_angle = [1.0]\n", "unknown axis 'stuck_angle'"),
    ("[grid]\nstuck_angle_deg = [45.0]\n", "case 0 (stuck_angle_deg = 45.0, ftc): |outside the servo range ±30°"),
    ("[grid]\nstuck_angle_deg = [\"a\"]\n", "stuck_angle_deg: expected a finite number"),
    ("[grid]\nwind_m_s = [3.0]\n", "wind_m_s: the ideal plant has no air"),
    ("[grid]\nfault_kind = [\"bird_strike\"]\n", "fault_kind: 'bird_strike' is not one of"),
    ("[grid]\nstuck_angle_deg = {from = 5.0, to = 1.0, step = 1.0}\n", "need from ≤ to"),
    ("[random]\nmass_scale = {gaussian = [1, 0.1]}\n", "mass_scale: expected one of"),
    ("[random]\nseed = {uniform = [1, 5]}\n", "seed: uniform does not draw this axis's type"),
    ("[random]\nsamples = 0\n", "samples: expected a positive integer"),
    ("[grid]\nfault_time_s = [10.0]\n[random]\nfault_time_s = {uniform = [5, 10]}\n", "in both [grid] and [random]"),
    ("[grid]\n\"params.NO_SUCH\" = [1.0]\n", "NO_SUCH"),
    ("[grid]\nfault_time_s = [90.0]\n", "case 0 (fault_time_s = 90.0, ftc): |fault_time_s = 90 s is not inside the run"),
    ("[report]\nheatmap = [\"stuck_angle_deg\", \"wind_m_s\"]\n", "heatmap: 'stuck_angle_deg' is not a numeric axis"),
    ("[success]\nlanding_m = -1\n", "[success] landing_m: must be positive"),
    ("[grid]\n\"params.SIM_WIND_N\" = [1.0]\n", "params.SIM_WIND_N: simulator parameters are not applied"),
    ("[grid]\nstuck_angle_deg = {from = true, to = 2.0, step = 1.0}\n", "from has the wrong type"),
    ("[grid]\nseed = {from = 0, to = 2, step = 0.5}\n", "step has the wrong type"),
    ("[random]\nseed = {integers = [1.5, 3]}\n", "integers needs two integers"),
    ("[grid]\nfault_kind = [\"none\"]\nstuck_angle_deg = [1.0]\n[report]\nheatmap = [\"fault_kind\", "
     "\"stuck_angle_deg\"]\n", "'fault_kind' is not a numeric axis"),
    ("description = 5\n", "description has the wrong type"),
])
def test_bad_campaign_files_name_the_key(tmp_path, extra, message):
    text = extra + BASE if extra.startswith(("colour", "description")) else BASE + extra
    with pytest.raises(CampaignError) as err:
        campaign(text, tmp_path)
    for fragment in message.split("|"):
        assert fragment in str(err.value), str(err.value)


def test_missing_base_scenario_and_both_forms(tmp_path):
    with pytest.raises(CampaignError, match="needs a base scenario"):
        campaign('name = "x"\n[grid]\nstuck_angle_deg = [1.0]\n', tmp_path)
    with pytest.raises(CampaignError, match="no shipped scenario of that name"):
        campaign('scenario = "no_such_scenario"\n', tmp_path)
    with pytest.raises(CampaignError, match="not both"):
        campaign(BASE + '[[groups]]\nscenario = "paper_table1"\n', tmp_path)
    with pytest.raises(CampaignError, match="campaign file not found"):
        load_campaign(tmp_path / "nope.toml")


def test_equivalence_sample_covers_every_controller(tmp_path):
    c = campaign(BASE.replace('["ftc", "smc"]', '["ftc", "smc", "ftc_wls"]') + "equivalence = 0.05\n"
                 "[grid]\nstuck_angle_deg = {from = -10.0, to = 10.0, step = 1.0}\n", tmp_path)
    sample = c.equivalence_sample()
    assert len(c.cases) == 63 and sample == c.equivalence_sample()
    assert {c.cases[i].controller for i in sample} == {"ftc", "smc", "ftc_wls"}
    assert len(sample) >= math.ceil(0.05 * 63)
    assert campaign(BASE + "equivalence = 0.0\n", tmp_path).equivalence_sample() == []


def test_shipped_stuck_servo_campaign_covers_the_issue():
    c = load_campaign("campaign_stuck_servo")
    assert len(c.cases) >= 500
    by = {(x.controller, x.data["plant"]) for x in c.cases}
    assert {("ftc", "ideal"), ("smc", "ideal"), ("ftc_relaxed", "stand"), ("ftc_wls", "stand"),
            ("ftc_relaxed", "free")} <= by
    angles = [x.data["faults"][0]["angle_deg"] for x in c.cases if x.data.get("faults")]
    assert min(angles) == -30.0 and max(angles) == 30.0
    winds = [math.hypot(*x.data["wind"]["mean_ned_m_s"][:2]) for x in c.cases if x.data["plant"] == "free"]
    assert min(winds) < 1.0 and max(winds) > 7.0
    scales = [x.data["world"].get("inertia_scale", [1.0])[0] for x in c.cases]
    assert min(scales) < 0.85 and max(scales) > 1.15


def test_group_name_must_be_text(tmp_path):
    with pytest.raises(CampaignError, match="group 1: name has the wrong type"):
        campaign('[[groups]]\nname = 1\nscenario = "paper_table1"\n', tmp_path)


def test_inputs_show_what_the_case_is_not_what_an_axis_asked(tmp_path):
    from gcs_tools.campaign.results import inputs

    c = campaign(BASE + '[grid]\nfault_kind = ["motor_loss", "none"]\nstuck_angle_deg = [5.0]\n', tmp_path)
    rows = {inputs(x)["fault_kind"]: inputs(x) for x in c.cases}
    assert rows["motor_loss"]["stuck_angle_deg"] is None and rows["motor_loss"]["fault_time_s"] == 30.0
    assert rows["none"]["stuck_angle_deg"] is None and rows["none"]["fault_time_s"] is None
    assert c.drawn_axes == [] and campaign(BASE + "[random]\nmass_scale = {uniform = [1, 2]}\n".replace(
        "mass_scale", "inertia_scale"), tmp_path).drawn_axes == ["inertia_scale"]
