"""Scenario files: the shipped ones load, bad ones say what is wrong, sweeps expand."""
from pathlib import Path

import pytest

from sim.scenario import ScenarioError, load_scenario, scenario_from_dict

SCENARIOS = sorted(p for p in (Path(__file__).resolve().parents[2] / "scenarios").glob("*.toml")
                   if not p.name.startswith("campaign_"))  # campaign files: tests/gcs_tools/campaign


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
    ({"name": "x", "colour": "red"}, "unknown key 'colour'"),
    ({}, "name"),
])
def test_bad_scenarios_are_refused_with_a_reason(data, match):
    with pytest.raises(ScenarioError, match=match):
        scenario_from_dict(data)


@pytest.mark.parametrize("data,match", [
    # a typo inside a table names the table, the key and what is allowed
    ({"name": "x", "noise": {"gyro_rad": 0.1}}, r"\[noise\]: unknown key 'gyro_rad' \(allowed: .*gyro_rad_s"),
    ({"name": "x", "faults": [{"t_s": 5, "kind": "servo_stuck", "angel_deg": 3}]},
     r"\[\[faults\]\] #1: unknown key 'angel_deg' \(allowed: angle_deg"),
    ({"name": "x", "world": {"inertia": [1, 1, 1]}}, r"\[world\]: unknown key 'inertia' \(allowed: inertia_scale"),
    ({"name": "x", "disturbance": {"sines": [{"amp": [1, 1, 1], "freq_hz": 1}]}}, r"sines\[0\]: unknown key 'amp'"),
    ({"name": "x", "setpoints": [{"t_s": 0, "eta": [0, 0, 0]}]}, r"\[\[setpoints\]\] #1: unknown key 'eta'"),
    ({"name": "x", "sim_faults": [{"kind": "servo_drift", "rate": 1}]}, r"\[\[sim_faults\]\] #1: unknown key 'rate'"),
    # values of the wrong type name the key
    ({"name": "x", "duration_s": "sixty"}, r"duration_s: expected a finite number, got 'sixty'"),
    ({"name": "x", "seed": 1.5}, r"seed: expected an integer"),
    ({"name": "x", "world": {"inertia_scale": [1, 1]}}, r"inertia_scale: expected a list of 3 finite numbers"),
    ({"name": "x", "controllers": ["ftc_nope"]}, r"controller 'ftc_nope' is not one of"),
    ({"name": "x", "airframe": "nope"}, r"airframe: unknown airframe 'nope'"),
    # the same range check the sim applies to a live injection
    ({"name": "x", "faults": [{"t_s": 5, "kind": "servo_stuck", "angle_deg": 999}]},
     r"servo_stuck angle_deg 999° is outside the servo range ±30°"),
    ({"name": "x", "sim_faults": [{"kind": "servo_stuck", "angle_deg": -40}]}, r"outside the servo range"),
    ({"name": "x", "faults": [{"t_s": 5, "kind": "servo_stuck"}], "sweep": {"stuck_angle_deg": [0, 99]}},
     r"\[sweep\] stuck_angle_deg: stuck angle 99°"),
    ({"name": "x", "faults": [{"t_s": 5, "kind": "motor_loss", "instance": 2, "factor": 1.5}]}, r"factor"),
    # times outside the run
    ({"name": "x", "duration_s": 60, "faults": [{"t_s": 70, "kind": "servo_stuck"}]},
     r"t_s = 70 s is after the end of the run \(60 s\)"),
    ({"name": "x", "duration_s": 60, "fault_time_s": 60}, r"fault_time_s = 60 s is not inside the run"),
    # parameters meet the registry's checks before any process starts
    ({"name": "x", "params": {"FTC_P": 4}}, r"\[params\] FTC_P: FTC_P=4 rejected: .*odd"),
    ({"name": "x", "params": {"FTC_NOPE": 1}}, r"\[params\] FTC_NOPE: unknown parameter 'FTC_NOPE' \(known: "),
    ({"name": "x", "params": {"SIM_SRV_STK_DEG": 99}}, r"\[params\] SIM_SRV_STK_DEG: 99 outside -30..30"),
    ({"name": "x", "params": {"FTC_C2_P": "high"}}, r"FTC_C2_P: expected a finite number"),
])
def test_every_table_and_value_is_checked_by_name(data, match):
    with pytest.raises(ScenarioError, match=match):
        scenario_from_dict(data)


