"""Geofence (mission type 1) and rally points (mission type 2): stored items -> shapes in local NED you can
query. Semantics as PX4: inside when within at least one inclusion zone (if there is any), outside every
exclusion zone, and below the ceiling."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from ..geo import GeoPoint
from ..mavio import mav
from .mission import (ACCEPTED, POSITION_FRAMES, MissionItem, Validation, _reject, check_coordinates,
                      check_sequence, item_ned, validate_mission)

POLYGON_COMMANDS = (mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION)
CIRCLE_COMMANDS = (mav.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, mav.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION)
INCLUSION_COMMANDS = (mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, mav.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION)


@dataclass(frozen=True)
class Polygon:
    vertices_ne_m: tuple[tuple[float, float], ...]
    inclusion: bool

    def contains_ne(self, north_m: float, east_m: float) -> bool:
        """Even-odd ray casting."""
        inside = False
        vs = self.vertices_ne_m
        for (n1, e1), (n2, e2) in zip(vs, vs[1:] + vs[:1]):
            if (e1 > east_m) != (e2 > east_m):
                n_cross = n1 + (east_m - e1) * (n2 - n1) / (e2 - e1)
                if north_m < n_cross:
                    inside = not inside
        return inside


@dataclass(frozen=True)
class Circle:
    center_ne_m: tuple[float, float]
    radius_m: float
    inclusion: bool

    def contains_ne(self, north_m: float, east_m: float) -> bool:
        return math.hypot(north_m - self.center_ne_m[0], east_m - self.center_ne_m[1]) <= self.radius_m


@dataclass(frozen=True)
class Geofence:
    zones: tuple = ()  # Polygon | Circle
    max_alt_m: float = 0.0  # above home; 0 = no ceiling

    def contains(self, ned_m) -> bool:
        n, e, d = ned_m
        if self.max_alt_m > 0 and -d > self.max_alt_m:
            return False
        if not self.zones:
            return True  # the usual case, asked at 50 Hz
        inclusions = [z for z in self.zones if z.inclusion]
        if inclusions and not any(z.contains_ne(n, e) for z in inclusions):
            return False
        return not any(z.contains_ne(n, e) for z in self.zones if not z.inclusion)

    @property
    def empty(self) -> bool:
        return not self.zones and self.max_alt_m <= 0


def validate_fence(items: list[MissionItem]) -> Validation:
    """Polygon vertices come in runs of param1 (vertex count, >= 3) items of one command; circles have radius p1."""
    checked = check_sequence(items)
    if not checked.ok:
        return checked
    index = 0
    while index < len(items):
        item = items[index]
        if item.command not in POLYGON_COMMANDS + CIRCLE_COMMANDS:
            return _reject(mav.MAV_MISSION_UNSUPPORTED, item, "not a fence item")
        if item.frame not in POSITION_FRAMES:
            return _reject(mav.MAV_MISSION_UNSUPPORTED_FRAME, item, f"unsupported frame {item.frame}")
        if not math.isfinite(item.param1):
            return _reject(mav.MAV_MISSION_INVALID_PARAM1, item, "param1 is not a number")
        if item.command in CIRCLE_COMMANDS:
            if item.param1 <= 0:
                return _reject(mav.MAV_MISSION_INVALID_PARAM1, item, "circle radius must be > 0")
            run = [item]
        else:
            count = int(item.param1)
            run = items[index:index + count]
            if count < 3 or count != item.param1 or len(run) < count or any(
                    v.command != item.command or v.param1 != item.param1 for v in run):
                return _reject(mav.MAV_MISSION_INVALID_PARAM1, item, "polygon needs >= 3 vertices, all with that count")
        for vertex in run:
            checked = check_coordinates(vertex)
            if not checked.ok:
                return checked
        index += len(run)
    return ACCEPTED


def fence_from_items(items: list[MissionItem], home: GeoPoint, max_alt_m: float = 0.0) -> Geofence:
    """Items that passed validate_fence -> shapes in NED about home."""
    zones, index = [], 0
    while index < len(items):
        item = items[index]
        inclusion = item.command in INCLUSION_COMMANDS
        if item.command in CIRCLE_COMMANDS:
            n, e, _ = item_ned(item, home)
            zones.append(Circle((n, e), item.param1, inclusion))
            index += 1
        else:
            run = items[index:index + int(item.param1)]
            zones.append(Polygon(tuple(item_ned(v, home)[:2] for v in run), inclusion))
            index += len(run)
    return Geofence(tuple(zones), max_alt_m)


def validate_rally(items: list[MissionItem]) -> Validation:
    checked = check_sequence(items)
    if not checked.ok:
        return checked
    for item in items:
        if item.command != mav.MAV_CMD_NAV_RALLY_POINT:
            return _reject(mav.MAV_MISSION_UNSUPPORTED, item, "not a rally point")
        if item.frame not in POSITION_FRAMES:
            return _reject(mav.MAV_MISSION_UNSUPPORTED_FRAME, item, f"unsupported frame {item.frame}")
        checked = check_coordinates(item)
        if not checked.ok:
            return checked
    return ACCEPTED


def rally_points_ned(items: list[MissionItem], home: GeoPoint) -> list[tuple[float, float, float]]:
    return [item_ned(item, home) for item in items]


def nearest_return_point(position_ned_m, rally_ned_m: list) -> tuple[float, float, float]:
    """Home (the NED origin) or the horizontally nearest rally point, whichever is closer (PX4 RTL_TYPE 0)."""
    candidates = [(0.0, 0.0, 0.0), *rally_ned_m]
    return min(candidates, key=lambda p: math.hypot(p[0] - position_ned_m[0], p[1] - position_ned_m[1]))


@dataclass
class MissionStore:
    """The three stored lists (mission, fence, rally). `upload` stores only what validates; `version` counts
    accepted changes per type so the commander notices a new mission without a callback."""

    items: dict[int, list[MissionItem]] = field(default_factory=lambda: {0: [], 1: [], 2: []})
    version: dict[int, int] = field(default_factory=lambda: {0: 0, 1: 0, 2: 0})

    def fence(self, home: GeoPoint | None, max_alt_m: float = 0.0) -> Geofence:
        if home is None:
            return Geofence(max_alt_m=max_alt_m)
        return fence_from_items(self.items[mav.MAV_MISSION_TYPE_FENCE], home, max_alt_m)

    def rally_ned(self, home: GeoPoint | None) -> list:
        return [] if home is None else rally_points_ned(self.items[mav.MAV_MISSION_TYPE_RALLY], home)

    def validate(self, mission_type: int, items: list[MissionItem], home: GeoPoint | None = None,
                 fence_max_alt_m: float = 0.0) -> Validation:
        if mission_type == mav.MAV_MISSION_TYPE_MISSION:
            return validate_mission(items, self.fence(home, fence_max_alt_m), home)
        if mission_type == mav.MAV_MISSION_TYPE_FENCE:
            return validate_fence(items)
        if mission_type == mav.MAV_MISSION_TYPE_RALLY:
            return validate_rally(items)
        return Validation(mav.MAV_MISSION_UNSUPPORTED, f"mission type {mission_type} unsupported")

    def upload(self, mission_type: int, items: list[MissionItem], home: GeoPoint | None = None,
               fence_max_alt_m: float = 0.0) -> Validation:
        checked = self.validate(mission_type, items, home, fence_max_alt_m)
        if checked.ok:
            self.items[mission_type] = list(items)
            self.version[mission_type] += 1
        return checked

    def clear(self, mission_type: int) -> Validation:
        types = list(self.items) if mission_type == mav.MAV_MISSION_TYPE_ALL else [mission_type]
        if any(t not in self.items for t in types):
            return Validation(mav.MAV_MISSION_UNSUPPORTED, f"mission type {mission_type} unsupported")
        for t in types:
            self.items[t] = []
            self.version[t] += 1
        return ACCEPTED
