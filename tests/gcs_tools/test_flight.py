"""Flight runs: the report's flight metrics on synthetic paths, the mission upload protocol against a
scripted vehicle, and one short mission flown in-process by the whole autopilot."""
import json
import math
from types import SimpleNamespace

import numpy as np
import pytest

from autopilot.mavio import mav
from gcs_tools.connection import GcsError
from gcs_tools.flight import upload_mission
from gcs_tools.report import FlightTrace, cruise_window, distance_to_polyline, flight_metrics, plan_from_items, tilt_deg
from gcs_tools.scenario import run_scenario
from sim.scenario import scenario_from_dict

SQUARE = {"name": "sq", "plant": "free", "airframe": "tri1", "controllers": ["ftc_wls"],
          "flight": {"takeoff_alt_m": 10.0, "cruise_speed_m_s": 3.0, "land": True},
          "mission": [{"kind": "waypoint", "north_m": n, "east_m": e} for n, e in ((20, 0), (20, 20), (0, 20), (0, 0))]}


def square_plan():
    sc = scenario_from_dict(SQUARE)
    return plan_from_items(sc.mission_items(), sc.world_config().home)


def test_distance_to_polyline_beside_beyond_and_interpolated_height():
    line = np.array([[0.0, 0.0, -10.0], [20.0, 0.0, -10.0], [20.0, 20.0, -14.0]])
    dist, down = distance_to_polyline(np.array([[5.0, 0.5], [-3.0, 4.0], [21.0, 10.0], [20.0, 0.0]]), line)
    assert dist == pytest.approx([0.5, 5.0, 1.0, 0.0])
    assert down == pytest.approx([-10.0, -10.0, -12.0, -10.0])


def test_the_square_plan_is_its_polyline_with_the_land_point_at_the_start():
    plan = square_plan()
    assert plan.path_ned_m == pytest.approx(np.array([[0, 0, -10], [20, 0, -10], [20, 20, -10], [0, 20, -10],
                                                      [0, 0, -10]]), abs=0.01)
    assert plan.land_ne_m == pytest.approx((0.0, 0.0), abs=0.01)
    assert (plan.takeoff_seq, plan.land_seq, plan.last_seq) == (0, 6, 6)


def synthetic_square(offset_m=0.5, dz_m=0.2):
    """The square flown `offset_m` outside its first leg and `dz_m` low, with a wild climb before
    cruise (which must not count), landing 0.3 m off."""
    t = np.arange(0.0, 60.0, 0.01)
    pos = np.zeros((len(t), 3))
    climb = t < 10
    pos[climb] = np.c_[np.full(climb.sum(), 3.0), np.zeros(climb.sum()), -t[climb]]  # 3 m off the plan
    leg = (t >= 10) & (t < 30)
    pos[leg] = np.c_[(t[leg] - 10), np.full(leg.sum(), -offset_m), np.full(leg.sum(), -10.0 + dz_m)]
    rest = t >= 30
    pos[rest] = [0.3, 0.0, 0.0]
    quats = np.tile([1.0, 0.0, 0.0, 0.0], (len(t), 1))
    quats[100] = [math.cos(math.radians(10)), math.sin(math.radians(10)), 0.0, 0.0]  # 20° roll once
    reached = [(10.0, 0), (10.0, 1), (29.5, 2), (29.5, 3), (29.5, 4), (29.5, 5), (50.0, 6)]
    return FlightTrace(t, pos, tilt_deg(quats), reached, [0.4, 0.1], True)