def test_pre_fault_window_follows_an_early_fault():
    early = scenario_from_dict({"name": "x", "fault_time_s": 6.0})
    assert early.pre_fault_from_s == 3.0
    assert scenario_from_dict({"name": "x", "fault_time_s": 30.0}).pre_fault_from_s == 10.0
    assert scenario_from_dict({"name": "x", "fault_time_s": 30.0, "settle_s": 2.0}).pre_fault_from_s == 2.0
    with pytest.raises(ScenarioError, match="settle_s"):
        scenario_from_dict({"name": "x", "fault_time_s": 5.0, "settle_s": 6.0})


# --- flight scenarios: [flight], [[mission]] and QGroundControl plan files ---------------------------
FLIGHT = {"name": "f", "plant": "free", "airframe": "tri1", "controllers": ["ftc_wls"],
          "flight": {"takeoff_alt_m": 10.0, "cruise_speed_m_s": 3.0, "land": True}}


def test_inline_mission_becomes_mission_items():
    from autopilot.flight.mission import item_ned
    from autopilot.mavio import mav

    sc = scenario_from_dict({**FLIGHT, "mission": [
        {"kind": "waypoint", "north_m": 20, "east_m": 0, "acceptance_m": 1},
        {"kind": "waypoint", "north_m": 20, "east_m": 20, "alt_m": 12, "hold_s": 2},
        {"kind": "speed", "m_s": 2}]})
    items = sc.mission_items()
    assert [i.command for i in items] == [mav.MAV_CMD_NAV_TAKEOFF, mav.MAV_CMD_DO_CHANGE_SPEED, mav.MAV_CMD_NAV_WAYPOINT,
                                          mav.MAV_CMD_NAV_WAYPOINT, mav.MAV_CMD_DO_CHANGE_SPEED, mav.MAV_CMD_NAV_LAND]
    assert [i.seq for i in items] == list(range(6))
    home = sc.world_config().home
    assert items[0].frame == mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT and items[0].z == 10.0
    assert items[1].param2 == 3.0 and items[4].param2 == 2.0
    assert item_ned(items[2], home) == pytest.approx((20.0, 0.0, -10.0), abs=0.01)  # height of the item before
    assert item_ned(items[3], home) == pytest.approx((20.0, 20.0, -12.0), abs=0.01)
    assert (items[2].param2, items[3].param1) == (1.0, 2.0)
    assert item_ned(items[5], home)[:2] == pytest.approx((20.0, 20.0), abs=0.01)  # lands at the last waypoint


def test_qgc_plan_file_becomes_the_same_items(tmp_path):
    import json

    from autopilot.geo import geodetic_from_ned

    inline = scenario_from_dict({**FLIGHT, "flight": {}, "mission": [
        {"kind": "takeoff", "alt_m": 10}, {"kind": "waypoint", "north_m": 20, "east_m": 5},
        {"kind": "speed", "m_s": 3}, {"kind": "rtl"}]})
    home = inline.world_config().home
    wp = geodetic_from_ned((20.0, 5.0, 0.0), home)
    plan = {"fileType": "Plan", "version": 1, "groundStation": "QGroundControl",
            "mission": {"version": 2, "firmwareType": 12, "vehicleType": 2, "cruiseSpeed": 15, "hoverSpeed": 5,
                        "plannedHomePosition": [home.lat_deg, home.lon_deg, home.alt_m], "items": [
                            {"type": "SimpleItem", "command": 22, "frame": 3, "autoContinue": True, "doJumpId": 1,
                             "params": [0, 0, 0, None, home.lat_deg, home.lon_deg, 10]},
                            {"type": "SimpleItem", "command": 16, "frame": 3, "autoContinue": True, "doJumpId": 2,
                             "params": [0, 0, 0, None, wp.lat_deg, wp.lon_deg, 10]},
                            {"type": "SimpleItem", "command": 178, "frame": 2, "autoContinue": True, "doJumpId": 3,
                             "params": [1, 3, -1, 0, 0, 0, 0]},
                            {"type": "SimpleItem", "command": 20, "frame": 2, "autoContinue": True, "doJumpId": 4,
                             "params": [0, 0, 0, 0, 0, 0, 0]}]},
            "geoFence": {"circles": [], "polygons": [], "version": 2}, "rallyPoints": {"points": [], "version": 2}}
    (tmp_path / "square.plan").write_text(json.dumps(plan))
    toml = tmp_path / "f.toml"
    toml.write_text('name = "f"\nplant = "free"\nairframe = "tri1"\ncontrollers = ["ftc_wls"]\n'
                    'mission_plan = "square.plan"\n')
    from_plan = load_scenario(toml).mission_items()
    expected = inline.mission_items()
    assert [(i.command, i.x, i.y, i.z) for i in from_plan] == [(i.command, i.x, i.y, i.z) for i in expected]
    assert from_plan[2].param2 == 3.0


