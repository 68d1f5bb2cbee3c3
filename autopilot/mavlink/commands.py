"""COMMAND_LONG / COMMAND_INT: one ACK per command, retransmissions answered from cache, fault
injection relayed to the simulator (its ACK and reasons come back), flight commands to the commander,
UNSUPPORTED for the rest — at once (DESIGN §6).
"""
from __future__ import annotations

import math
import time

from ..flight.commander import Command
from ..mavio import PROTOCOL_VERSION, mav, protocol_version_message, safe_int
from .standard_modes import AVAILABLE_MODES
from .telemetry import DEFAULT_STREAMS_HZ

MAX_STREAM_HZ = 500.0


class CommandProtocol:
    """Mixed into GcsServer: needs `self.ap`, `self.links`, `self.recent_commands`, `self.pending_relay`."""

    def _on_command_int(self, g, msg) -> None:
        self._command(g, msg, msg.command, (msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z),
                      0)

    def _on_command_long(self, g, msg) -> None:
        self._command(g, msg, msg.command, (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5,
                                            msg.param6, msg.param7), msg.confirmation)

    def _command(self, g, msg, command: int, p: tuple, confirmation: int) -> None:
        key = (msg.get_srcSystem(), msg.get_srcComponent(), command)
        now = time.monotonic()
        if command in self.pending_relay:
            return  # a retransmission of a command still in flight: its one ACK is coming
        recent = self.recent_commands.get(key)
        if confirmation > 0 and recent and now - recent[0] < 3.0:
            self._ack(g, msg, command, recent[1])  # retransmission after a lost ACK: same answer, no re-run
            return
        result = self._execute(g, msg, command, p)
        if result is None:
            return  # relayed; ACKed when the simulator answers
        self.recent_commands[key] = (now, result)
        self._ack(g, msg, command, result)

    def _execute(self, g, msg, command: int, p: tuple) -> int | None:
        ap = self.ap
        if command == mav.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] not in (0.0, 1.0):
                self.statustext(f"arm/disarm: param1 must be 1 (arm) or 0 (disarm), got {p[0]}",
                                mav.MAV_SEVERITY_WARNING)
                return mav.MAV_RESULT_DENIED
            if p[0] == 1.0 and ap.failsafe:
                self.statustext("cannot arm: no sensor data (failsafe)", mav.MAV_SEVERITY_WARNING)
                return mav.MAV_RESULT_TEMPORARILY_REJECTED
        cmd = Command.from_command_int(msg) if msg.get_type() == "COMMAND_INT" else Command.from_command_long(msg)
        flight = ap.stack.commander.handle_command(cmd)
        if flight is not None:  # the commander's: arming, modes, takeoff, land, RTL, mission, reposition, speed
            for text in flight.texts:
                self.statustext(text.text, text.severity)
            self.send_all(self.heartbeat())  # ground stations see a new mode or arming state at once
            self.announce_mode(by_user=True)  # CURRENT_MODE, when the mode changed
            return flight.result
        if command == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
            return self._set_interval(g, safe_int(p[0]), p[1])
        if command == mav.MAV_CMD_GET_MESSAGE_INTERVAL:
            mid = safe_int(p[0])
            if mid not in g.interval_s:
                return mav.MAV_RESULT_DENIED
            interval = g.interval_s[mid]
            g.link.send(mav.MAVLink_message_interval_message(mid, -1 if interval is None else int(interval * 1e6)))
            return mav.MAV_RESULT_ACCEPTED
        if command in (mav.MAV_CMD_REQUEST_MESSAGE, mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
                       mav.MAV_CMD_REQUEST_PROTOCOL_VERSION):
            if command == mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
                msg_id = mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION
            elif command == mav.MAV_CMD_REQUEST_PROTOCOL_VERSION:
                msg_id = PROTOCOL_VERSION.id
            else:
                msg_id = safe_int(p[0])
            if msg_id == PROTOCOL_VERSION.id:
                g.link.send(protocol_version_message())
                return mav.MAV_RESULT_ACCEPTED
            if msg_id == AVAILABLE_MODES.id:  # p2: 0 every mode, i the i-th (standard_modes.py)
                return self.send_available_modes(g, p[1])
            reply = self.message_by_id(msg_id)
            if reply is None:
                return mav.MAV_RESULT_UNSUPPORTED
            for m in reply if isinstance(reply, list) else [reply]:
                g.link.send(m)
            return mav.MAV_RESULT_ACCEPTED
        if command == mav.MAV_CMD_PREFLIGHT_STORAGE:
            return ap.preflight_storage(safe_int(p[0]))
        if command == mav.MAV_CMD_INJECT_FAILURE:
            if not ap.settings.failure_injection_enabled:
                self.statustext("failure injection disabled (SYS_FAILURE_EN=0)", mav.MAV_SEVERITY_WARNING)
                return mav.MAV_RESULT_DENIED
            if not ap.relay_command(msg, command, p):
                return mav.MAV_RESULT_TEMPORARILY_REJECTED
            self.pending_relay[command] = (g, msg, time.monotonic())
            return None
        return mav.MAV_RESULT_UNSUPPORTED

    def on_sim_ack(self, command: int, result: int) -> None:
        pending = self.pending_relay.pop(command, None)
        if pending is None:
            return
        g, msg, _ = pending
        key = (msg.get_srcSystem(), msg.get_srcComponent(), command)
        self.recent_commands[key] = (time.monotonic(), result)
        self._ack(g, msg, command, result)

    def _set_interval(self, g, mid: int, interval_us: float) -> int:
        if mid not in g.interval_s or not math.isfinite(interval_us):
            return mav.MAV_RESULT_DENIED
        if interval_us == -1:
            g.interval_s[mid] = None
        elif interval_us == 0:
            hz = DEFAULT_STREAMS_HZ[mid]
            g.interval_s[mid] = 1.0 / hz if hz > 0 else None
        elif interval_us > 0:
            g.interval_s[mid] = max(interval_us * 1e-6, 1.0 / MAX_STREAM_HZ)
        else:
            return mav.MAV_RESULT_DENIED
        g.next_due_s.pop(mid, None)
        g.streams_changed()
        return mav.MAV_RESULT_ACCEPTED
