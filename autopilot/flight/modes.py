"""Flight modes in PX4's encoding (DESIGN §10), because MAVSDK and QGC decode `custom_mode` as PX4
for every autopilot that is not ArduPilot: `custom_mode = main_mode << 16 | sub_mode << 24`.

Also the heartbeat `base_mode` bits, the decoding of DO_SET_MODE / SET_MODE / DO_SET_STANDARD_MODE,
and the MAVLink standard-modes entries (AVAILABLE_MODES #435, CURRENT_MODE #436), which the server sends
hand-packed (pymavlink 2.4.50's `common` dialect lacks both messages): see `mavlink/standard_modes.py`.
pymavlink's ArduCopter trap (`set_mode('AUTO')` sends main 3 = POSCTL here) cannot be decoded
away: the two number spaces collide, so every change is confirmed by a STATUSTEXT naming the mode.
"""
from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from ..mavio import mav

MAIN_MANUAL, MAIN_ALTCTL, MAIN_POSCTL, MAIN_AUTO, MAIN_ACRO, MAIN_OFFBOARD, MAIN_STABILIZED = 1, 2, 3, 4, 5, 6, 7
SUB_READY, SUB_TAKEOFF, SUB_LOITER, SUB_MISSION, SUB_RTL, SUB_LAND = 1, 2, 3, 4, 5, 6

# MAV_MODE_PROPERTY (AVAILABLE_MODES.properties): not in pymavlink 2.4.50, values from the MAVLink spec
MAV_MODE_PROPERTY_ADVANCED = 1
MAV_MODE_PROPERTY_NOT_USER_SELECTABLE = 2


def px4_custom_mode(main_mode: int, sub_mode: int = 0) -> int:
    return (main_mode << 16) | (sub_mode << 24)


class FlightMode(enum.IntEnum):
    """Value = the 32-bit PX4 `custom_mode` of the heartbeat and SET_MODE."""

    MANUAL = px4_custom_mode(MAIN_MANUAL)
    STABILIZED = px4_custom_mode(MAIN_STABILIZED)
    ALTCTL = px4_custom_mode(MAIN_ALTCTL)
    POSCTL = px4_custom_mode(MAIN_POSCTL)
    AUTO_READY = px4_custom_mode(MAIN_AUTO, SUB_READY)
    AUTO_TAKEOFF = px4_custom_mode(MAIN_AUTO, SUB_TAKEOFF)
    AUTO_LOITER = px4_custom_mode(MAIN_AUTO, SUB_LOITER)
    AUTO_MISSION = px4_custom_mode(MAIN_AUTO, SUB_MISSION)
    AUTO_RTL = px4_custom_mode(MAIN_AUTO, SUB_RTL)
    AUTO_LAND = px4_custom_mode(MAIN_AUTO, SUB_LAND)
    OFFBOARD = px4_custom_mode(MAIN_OFFBOARD)

    @property
    def main_mode(self) -> int:
        return (self.value >> 16) & 0xFF

    @property
    def sub_mode(self) -> int:
        return (self.value >> 24) & 0xFF

    @property
    def is_auto(self) -> bool:
        return self in _AUTO_MODES

    @property
    def needs_position(self) -> bool:
        """Modes that hold or fly to a point need a valid horizontal position (LAND can descend without)."""
        return self in _POSITION_MODES


_AUTO_MODES = frozenset(m for m in FlightMode if m.main_mode == MAIN_AUTO)  # asked at 50 Hz too
_POSITION_MODES = frozenset((FlightMode.POSCTL, FlightMode.AUTO_TAKEOFF, FlightMode.AUTO_LOITER, FlightMode.AUTO_MISSION,
                             FlightMode.AUTO_RTL))  # a set made once: the commander asks at 50 Hz

# the names QGroundControl shows for PX4 modes, used in "mode: Mission"
MODE_NAMES = {
    FlightMode.MANUAL: "Manual",
    FlightMode.STABILIZED: "Stabilized",
    FlightMode.ALTCTL: "Altitude",
    FlightMode.POSCTL: "Position",
    FlightMode.AUTO_READY: "Ready",
    FlightMode.AUTO_TAKEOFF: "Takeoff",
    FlightMode.AUTO_LOITER: "Hold",
    FlightMode.AUTO_MISSION: "Mission",
    FlightMode.AUTO_RTL: "Return",
    FlightMode.AUTO_LAND: "Land",
    FlightMode.OFFBOARD: "Offboard",
}

# as PX4's standard_modes: one PX4 mode per standard mode, the rest are NON_STANDARD
STANDARD_MODES = {
    FlightMode.POSCTL: mav.MAV_STANDARD_MODE_POSITION_HOLD,
    FlightMode.ALTCTL: mav.MAV_STANDARD_MODE_ALTITUDE_HOLD,
    FlightMode.AUTO_RTL: mav.MAV_STANDARD_MODE_SAFE_RECOVERY,
    FlightMode.AUTO_MISSION: mav.MAV_STANDARD_MODE_MISSION,
    FlightMode.AUTO_LAND: mav.MAV_STANDARD_MODE_LAND,
    FlightMode.AUTO_TAKEOFF: mav.MAV_STANDARD_MODE_TAKEOFF,
}

