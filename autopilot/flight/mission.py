"""Mission items as MISSION_ITEM_INT carries them, their validation on upload, and their conversion to
local NED about home (DESIGN §10). An upload is checked whole before anything is stored, so a rejected
one leaves the old mission flying."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

from ..geo import GeoPoint, ned_from_geodetic
from ..mavio import mav

MAX_MISSION_ITEMS = 500  # per mission type; more is refused with MAV_MISSION_NO_SPACE

GLOBAL_FRAMES = (mav.MAV_FRAME_GLOBAL, mav.MAV_FRAME_GLOBAL_INT)  # z AMSL
RELATIVE_FRAMES = (mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)  # z above home
POSITION_FRAMES = GLOBAL_FRAMES + RELATIVE_FRAMES
ANY_FRAME = POSITION_FRAMES + (mav.MAV_FRAME_MISSION,)

# items that fly to the item's coordinate; TAKEOFF and LAND may leave it 0/0 ("here")
POSITION_COMMANDS = (mav.MAV_CMD_NAV_WAYPOINT, mav.MAV_CMD_NAV_LOITER_TIME, mav.MAV_CMD_NAV_LOITER_UNLIM,
                     mav.MAV_CMD_NAV_TAKEOFF, mav.MAV_CMD_NAV_LAND)
HERE_ALLOWED = (mav.MAV_CMD_NAV_TAKEOFF, mav.MAV_CMD_NAV_LAND)
FRAMELESS_COMMANDS = (mav.MAV_CMD_NAV_RETURN_TO_LAUNCH, mav.MAV_CMD_NAV_DELAY, mav.MAV_CMD_DO_CHANGE_SPEED,
                      mav.MAV_CMD_DO_JUMP)
SUPPORTED_COMMANDS = POSITION_COMMANDS + FRAMELESS_COMMANDS
INSTANT_COMMANDS = (mav.MAV_CMD_DO_CHANGE_SPEED, mav.MAV_CMD_DO_JUMP)  # done the moment they are reached

# params (1-based) each command reads as a number; NaN there is refused. Yaw (p4 of NAV items) may be NaN.
NUMERIC_PARAMS = {
    mav.MAV_CMD_NAV_WAYPOINT: (1, 2),
    mav.MAV_CMD_NAV_LOITER_TIME: (1,),
    mav.MAV_CMD_NAV_LOITER_UNLIM: (),
    mav.MAV_CMD_NAV_TAKEOFF: (),
    mav.MAV_CMD_NAV_LAND: (),
    mav.MAV_CMD_NAV_RETURN_TO_LAUNCH: (),
    mav.MAV_CMD_NAV_DELAY: (1,),
    mav.MAV_CMD_DO_CHANGE_SPEED: (2,),
    mav.MAV_CMD_DO_JUMP: (1, 2),
}
INVALID_PARAM = {1: mav.MAV_MISSION_INVALID_PARAM1, 2: mav.MAV_MISSION_INVALID_PARAM2,
                 3: mav.MAV_MISSION_INVALID_PARAM3, 4: mav.MAV_MISSION_INVALID_PARAM4}

COMMAND_NAMES = {mav.MAV_CMD_NAV_WAYPOINT: "NAV_WAYPOINT", mav.MAV_CMD_NAV_LOITER_TIME: "NAV_LOITER_TIME",
                 mav.MAV_CMD_NAV_LOITER_UNLIM: "NAV_LOITER_UNLIM", mav.MAV_CMD_NAV_TAKEOFF: "NAV_TAKEOFF",
                 mav.MAV_CMD_NAV_LAND: "NAV_LAND", mav.MAV_CMD_NAV_RETURN_TO_LAUNCH: "NAV_RETURN_TO_LAUNCH",
                 mav.MAV_CMD_NAV_DELAY: "NAV_DELAY", mav.MAV_CMD_DO_CHANGE_SPEED: "DO_CHANGE_SPEED",
                 mav.MAV_CMD_DO_JUMP: "DO_JUMP"}


@dataclass(frozen=True)
class MissionItem:
    """MISSION_ITEM_INT's fields: x/y are degE7 in global frames, z in metres (AMSL or above home by frame)."""

    seq: int
    frame: int
    command: int
    current: int = 0
    autocontinue: int = 1
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0
    y: int = 0
    z: float = 0.0

    @classmethod
    def from_msg(cls, msg) -> MissionItem:
        """From a MISSION_ITEM_INT (or anything with its field names)."""
        return cls(msg.seq, msg.frame, msg.command, msg.current, msg.autocontinue, msg.param1, msg.param2,
                   msg.param3, msg.param4, int(msg.x), int(msg.y), msg.z)

    def param(self, index: int) -> float:
        return (self.param1, self.param2, self.param3, self.param4)[index - 1]

    @property
    def lat_deg(self) -> float:
        return self.x * 1e-7

    @property
    def lon_deg(self) -> float:
        return self.y * 1e-7

    @property
    def is_here(self) -> bool:
        """TAKEOFF/LAND at 0/0: at the vehicle's current horizontal position."""
        return self.x == 0 and self.y == 0


