"""Mission items for the flight tests, placed in NED metres about a fixed home."""
import dataclasses
import math

from autopilot.geo import GeoPoint, geodetic_from_ned
from autopilot.flight.mission import MissionItem
from autopilot.mavio import mav

HOME = GeoPoint(47.397742, 8.545594, 488.0)
REL = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT


def at(seq, command, north_m=0.0, east_m=0.0, alt_m=0.0, frame=REL, p1=0.0, p2=0.0, p3=0.0, p4=0.0):
    g = geodetic_from_ned((north_m, east_m, 0.0), HOME)
    x, y = (0, 0) if north_m == east_m == 0.0 else (round(g.lat_deg * 1e7), round(g.lon_deg * 1e7))
    return MissionItem(seq, frame, command, 0, 1, p1, p2, p3, p4, x, y, alt_m)


def wp(seq, north_m, east_m, alt_m, hold_s=0.0, radius_m=0.0, yaw_deg=math.nan):
    return at(seq, mav.MAV_CMD_NAV_WAYPOINT, north_m, east_m, alt_m, p1=hold_s, p2=radius_m, p4=yaw_deg)


def do(seq, command, p1=0.0, p2=0.0):
    return MissionItem(seq, mav.MAV_FRAME_MISSION, command, 0, 1, p1, p2, 0.0, 0.0, 0, 0, 0.0)


def renumber(items):
    return [dataclasses.replace(item, seq=i) for i, item in enumerate(items)]
