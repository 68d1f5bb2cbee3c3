import pytest

from autopilot.flight.geofence import (Geofence, MissionStore, Polygon, nearest_return_point, validate_fence,
                                       validate_rally)
from autopilot.mavio import mav

from .items import HOME, at

INCL = mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
EXCL_CIRCLE = mav.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION


def square(first_seq, half_m, command=INCL):
    corners = [(-half_m, -half_m), (-half_m, half_m), (half_m, half_m), (half_m, -half_m)]
    return [at(first_seq + i, command, n, e, p1=4) for i, (n, e) in enumerate(corners)]


def test_polygon_with_circle_exclusion():
    items = square(0, 50.0) + [at(4, EXCL_CIRCLE, 20.0, 20.0, p1=5.0)]
    store = MissionStore()
    assert store.upload(1, items).ok
    fence = store.fence(HOME)
    assert fence.contains((0.0, 0.0, -10.0))
    assert not fence.contains((60.0, 0.0, -10.0))
    assert not fence.contains((20.0, 21.0, -10.0))  # inside the exclusion circle
    assert fence.contains((0.0, 49.0, -10.0))


def test_inside_any_inclusion_zone():
    fence = Geofence((Polygon(((0, 0), (0, 10), (10, 10), (10, 0)), True),
                      Polygon(((100, 100), (100, 110), (110, 110), (110, 100)), True)))
    assert fence.contains((5, 5, 0)) and fence.contains((105, 105, 0)) and not fence.contains((50, 50, 0))


def test_ceiling_and_empty():
    assert Geofence().empty and Geofence().contains((1e6, 1e6, -1e4))
    assert not Geofence(max_alt_m=50.0).contains((0, 0, -51.0))


@pytest.mark.parametrize("items,result", [
    (square(0, 10)[:3], mav.MAV_MISSION_INVALID_PARAM1),  # a 4-vertex polygon with 3 items
    ([at(0, mav.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, 1, 1, p1=0.0)], mav.MAV_MISSION_INVALID_PARAM1),
    ([at(0, mav.MAV_CMD_NAV_WAYPOINT, 1, 1)], mav.MAV_MISSION_UNSUPPORTED),
    ([at(0, mav.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, 1, 1, p1=5.0, frame=mav.MAV_FRAME_MISSION)],
     mav.MAV_MISSION_UNSUPPORTED_FRAME),
])
def test_bad_fences(items, result):
    assert validate_fence(items).result == result


def test_rally_points():
    store = MissionStore()
    assert validate_rally([at(0, mav.MAV_CMD_NAV_WAYPOINT, 1, 1)]).result == mav.MAV_MISSION_UNSUPPORTED
    rally = [at(0, mav.MAV_CMD_NAV_RALLY_POINT, 100, 0, 20), at(1, mav.MAV_CMD_NAV_RALLY_POINT, 0, -80, 5)]
    assert store.upload(2, rally).ok
    rally = store.rally_ned(HOME)
    assert nearest_return_point((90, 10, -30), rally)[0] == pytest.approx(100, abs=0.1)
    assert nearest_return_point((5, 5, -30), rally) == (0.0, 0.0, 0.0)  # home is nearer
    assert nearest_return_point((0, -70, -30), rally)[2] == pytest.approx(-5.0)
