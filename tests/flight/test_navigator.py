import math

import pytest

from autopilot.flight.modes import FlightMode
from autopilot.flight.navigator import Navigator, NavState, TargetKind
from autopilot.flight.params import FlightParams
from autopilot.mavio import mav

from .items import HOME, at, do, renumber, wp

M = FlightMode


class TeleportVehicle:
    """A fake vehicle that is wherever the last target said, one step of dt later."""

    def __init__(self, nav, dt_s=0.5):
        self.nav, self.dt_s = nav, dt_s
        self.t, self.pos, self.landed = 0.0, (0.0, 0.0, 0.0), True
        self.reached, self.currents, self.targets, self.outputs = [], [], [], []

    def step(self, mode):
        out = self.nav.step(mode, NavState(self.t, self.pos, True, self.landed))
        self.outputs.append(out)
        self.reached += out.items_reached
        if out.mission_current_changed:
            self.currents.append(out.mission_current)
        t = out.target
        self.targets.append(t)
        if t is not None and t.kind is TargetKind.LAND:
            self.pos, self.landed = (t.to_ned_m[0], t.to_ned_m[1], 0.0), True
        elif t is not None and t.kind is not TargetKind.IDLE:
            self.pos, self.landed = t.to_ned_m, self.landed and t.to_ned_m[2] > -0.5
        self.t += self.dt_s
        return out

    def run(self, mode, steps):
        for _ in range(steps):
            self.step(mode)


def navigator(items, **params):
    nav = Navigator(FlightParams(**params), HOME)
    nav.set_mission(renumber(items))
    return nav


def test_mission_walk_through_with_jump_holds_and_last_do_item():
    items = [at(0, mav.MAV_CMD_NAV_TAKEOFF, alt_m=10.0), wp(0, 20, 0, 10, hold_s=2.0), wp(0, 20, 20, 10),
             do(0, mav.MAV_CMD_DO_JUMP, 1, 2), wp(0, 0, 20, 10), do(0, mav.MAV_CMD_DO_CHANGE_SPEED, 1, 3.0)]
    vehicle = TeleportVehicle(navigator(items))
    vehicle.run(M.AUTO_MISSION, 60)
    assert vehicle.reached == [0, 1, 2, 1, 2, 1, 2, 3, 4, 5]
    last = vehicle.currents[-1]
    assert last.mission_state == mav.MISSION_STATE_COMPLETE and last.seq == 5 and last.total == 6
    assert sum(o.mission_complete for o in vehicle.outputs) == 1
    assert vehicle.targets[-1].kind is TargetKind.HOLD  # still in the air: hold where it ended
    assert vehicle.nav.cruise_speed_m_s == 3.0


def test_hold_time_is_honoured():
    vehicle = TeleportVehicle(navigator([at(0, mav.MAV_CMD_NAV_TAKEOFF, alt_m=5.0), wp(0, 10, 0, 5, hold_s=3.0),
                                         wp(0, 0, 0, 5)]), dt_s=0.1)
    times = {}
    for _ in range(100):
        out = vehicle.step(M.AUTO_MISSION)
        for seq in out.items_reached:
            times[seq] = vehicle.t
    holds = [t for t in vehicle.targets if t and t.kind is TargetKind.HOLD]
    assert times[1] - times[0] == pytest.approx(3.0 + 0.2, abs=0.11)  # leg step, 3 s hold
    assert holds[0].to_ned_m[0] == pytest.approx(10.0, abs=0.05)


def test_mavsdk_style_mission_takes_off_first_and_ends_with_rtl():
    items = []
    for n, e in ((10, 0), (10, 10), (0, 10)):
        items += [wp(0, n, e, 10, hold_s=0.5, radius_m=1.0), do(0, mav.MAV_CMD_DO_CHANGE_SPEED, 1, 4.0)]
    items.append(do(0, mav.MAV_CMD_NAV_RETURN_TO_LAUNCH))
    vehicle = TeleportVehicle(navigator(items))
    vehicle.run(M.AUTO_MISSION, 60)
    assert vehicle.targets[0].kind is TargetKind.TAKEOFF  # no takeoff item: climb to MIS_TAKEOFF_ALT first
    assert vehicle.reached == list(range(7))
    assert vehicle.landed and vehicle.pos[:2] == pytest.approx((0.0, 0.0), abs=0.05)
    assert vehicle.currents[-1].mission_state == mav.MISSION_STATE_COMPLETE
    legs = [t for t in vehicle.targets if t and t.kind is TargetKind.LEG]
    assert legs[0].acceptance_radius_m == 1.0 and legs[0].yaw_along_track and legs[1].speed_m_s == 4.0


def test_pause_keeps_the_item_and_resume_continues_it():
    vehicle = TeleportVehicle(navigator([wp(0, 0, 0, 10), wp(0, 100, 0, 10), wp(0, 100, 100, 10)]))
    vehicle.run(M.AUTO_MISSION, 3)  # climb, leg to item 0, item 0 reached and leg to item 1 started
    assert vehicle.nav.current_seq == 1
    vehicle.pos = (40.0, 0.0, -10.0)  # midway, as a real vehicle would be
    vehicle.step(M.AUTO_LOITER)
    assert vehicle.targets[-1].kind is TargetKind.HOLD and vehicle.targets[-1].to_ned_m == (40.0, 0.0, -10.0)
    assert vehicle.outputs[-1].mission_current.mission_state == mav.MISSION_STATE_PAUSED
    vehicle.run(M.AUTO_LOITER, 5)
    assert vehicle.nav.current_seq == 1
    out = vehicle.step(M.AUTO_MISSION)
    assert out.target.kind is TargetKind.LEG and out.target.from_ned_m == (40.0, 0.0, -10.0)
    assert out.mission_current.mission_state == mav.MISSION_STATE_ACTIVE and out.mission_current.seq == 1