def test_flight_metrics_count_cruise_only():
    m = flight_metrics(synthetic_square(), square_plan())
    # cruise starts once the vehicle is 1 m from the takeoff point: |(t − 10, 0.5)| = 1 at t = 10 + √0.75
    assert m["completed"] and m["cruise_window_s"] == pytest.approx([10.0 + math.sqrt(0.75), 29.5], abs=0.011)
    assert m["cross_track_max_m"] == pytest.approx(0.5, abs=0.01)
    assert m["cross_track_rms_m"] == pytest.approx(0.5, abs=0.01)
    assert m["altitude_error_max_m"] == pytest.approx(0.2, abs=0.01)
    assert m["landing_error_m"] == pytest.approx(0.3, abs=0.01)
    assert (m["touchdown_speed_m_s"], m["touchdowns"]) == (0.4, 2)
    assert m["max_tilt_deg"] == pytest.approx(20.0, abs=1e-6)


def test_hold_error_is_the_distance_from_the_hold_point_over_the_hold_after_its_settling():
    """A 30 s hold at (0, 0) flown 0.4 m off, with a 3 m arrival swing in its first second (settling,
    not counted); the square (no hold) has no hold numbers."""
    sc = scenario_from_dict({**SQUARE, "mission": [{"kind": "waypoint", "north_m": 0, "east_m": 0, "hold_s": 30.0}]})
    plan = plan_from_items(sc.mission_items(), sc.world_config().home)
    assert [(seq, hold_s) for seq, _, hold_s in plan.holds] == [(2, 30.0)]
    t = np.arange(0.0, 60.0, 0.01)
    pos = np.zeros((len(t), 3))
    pos[:, 2] = -10.0
    pos[(t >= 10) & (t < 40), 1] = 0.4
    pos[(t >= 10) & (t < 11), 1] = 3.0
    trace = FlightTrace(t, pos, np.zeros(len(t)), [(5.0, 0), (40.0, 2)], [], True)
    m = flight_metrics(trace, plan)
    assert m["hold_error_max_m"] == pytest.approx(0.4) and m["hold_error_rms_m"] == pytest.approx(0.4, abs=0.01)
    assert flight_metrics(synthetic_square(), square_plan())["hold_error_max_m"] is None


def test_the_estimate_splits_the_true_cross_track_into_control_and_navigation_error():
    """The autopilot believed itself 0.2 m further out than it was (a GPS error): its own cross-track
    is 0.7 m, the navigation error 0.2 m, and it believed it landed 0.2 m east of where it did."""
    trace = synthetic_square()
    est = trace.position_ned_m.copy()
    est[:, 1] -= 0.2
    trace.estimate = (trace.t_s, est)
    m = flight_metrics(trace, square_plan())
    assert m["cross_track_max_m"] == pytest.approx(0.5, abs=0.01)
    assert m["cross_track_estimate_rms_m"] == pytest.approx(0.7, abs=0.01)
    assert m["navigation_error_rms_m"] == pytest.approx(0.2, abs=1e-6)
    assert m["navigation_error_max_m"] == pytest.approx(0.2, abs=1e-6)
    assert m["altitude_error_estimate_max_m"] == pytest.approx(0.2, abs=0.01)
    assert m["landing_error_estimate_m"] == pytest.approx(math.hypot(0.3, 0.2), abs=0.01)
    assert flight_metrics(synthetic_square(), square_plan())["navigation_error_rms_m"] is None  # no estimate


def test_a_mission_that_never_reached_cruise_has_no_cruise_numbers():
    trace = synthetic_square()
    trace.items_reached, trace.completed = [], False
    m = flight_metrics(trace, square_plan())
    assert not m["completed"] and m["cruise_window_s"] is None
    assert m["cross_track_max_m"] is None and m["altitude_error_max_m"] is None
    assert cruise_window(square_plan(), [(10.0, 0)]) is None  # took off, never started to land