NOT_USER_SELECTABLE = (FlightMode.AUTO_READY,)


def mode_name(mode: FlightMode) -> str:
    return MODE_NAMES[mode]


def mode_text(mode: FlightMode) -> str:
    """The STATUSTEXT confirming a change: the only way a pymavlink user sees that 'AUTO' became Position."""
    return f"mode: {MODE_NAMES[mode]}"


def standard_mode(mode: FlightMode) -> int:
    return STANDARD_MODES.get(mode, mav.MAV_STANDARD_MODE_NON_STANDARD)


def mode_from_standard(standard: int) -> FlightMode | None:
    for mode, std in STANDARD_MODES.items():
        if std == standard:
            return mode
    return None


@dataclass(frozen=True)
class AvailableMode:
    """One AVAILABLE_MODES (#435) entry; `mavlink/standard_modes.py` packs it (without the name when the
    mode has a standard mode, as the spec asks)."""

    index: int  # 1-based, as the message's mode_index
    standard_mode: int
    custom_mode: int
    properties: int
    name: str


def available_modes() -> list[AvailableMode]:
    modes = list(FlightMode)
    return [AvailableMode(i + 1, standard_mode(m), int(m),
                          MAV_MODE_PROPERTY_NOT_USER_SELECTABLE if m in NOT_USER_SELECTABLE else 0, mode_name(m))
            for i, m in enumerate(modes)]


def base_mode(mode: FlightMode, armed: bool) -> int:
    """Heartbeat base_mode as PX4 fills it: CUSTOM_MODE_ENABLED always, SAFETY_ARMED when armed."""
    bits = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mav.MAV_MODE_FLAG_STABILIZE_ENABLED
    if armed:
        bits |= mav.MAV_MODE_FLAG_SAFETY_ARMED
    if mode in (FlightMode.MANUAL, FlightMode.STABILIZED, FlightMode.ALTCTL, FlightMode.POSCTL):
        bits |= mav.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
    if mode is FlightMode.POSCTL or mode.is_auto or mode is FlightMode.OFFBOARD:
        bits |= mav.MAV_MODE_FLAG_GUIDED_ENABLED
    if mode.is_auto or mode is FlightMode.OFFBOARD:
        bits |= mav.MAV_MODE_FLAG_AUTO_ENABLED
    return bits


@dataclass(frozen=True)
class ModeDecode:
    """A decoded mode request: `mode` None means refused with `result` (a MAV_RESULT) and `reason`."""

    mode: FlightMode | None
    result: int = mav.MAV_RESULT_ACCEPTED
    reason: str = ""


def decode_px4_mode(main_mode: int, sub_mode: int) -> ModeDecode:
    """AUTO with sub 0 means Mission, as PX4's commander reads it; other main modes take sub 0 only."""
    if main_mode == MAIN_AUTO and sub_mode == 0:
        return ModeDecode(FlightMode.AUTO_MISSION)
    value = px4_custom_mode(main_mode, sub_mode)
    try:
        return ModeDecode(FlightMode(value))
    except ValueError:
        return ModeDecode(None, mav.MAV_RESULT_UNSUPPORTED,
                          f"unsupported mode: main {main_mode} sub {sub_mode} (PX4 numbering)")


def decode_custom_mode(custom_mode: int) -> ModeDecode:
    return decode_px4_mode((custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF)


def _as_int(value: float) -> int | None:
    if value is None or not math.isfinite(value) or value != int(value):
        return None
    return int(value)


def decode_do_set_mode(param1: float, param2: float, param3: float) -> ModeDecode:
    """MAV_CMD_DO_SET_MODE: p1 base mode (needs CUSTOM_MODE_ENABLED; the SAFETY_ARMED bit MAVSDK adds is
    ignored: arming is COMPONENT_ARM_DISARM's job), p2 main mode, p3 sub mode."""
    base, main = _as_int(param1), _as_int(param2)
    sub = _as_int(param3) if param3 is not None and math.isfinite(param3) else 0
    if base is None or main is None or sub is None:
        return ModeDecode(None, mav.MAV_RESULT_DENIED, "DO_SET_MODE: p1-p3 must be whole numbers")
    if not base & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return ModeDecode(None, mav.MAV_RESULT_UNSUPPORTED,
                          "DO_SET_MODE: set p1 bit 1 (CUSTOM_MODE_ENABLED) and PX4 main/sub modes in p2/p3")
    return decode_px4_mode(main, sub)


def decode_set_mode(base: int, custom_mode: int) -> ModeDecode:
    """SET_MODE (#11): the same 32-bit custom_mode as the heartbeat."""
    if not base & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return ModeDecode(None, mav.MAV_RESULT_UNSUPPORTED, "SET_MODE: base_mode needs CUSTOM_MODE_ENABLED")
    return decode_custom_mode(custom_mode)


def decode_standard_mode(standard: float) -> ModeDecode:
    """MAV_CMD_DO_SET_STANDARD_MODE p1."""
    value = _as_int(standard)
    mode = mode_from_standard(value) if value is not None else None
    if mode is None:
        return ModeDecode(None, mav.MAV_RESULT_UNSUPPORTED, f"unsupported standard mode {standard}")
    return ModeDecode(mode)
