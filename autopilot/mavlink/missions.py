"""The MAVLink mission protocol for missions, fences and rally points (types 0, 1, 2).

Uploads are collected item by item (MISSION_COUNT -> MISSION_REQUEST_INT -> MISSION_ITEM_INT, with
retries) and then handed whole to the commander, which validates and stores them: a refused upload is
answered with its MAV_MISSION_RESULT and a STATUSTEXT saying why, and the stored list is kept.
Downloads read the commander's store. MISSION_CURRENT and MISSION_ITEM_REACHED go out as the
navigator reports progress.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

from ..flight.mission import MissionItem
from ..mavio import mav

UPLOAD_RETRY_S = 0.5
UPLOAD_RETRIES = 5


@dataclass
class MissionUpload:
    mission_type: int
    count: int
    peer: tuple[int, int]
    items: list = field(default_factory=list)
    last_request_s: float = 0.0
    retries: int = 0


class MissionProtocol:
    """Mixed into GcsServer: needs `self.ap` (its flight stack's commander) and `self.statustext`."""

    @property
    def store(self):
        return self.ap.stack.commander.store

    def _mission_ack(self, g, msg, result: int, mission_type: int) -> None:
        g.link.send(mav.MAVLink_mission_ack_message(msg.get_srcSystem(), msg.get_srcComponent(), result,
                                                    mission_type))

    def _on_mission_request_list(self, g, msg) -> None:
        mt = msg.mission_type
        if mt not in self.store.items:
            self._mission_ack(g, msg, mav.MAV_MISSION_UNSUPPORTED, mt)
            return
        g.link.send(mav.MAVLink_mission_count_message(msg.get_srcSystem(), msg.get_srcComponent(),
                                                      len(self.store.items[mt]), mt))

    def _on_mission_request_int(self, g, msg) -> None:
        items = self.store.items.get(msg.mission_type, [])
        if not 0 <= msg.seq < len(items):
            self._mission_ack(g, msg, mav.MAV_MISSION_INVALID_SEQUENCE, msg.mission_type)
            return
        it = items[msg.seq]
        g.link.send(mav.MAVLink_mission_item_int_message(
            msg.get_srcSystem(), msg.get_srcComponent(), msg.seq, it.frame, it.command, it.current, it.autocontinue,
            it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z, msg.mission_type))

    _on_mission_request = _on_mission_request_int

    def _on_mission_count(self, g, msg) -> None:
        mt = msg.mission_type
        if mt not in self.store.items:
            self._mission_ack(g, msg, mav.MAV_MISSION_UNSUPPORTED, mt)
            return
        if msg.count == 0:
            self._finish_upload(g, msg, mt, [])
            return
        g.upload = MissionUpload(mt, msg.count, (msg.get_srcSystem(), msg.get_srcComponent()))
        self._request_next_item(g)

    def _request_next_item(self, g) -> None:
        up = g.upload
        up.last_request_s = time.monotonic()
        g.link.send(mav.MAVLink_mission_request_int_message(up.peer[0], up.peer[1], len(up.items), up.mission_type))

    def _mission_upload_tick(self, g, now_wall_s: float) -> None:
        up = g.upload
        if up is None or now_wall_s - up.last_request_s < UPLOAD_RETRY_S:
            return
        up.retries += 1
        if up.retries > UPLOAD_RETRIES:
            g.upload = None
            self.statustext("mission upload timed out; the stored mission is kept", mav.MAV_SEVERITY_WARNING)
            return
        self._request_next_item(g)

    def _on_mission_item_int(self, g, msg) -> None:
        up = g.upload
        if up is None or msg.mission_type != up.mission_type:
            return
        if msg.seq != len(up.items):
            self._request_next_item(g)
            return
        up.items.append(MissionItem.from_msg(msg))
        up.retries = 0
        if len(up.items) == up.count:
            g.upload = None
            self._finish_upload(g, msg, up.mission_type, up.items)
        else:
            self._request_next_item(g)

    def _on_mission_item(self, g, msg) -> None:
        """Float MISSION_ITEM: stored in the integer form (deg × 1e7 for global frames)."""
        if g.upload is None or msg.mission_type != g.upload.mission_type:
            return
        scale = 1e7 if msg.frame in (mav.MAV_FRAME_GLOBAL, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                                     mav.MAV_FRAME_GLOBAL_INT, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT) else 1e4
        if not all(math.isfinite(v) and abs(v * scale) < 2**31 for v in (msg.x, msg.y)):  # int32 on the wire
            g.upload = None
            self.statustext(f"mission refused (item {msg.seq}): x/y is not a number in range; the stored one is kept",
                            mav.MAV_SEVERITY_WARNING)
            self._mission_ack(g, msg, mav.MAV_MISSION_INVALID_PARAM5_X, msg.mission_type)
            return
        msg.x, msg.y = int(msg.x * scale), int(msg.y * scale)
        self._on_mission_item_int(g, msg)

    def _finish_upload(self, g, msg, mission_type: int, items: list) -> None:
        checked = self.ap.stack.commander.upload(mission_type, items)
        if not checked.ok:
            where = f" (item {checked.seq})" if getattr(checked, "seq", None) is not None else ""
            self.statustext(f"mission refused{where}: {checked.reason}; the stored one is kept",
                            mav.MAV_SEVERITY_WARNING)
        else:
            self.ap.on_missions_changed()
        self._mission_ack(g, msg, checked.result, mission_type)

    def _on_mission_clear_all(self, g, msg) -> None:
        checked = self.store.clear(msg.mission_type)
        if checked.ok:
            self.ap.on_missions_changed()
        self._mission_ack(g, msg, checked.result, msg.mission_type)

    def _on_mission_set_current(self, g, msg) -> None:
        result = self.ap.stack.commander.mission_set_current(msg.seq)
        for text in result.texts:
            self.statustext(text.text, text.severity)
        g.link.send(self._mission_current())

    def _mission_current(self):
        from .telemetry import mission_current

        return mission_current(self.ap)

    def flush_flight_events(self) -> None:
        """What the flight stack reported since the last step: texts, items reached, mission progress."""
        box = self.ap.stack.outbox
        if not (box.texts or box.items_reached or box.mission_current_changed or box.state_changed
                or box.home_changed):
            return
        for text in box.texts:
            self.statustext(text.text, text.severity)
        for seq in box.items_reached:
            self.send_all(mav.MAVLink_mission_item_reached_message(seq))
        if box.mission_current_changed or box.items_reached:
            self.send_all(self._mission_current())
        if box.state_changed:
            self.send_all(self.heartbeat())
        self.announce_mode()  # CURRENT_MODE on a change; sees every failsafe (each comes with a text)
        if box.home_changed:
            from .telemetry import home_position

            home = home_position(self.ap)
            if home is not None:
                self.send_all(home)
        box.texts, box.items_reached, box.mission_current_changed, box.state_changed = [], [], False, False
        box.home_changed = False