class ScriptedVehicle:
    """Answers MISSION_COUNT with MISSION_REQUEST_INT for each item, then MISSION_ACK (`result`)."""

    def __init__(self, result=mav.MAV_MISSION_ACCEPTED, asks=None):
        self.result, self.asks, self.sent, self.inbox = result, asks, [], []
        self.target_system, self.target_component, self.statustexts = 1, 1, []
        self.mav = SimpleNamespace(mission_count_send=self._count, mission_item_int_send=self._item)

    def _msg(self, kind, **fields):
        return SimpleNamespace(get_type=lambda: kind, mission_type=0, **fields)

    def _count(self, sys, comp, count, mission_type):
        self.count = count
        self.inbox.append(self._msg("MISSION_REQUEST_INT", seq=0))

    def _item(self, sys, comp, seq, *fields):
        self.sent.append(seq)
        nxt = seq + 1 if self.asks is None else self.asks
        if self.asks is not None or nxt < self.count:
            self.inbox.append(self._msg("MISSION_REQUEST_INT", seq=nxt))
        else:
            if self.result != mav.MAV_MISSION_ACCEPTED:
                self.statustexts.append("mission item 2 (NAV_WAYPOINT): outside the geofence")
            self.inbox.append(self._msg("MISSION_ACK", type=self.result))

    def wait(self, predicate, timeout_s):
        while self.inbox:
            msg = self.inbox.pop(0)
            if predicate(msg):
                return msg
        return None


def test_mission_upload_answers_every_request_and_reports_a_refusal_with_the_vehicles_reason():
    items = scenario_from_dict(SQUARE).mission_items()
    vehicle = ScriptedVehicle()
    upload_mission(vehicle, items)
    assert vehicle.count == len(items) and vehicle.sent == list(range(len(items)))
    with pytest.raises(GcsError, match=r"refused: MAV_MISSION_DENIED: mission item 2 \(NAV_WAYPOINT\): outside"):
        upload_mission(ScriptedVehicle(mav.MAV_MISSION_DENIED), items)
    with pytest.raises(GcsError, match=r"asked for item 99 of 7"):
        upload_mission(ScriptedVehicle(asks=99), items)


SHORT = """
name = "short_mission"
airframe = "tri1"
plant = "free"
controllers = ["ftc_wls"]
estimator = "mahony"
duration_s = 40.0
seed = 3

[noise]
gyro_rad_s = 0.005
accel_m_s2 = 0.1
mag_gauss = 0.005
baro_hpa = 0.012
gps_pos_m = 0.3
gps_walk_m_s = 0.05
gps_vel_m_s = 0.05
gps_delay_steps = 50

[flight]
takeoff_alt_m = 5.0
cruise_speed_m_s = 3.0
land = true

[[mission]]
kind = "waypoint"
north_m = 10.0
east_m = 0.0
acceptance_m = 1.0
"""


def test_a_short_mission_flies_in_process_and_reports_its_flight(tmp_path):
    """Take off to 5 m, one 10 m leg at 3 m/s, land there: the default estimator with realistic noise."""
    (tmp_path / "short.toml").write_text(SHORT)
    report = run_scenario(tmp_path / "short.toml", tmp_path / "out", inprocess=True, log=lambda *_: None)
    f = report["runs"]["ftc_wls"]["flight"]
    assert f["completed"], f
    assert f["cross_track_max_m"] <= 1.0  # the goal's bound for mission_square
    assert f["cross_track_estimate_max_m"] <= 0.5  # what the control did: half that, on its own estimate
    assert f["touchdown_speed_m_s"] <= 0.4  # MPC_LAND_CRWL 0.3 m/s below 1 m
    assert f["landing_error_estimate_m"] <= 0.5  # where it believed it landed: the goal's bound
    assert f["landing_error_m"] <= f["landing_error_estimate_m"] + f["navigation_error_max_m"] + 0.2
    assert f["max_tilt_deg"] <= 35.0
    saved = json.loads((tmp_path / "out" / "report.json").read_text())
    assert saved["runs"]["ftc_wls"]["flight"] == f
    assert "## Flight" in (tmp_path / "out" / "report.md").read_text()
    assert (tmp_path / "out" / "path.png").stat().st_size > 0 and (tmp_path / "out" / "altitude.png").is_file()