@pytest.mark.parametrize("data,match", [
    ({**FLIGHT, "mission": [{"kind": "waypoint", "north_m": 1, "east_m": 2, "alt": 5}]},
     r"\[\[mission\]\] #1 \(waypoint\): unknown key 'alt' \(allowed: acceptance_m, alt_m"),
    ({**FLIGHT, "mission": [{"kind": "waypoint", "north_m": 1}]}, r"\[\[mission\]\] #1 \(waypoint\): missing 'east_m'"),
    ({**FLIGHT, "mission": [{"kind": "hover"}]}, r"\[\[mission\]\] #1: kind must be one of takeoff, waypoint"),
    ({**FLIGHT, "mission": [{"kind": "speed", "m_s": -1}]}, r"\[\[mission\]\] #1 \(speed\) m_s: must be positive"),
    ({**FLIGHT, "flight": {}, "mission": [{"kind": "waypoint", "north_m": 1, "east_m": 0}]},
     r"#1 \(waypoint\): missing 'alt_m' \(no takeoff or waypoint before it"),
    ({**FLIGHT, "mission": [{"kind": "waypoint", "north_m": 1, "east_m": 0, "acceptance_m": "big"}]},
     r"acceptance_m: expected a finite number"),
    ({**FLIGHT, "flight": {"land": 1}}, r"\[flight\] land: expected true or false"),
    ({**FLIGHT, "flight": {"cruise_speed_m_s": 0}}, r"\[flight\] cruise_speed_m_s: must be positive"),
    ({**FLIGHT, "plant": "stand"}, r"a mission needs plant = \"free\""),
    ({**FLIGHT, "mission_plan": "nowhere.plan"}, r"mission_plan: file not found"),
])
def test_bad_missions_name_the_item_and_key(data, match):
    with pytest.raises(ScenarioError, match=match):
        scenario_from_dict(data)


@pytest.mark.parametrize("item,match", [
    ({"type": "ComplexItem", "complexItemType": "survey"}, r"item 1: type 'ComplexItem' is not supported"),
    ({"type": "SimpleItem", "command": 16, "frame": 3, "params": [0, 0, 0]}, r"item 1 params: expected 7 numbers"),
    ({"type": "SimpleItem", "command": 16, "frame": 3, "params": [0, 0, 0, None, 48.5, 8.5, 10]},
     r"item 1: \d+\.\d km from the scenario's home"),
    ({"type": "SimpleItem", "command": 31337, "frame": 3, "params": [0, 0, 0, 0, 47.3978, 8.5456, 10]},
     r"the vehicle would refuse this mission: mission item 0 \(command 31337\): unsupported command"),
])
def test_bad_plan_files_name_the_item(tmp_path, item, match):
    import json

    (tmp_path / "bad.plan").write_text(json.dumps({"fileType": "Plan", "mission": {"items": [item]}}))
    toml = tmp_path / "f.toml"
    toml.write_text('name = "f"\nplant = "free"\nairframe = "tri1"\nmission_plan = "bad.plan"\n')
    with pytest.raises(ScenarioError, match=match):
        load_scenario(toml)


def test_flight_parameters_are_known_to_scenarios():
    """[params] meets the same registry the autopilot serves, flight parameters included."""
    sc = scenario_from_dict({"name": "x", "params": {"RTL_RETURN_ALT": 8.0, "MPC_XY_CRUISE": 4.0}})
    assert sc.params["RTL_RETURN_ALT"] == 8.0
    with pytest.raises(ScenarioError, match=r"MPC_XY_CRUISE: 99 outside 0.1..30"):
        scenario_from_dict({"name": "x", "params": {"MPC_XY_CRUISE": 99}})
