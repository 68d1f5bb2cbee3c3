"""The MAVLink standard modes protocol (DESIGN §10), sent as PX4's mavlink module sends it.

* `AVAILABLE_MODES` (#435) on `MAV_CMD_REQUEST_MESSAGE` p1 = 435: p2 = 0 every mode (mode_index 1..N,
  number_modes N), p2 = i only the i-th; an index past N is DENIED. As the spec says (and PX4 does),
  `mode_name` is left empty for modes that have a standard mode: a ground station names those itself.
* `CURRENT_MODE` (#436) on every mode change (to every link) and as a stream at 0.5 Hz (PX4's default,
  the spec's nominal rate; `SET_MESSAGE_INTERVAL` changes it per link), and on `REQUEST_MESSAGE`.
  `intended_custom_mode` is the mode last asked for: a request from a ground station sets it, and so does
  a change the commander makes itself (takeoff ending in Hold), except the switch of a failsafe — then it
  keeps the mode the pilot chose, as PX4's `nav_state_user_intention`.
* `AVAILABLE_MODES_MONITOR` (#437) is not sent: PX4 sends it only once the set of modes has changed at run
  time (external modes registering), and ours is fixed.
* `MAV_CMD_DO_SET_STANDARD_MODE` is the commander's (`flight/modes.decode_standard_mode`).

pymavlink 2.4.50's `common` dialect lacks the three messages (its `development` dialect has them), so they
are laid out from the common.xml definitions here and framed by pymavlink (`mavio.HandPacked`): sequence
numbers and signing are the link's own.
"""
from __future__ import annotations

import math

from ..flight.modes import AvailableMode, FlightMode, available_modes, standard_mode
from ..mavio import Field, HandPacked, MessageDef, mav

AVAILABLE_MODES = MessageDef(435, "AVAILABLE_MODES", [
    Field("uint8_t", "number_modes"), Field("uint8_t", "mode_index"), Field("uint8_t", "standard_mode"),
    Field("uint32_t", "custom_mode"), Field("uint32_t", "properties"), Field("char", "mode_name", 35)])
CURRENT_MODE = MessageDef(436, "CURRENT_MODE", [
    Field("uint8_t", "standard_mode"), Field("uint32_t", "custom_mode"), Field("uint32_t", "intended_custom_mode")])
DEFINITIONS = {d.id: d for d in (AVAILABLE_MODES, CURRENT_MODE)}
CURRENT_MODE_HZ = 0.5  # PX4 mavlink_main.cpp streams_mode_normal, and the spec's "nominally 0.5 Hz"


def available_mode_message(entry: AvailableMode, number_modes: int) -> HandPacked:
    name = entry.name if entry.standard_mode == mav.MAV_STANDARD_MODE_NON_STANDARD else ""
    return AVAILABLE_MODES.message(number_modes=number_modes, mode_index=entry.index,
                                   standard_mode=entry.standard_mode, custom_mode=entry.custom_mode,
                                   properties=entry.properties, mode_name=name.encode()[:34])


def available_modes_messages(param2: float) -> list[HandPacked] | None:
    """REQUEST_MESSAGE p2 (rounded, as PX4; NaN counts as 0): 0 every mode, i the i-th; None out of range."""
    index = 0 if not math.isfinite(param2) else round(param2)
    modes = available_modes()
    if index == 0:
        return [available_mode_message(m, len(modes)) for m in modes]
    if 1 <= index <= len(modes):
        return [available_mode_message(modes[index - 1], len(modes))]
    return None


def current_mode_message(mode: FlightMode, intended: FlightMode | None) -> HandPacked:
    return CURRENT_MODE.message(standard_mode=standard_mode(mode), custom_mode=int(mode),
                                intended_custom_mode=int(intended) if intended is not None else 0)


def decode(frame: bytes) -> HandPacked:
    """AVAILABLE_MODES or CURRENT_MODE from a received frame (pymavlink's `common` dialect delivers them as
    UNKNOWN_435 / UNKNOWN_436: pass `msg.get_msgbuf()`). ValueError for anything else or a bad CRC."""
    frame = bytes(frame)
    msg_id = frame[7] | frame[8] << 8 | frame[9] << 16 if len(frame) >= 10 and frame[0] == 0xFD else None
    if msg_id not in DEFINITIONS:
        raise ValueError(f"not AVAILABLE_MODES or CURRENT_MODE (message id {msg_id})")
    return DEFINITIONS[msg_id].decode_frame(frame)


class ModeAnnouncer:
    """Which mode CURRENT_MODE last announced and the mode the pilot intends. Pure: the server feeds it."""

    def __init__(self, mode: FlightMode):
        self.mode = mode
        self.intended = mode
        self._failsafe: str | None = None

    def update(self, mode: FlightMode, by_user: bool = False, failsafe: str | None = None) -> bool:
        """True when `mode` is new (announce it). A change that comes with a failsafe that has just fired
        keeps the intention; a ground station's request or the commander's own change sets it."""
        fired = failsafe is not None and failsafe != self._failsafe
        self._failsafe = failsafe
        if mode == self.mode:
            return False
        self.mode = mode
        if by_user or not fired:
            self.intended = mode
        return True


class StandardModesProtocol:
    """Mixed into GcsServer: needs `self.ap`, `self.send_all`; `self.mode_announcer` is made here."""

    def _init_standard_modes(self) -> None:
        self.mode_announcer = ModeAnnouncer(self.ap.stack.mode)

    def current_mode(self) -> HandPacked:
        return current_mode_message(self.ap.stack.mode, self.mode_announcer.intended)

    def announce_mode(self, by_user: bool = False) -> None:
        """CURRENT_MODE to every link when the mode changed since the last announcement."""
        stack = self.ap.stack
        failsafe = stack.status.failsafe if stack.status is not None else None
        if self.mode_announcer.update(stack.mode, by_user, failsafe):
            self.send_all(self.current_mode())

    def send_available_modes(self, g, param2: float) -> int:
        msgs = available_modes_messages(param2)
        if msgs is None:
            return mav.MAV_RESULT_DENIED
        for msg in msgs:
            g.link.send(msg)
        return mav.MAV_RESULT_ACCEPTED