def test_set_current_and_restart_after_complete():
    vehicle = TeleportVehicle(navigator([wp(0, 0, 0, 10), wp(0, 10, 0, 10), wp(0, 20, 0, 10)]))
    assert not vehicle.nav.set_current(3)
    assert vehicle.nav.set_current(2)
    vehicle.run(M.AUTO_MISSION, 10)
    assert vehicle.reached == [2]
    vehicle.step(M.AUTO_LOITER)
    vehicle.reached = []
    vehicle.run(M.AUTO_MISSION, 10)
    assert vehicle.reached == [0, 1, 2]


def test_rtl_climbs_flies_to_the_nearest_rally_point_descends_and_lands():
    nav = Navigator(FlightParams(rtl_return_alt_m=30.0, rtl_descend_alt_m=10.0), HOME)
    nav.rally_ned_m = [(100.0, 0.0, -5.0)]
    vehicle = TeleportVehicle(nav)
    vehicle.pos, vehicle.landed = (80.0, 0.0, -8.0), False
    outs = [vehicle.step(M.AUTO_RTL) for _ in range(6)]
    kinds = [t.kind for t in vehicle.targets]
    assert kinds[:4] == [TargetKind.LEG, TargetKind.LEG, TargetKind.LEG, TargetKind.LAND]
    assert vehicle.targets[0].to_ned_m == (80.0, 0.0, -30.0)
    assert vehicle.targets[1].to_ned_m == (100.0, 0.0, -30.0)
    assert vehicle.targets[2].to_ned_m == (100.0, 0.0, -15.0)
    assert vehicle.targets[3].speed_m_s == FlightParams().land_speed_m_s and math.isnan(vehicle.targets[3].to_ned_m[2])
    assert any(o.landing_done for o in outs)


def test_rtl_home_when_nearer():
    nav = Navigator(FlightParams(), HOME)
    nav.rally_ned_m = [(500.0, 0.0, 0.0)]
    vehicle = TeleportVehicle(nav)
    vehicle.pos, vehicle.landed = (10.0, 10.0, -40.0), False
    vehicle.run(M.AUTO_RTL, 6)
    assert vehicle.landed and vehicle.pos == (0.0, 0.0, 0.0)
    assert vehicle.targets[0].to_ned_m == (0.0, 0.0, -40.0)  # no climb (never down to RTL_RETURN_ALT): home at once


def test_takeoff_then_done_and_reposition():
    nav = Navigator(FlightParams(), HOME)
    nav.request_takeoff(12.0)
    vehicle = TeleportVehicle(nav)
    out = vehicle.step(M.AUTO_TAKEOFF)
    assert out.target.kind is TargetKind.TAKEOFF and out.target.to_ned_m[2] == -12.0
    assert vehicle.step(M.AUTO_TAKEOFF).takeoff_done
    nav.request_reposition((30.0, math.nan, -20.0), yaw_rad=1.0)
    out = vehicle.step(M.AUTO_LOITER)
    assert out.target.kind is TargetKind.LEG and out.target.to_ned_m == (30.0, 0.0, -20.0)
    assert out.target.yaw_rad == 1.0 and not out.target.yaw_along_track
    vehicle.run(M.AUTO_LOITER, 3)
    assert vehicle.targets[-1].kind is TargetKind.HOLD and vehicle.pos == (30.0, 0.0, -20.0)


def test_delay_and_loiter_time_and_speed_change_mid_leg():
    items = [wp(0, 0, 0, 10), do(0, mav.MAV_CMD_NAV_DELAY, 2.0), at(0, mav.MAV_CMD_NAV_LOITER_TIME, 10, 0, 10, p1=1.0)]
    vehicle = TeleportVehicle(navigator(items), dt_s=0.25)
    vehicle.run(M.AUTO_MISSION, 3)
    assert vehicle.nav.current_seq == 1
    t0 = vehicle.t
    while 1 not in vehicle.reached:
        vehicle.step(M.AUTO_MISSION)
    assert vehicle.t - t0 == pytest.approx(2.25, abs=0.3)
    vehicle.nav.set_speed(2.0)
    assert vehicle.nav._steps[0].target.speed_m_s == 2.0
    vehicle.run(M.AUTO_MISSION, 10)
    assert vehicle.reached == [0, 1, 2]


def test_disarmed_mission_does_not_advance():
    nav = navigator([do(0, mav.MAV_CMD_DO_CHANGE_SPEED, 1, 3.0), wp(0, 10, 0, 10)])
    out = nav.step(M.AUTO_MISSION, NavState(0.0, (0.0, 0.0, 0.0), armed=False, landed=True))
    assert out.target.kind is TargetKind.IDLE and out.items_reached == []
    assert out.mission_current.mission_state == mav.MISSION_STATE_NOT_STARTED
    assert nav.step(M.STABILIZED, NavState(0.0, (0.0, 0.0, 0.0))).target is None