def item_altitude_amsl_m(item: MissionItem, home: GeoPoint) -> float:
    return item.z + home.alt_m if item.frame in RELATIVE_FRAMES else item.z


def item_ned(item: MissionItem, home: GeoPoint) -> tuple[float, float, float]:
    """The item's coordinate in local NED about home (its z by frame: relative or AMSL)."""
    return ned_from_geodetic(GeoPoint(item.lat_deg, item.lon_deg, item_altitude_amsl_m(item, home)), home)


class Fence(Protocol):
    def contains(self, ned_m) -> bool: ...


@dataclass(frozen=True)
class Validation:
    """The answer to an upload: `result` a MAV_MISSION_RESULT, `reason` for STATUSTEXT, `seq` the culprit."""

    result: int
    reason: str = ""
    seq: int | None = None

    @property
    def ok(self) -> bool:
        return self.result == mav.MAV_MISSION_ACCEPTED


ACCEPTED = Validation(mav.MAV_MISSION_ACCEPTED)


def _reject(result: int, item: MissionItem, why: str) -> Validation:
    name = COMMAND_NAMES.get(item.command, f"command {item.command}")
    return Validation(result, f"mission item {item.seq} ({name}): {why}", item.seq)


def check_sequence(items: list[MissionItem], max_items: int = MAX_MISSION_ITEMS) -> Validation:
    """What every mission type shares: a size limit and seq = index."""
    if len(items) > max_items:
        return Validation(mav.MAV_MISSION_NO_SPACE, f"{len(items)} items, at most {max_items} fit")
    for index, item in enumerate(items):
        if item.seq != index:
            return Validation(mav.MAV_MISSION_INVALID_SEQUENCE, f"item {index} carries seq {item.seq}", index)
    return ACCEPTED


def check_coordinates(item: MissionItem) -> Validation:
    if not math.isfinite(item.z):
        return _reject(mav.MAV_MISSION_INVALID_PARAM7, item, "altitude is not a number")
    if not -90.0 <= item.lat_deg <= 90.0:
        return _reject(mav.MAV_MISSION_INVALID_PARAM5_X, item, f"latitude {item.lat_deg:.7f} out of range")
    if not -180.0 <= item.lon_deg <= 180.0:
        return _reject(mav.MAV_MISSION_INVALID_PARAM6_Y, item, f"longitude {item.lon_deg:.7f} out of range")
    return ACCEPTED


def validate_item(item: MissionItem, count: int) -> Validation:
    if item.command not in SUPPORTED_COMMANDS:
        return _reject(mav.MAV_MISSION_UNSUPPORTED, item, "unsupported command")
    positional = item.command in POSITION_COMMANDS
    if item.frame not in (POSITION_FRAMES if positional else ANY_FRAME):
        return _reject(mav.MAV_MISSION_UNSUPPORTED_FRAME, item, f"unsupported frame {item.frame}")
    for index in NUMERIC_PARAMS[item.command]:
        if not math.isfinite(item.param(index)):
            return _reject(INVALID_PARAM[index], item, f"param{index} is not a number")
    if positional:
        checked = check_coordinates(item)
        if not checked.ok:
            return checked
        if item.is_here and item.command not in HERE_ALLOWED:
            return _reject(mav.MAV_MISSION_INVALID_PARAM5_X, item, "no coordinate (0, 0)")
    if item.command in (mav.MAV_CMD_NAV_WAYPOINT, mav.MAV_CMD_NAV_LOITER_TIME, mav.MAV_CMD_NAV_DELAY):
        if item.param1 < 0:
            return _reject(mav.MAV_MISSION_INVALID_PARAM1, item, "negative time (NAV_DELAY by time of day unsupported)")
    if item.command == mav.MAV_CMD_NAV_WAYPOINT and item.param2 < 0:
        return _reject(mav.MAV_MISSION_INVALID_PARAM2, item, "negative acceptance radius")
    if item.command == mav.MAV_CMD_DO_JUMP:
        target, repeats = item.param1, item.param2
        if target != int(target) or not 0 <= target < count or int(target) == item.seq:
            return _reject(mav.MAV_MISSION_INVALID_PARAM1, item, f"jump target {target:g} is not another item")
        if repeats != int(repeats) or repeats < 0:
            return _reject(mav.MAV_MISSION_INVALID_PARAM2, item, f"repeat count {repeats:g} is not a whole number >= 0")
    return ACCEPTED


def validate_mission(items: list[MissionItem], fence: Fence | None = None, home: GeoPoint | None = None,
                     max_items: int = MAX_MISSION_ITEMS) -> Validation:
    """Check a whole mission (type 0). Fence checks need home (the NED origin); without one they wait
    for the commander's check at mission start."""
    checked = check_sequence(items, max_items)
    if not checked.ok:
        return checked
    for item in items:
        checked = validate_item(item, len(items))
        if not checked.ok:
            return checked
        if fence is not None and home is not None and item.command in POSITION_COMMANDS and not item.is_here:
            if not fence.contains(item_ned(item, home)):
                return _reject(mav.MAV_MISSION_DENIED, item, "outside the geofence")
    return ACCEPTED
