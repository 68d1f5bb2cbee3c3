import dataclasses
import math

import pytest

from autopilot.flight.geofence import MissionStore
from autopilot.flight.mission import MAX_MISSION_ITEMS, MissionItem, item_ned, validate_mission
from autopilot.mavio import mav

from .items import HOME, REL, at, do, renumber, wp

FENCE_CIRCLE_100M = [at(0, mav.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, 0.0, 1e-9, 0.0, p1=100.0)]


def good_mission():
    return renumber([at(0, mav.MAV_CMD_NAV_TAKEOFF, alt_m=10.0), wp(0, 20, 0, 10, hold_s=1.0), wp(0, 20, 20, 10),
                     do(0, mav.MAV_CMD_DO_JUMP, 1, 2), do(0, mav.MAV_CMD_DO_CHANGE_SPEED, 1, 3.0),
                     at(0, mav.MAV_CMD_NAV_LOITER_TIME, 5, 5, 10, p1=2.0), do(0, mav.MAV_CMD_NAV_DELAY, 1.0),
                     do(0, mav.MAV_CMD_NAV_RETURN_TO_LAUNCH), at(0, mav.MAV_CMD_NAV_LAND)])


def test_good_mission_accepted_and_stored():
    store = MissionStore()
    assert store.upload(0, good_mission(), HOME).ok
    assert len(store.items[0]) == 9 and store.version[0] == 1


def test_item_from_msg():
    msg = mav.MAVLink_mission_item_int_message(1, 1, 3, REL, 16, 0, 1, 0.5, 2.0, 0, math.nan, 473977420, 85455940,
                                               10.0, 0)
    item = MissionItem.from_msg(msg)
    assert item.seq == 3 and item.param2 == 2.0 and item.x == 473977420 and item.z == 10.0


def test_item_ned_relative_and_amsl():
    rel = wp(0, 30.0, -10.0, 15.0)
    n, e, d = item_ned(rel, HOME)
    assert n == pytest.approx(30.0, abs=0.02) and e == pytest.approx(-10.0, abs=0.02) and d == pytest.approx(-15.0)
    amsl = dataclasses.replace(rel, frame=mav.MAV_FRAME_GLOBAL_INT, z=HOME.alt_m + 15.0)
    assert item_ned(amsl, HOME)[2] == pytest.approx(-15.0)


def mutate(index, **changes):
    items = good_mission()
    items[index] = dataclasses.replace(items[index], **changes)
    return items


@pytest.mark.parametrize("items,result", [
    (mutate(1, command=mav.MAV_CMD_NAV_SPLINE_WAYPOINT), mav.MAV_MISSION_UNSUPPORTED),
    (mutate(1, param1=math.nan), mav.MAV_MISSION_INVALID_PARAM1),
    (mutate(1, param2=math.nan), mav.MAV_MISSION_INVALID_PARAM2),
    (mutate(1, z=math.nan), mav.MAV_MISSION_INVALID_PARAM7),
    (mutate(1, param1=-1.0), mav.MAV_MISSION_INVALID_PARAM1),
    (mutate(1, x=int(95e7)), mav.MAV_MISSION_INVALID_PARAM5_X),
    (mutate(1, frame=mav.MAV_FRAME_LOCAL_NED), mav.MAV_MISSION_UNSUPPORTED_FRAME),
    (mutate(1, frame=mav.MAV_FRAME_MISSION), mav.MAV_MISSION_UNSUPPORTED_FRAME),
    (mutate(1, x=0, y=0), mav.MAV_MISSION_INVALID_PARAM5_X),
    (mutate(3, param1=42), mav.MAV_MISSION_INVALID_PARAM1),  # DO_JUMP to a missing seq
    (mutate(3, param1=3), mav.MAV_MISSION_INVALID_PARAM1),  # to itself
    (mutate(3, param2=-1), mav.MAV_MISSION_INVALID_PARAM2),
    (mutate(3, param1=math.nan), mav.MAV_MISSION_INVALID_PARAM1),
    (mutate(2, seq=7), mav.MAV_MISSION_INVALID_SEQUENCE),
    (renumber([wp(0, 1, 1, 10)] * (MAX_MISSION_ITEMS + 1)), mav.MAV_MISSION_NO_SPACE),
])
def test_rejected_upload_keeps_the_old_mission(items, result):
    store = MissionStore()
    old = good_mission()[:3]
    assert store.upload(0, old, HOME).ok
    checked = store.upload(0, items, HOME)
    assert checked.result == result and checked.reason
    assert store.items[0] == old and store.version[0] == 1


def test_nan_yaw_is_allowed():
    assert validate_mission([wp(0, 5, 5, 10, yaw_deg=math.nan)]).ok


def test_waypoint_beyond_the_fence_is_denied():
    store = MissionStore()
    assert store.upload(1, FENCE_CIRCLE_100M, HOME).ok
    assert store.upload(0, [wp(0, 50, 0, 10)], HOME).ok
    checked = store.upload(0, [wp(0, 50, 0, 10), wp(1, 150, 0, 10)], HOME)
    assert checked.result == mav.MAV_MISSION_DENIED and checked.seq == 1 and "geofence" in checked.reason
    assert len(store.items[0]) == 1


def test_fence_ceiling_denies_a_high_waypoint():
    store = MissionStore()
    checked = store.upload(0, [wp(0, 10, 0, 60)], HOME, fence_max_alt_m=50.0)
    assert checked.result == mav.MAV_MISSION_DENIED


def test_clear():
    store = MissionStore()
    store.upload(0, good_mission(), HOME)
    assert store.clear(mav.MAV_MISSION_TYPE_ALL).ok and store.items[0] == []
    assert store.clear(7).result == mav.MAV_MISSION_UNSUPPORTED
