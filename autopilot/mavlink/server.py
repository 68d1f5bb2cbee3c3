"""The GCS side of the autopilot: links, heartbeat, telemetry streams and message dispatch.

What QGroundControl, MAVProxy and MAVSDK need to connect and fly (DESIGN §6, §10). Each protocol lives
in its own module and is mixed in here: parameters (`parameters.py`), commands (`commands.py`),
missions (`missions.py`), standard modes (`standard_modes.py`); the messages streams send are built in
`telemetry.py`. It holds no control state: it reads and writes the `Autopilot` it serves and its `FlightStack`.
"""
from __future__ import annotations

import math

import numpy as np

from .. import stream_kernels
from ..control.position import PositionSetpoint
from ..geo import GeoPoint, ned_from_geodetic
from ..mavio import UdpLink, mav, statustext_messages
from . import telemetry
from .commands import CommandProtocol
from .missions import MissionProtocol
from .parameters import ParameterProtocol
from .standard_modes import StandardModesProtocol
from .telemetry import DEFAULT_STREAMS_HZ

WALL_STREAMS_S = {mav.MAVLINK_MSG_ID_HEARTBEAT: 1.0, mav.MAVLINK_MSG_ID_SYS_STATUS: 1.0}
STREAM_PHASE_S = 0.002  # streams tick on the sim-time grid k·interval + this (`_slot_from`)
STREAM_HOLD_S = 0.004  # a batched link's last stream datagram waits at most this long (wall) for the next ticks
CAPABILITIES = (mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT | mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
                | mav.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET | mav.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
                | mav.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY | mav.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT)
WRITE_MESSAGES = ("COMMAND_LONG", "COMMAND_INT", "PARAM_SET", "SET_ATTITUDE_TARGET", "MISSION_COUNT",
                  "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_CLEAR_ALL", "SET_MODE", "SET_POSITION_TARGET_LOCAL_NED",
                  "SET_POSITION_TARGET_GLOBAL_INT")
FLIGHT_SW_VERSION = (0 << 24) | (1 << 16) | (0 << 8) | 255  # 0.1.0 release
GCS_TYPES = (mav.MAV_TYPE_GCS, mav.MAV_TYPE_ONBOARD_CONTROLLER)
# POSITION_TARGET_TYPEMASK bits: x y z vx vy vz ax ay az (force) yaw yaw_rate
_POS_BITS, _VEL_BITS, _ACC_BITS, _YAW_BIT = (0, 1, 2), (3, 4, 5), (6, 7, 8), 10


class GcsLink:
    """One GCS endpoint with its own stream rates (SET_MESSAGE_INTERVAL is per link, as in PX4); a batched one
    gets its streams' messages in as few datagrams as the ticks fill within STREAM_HOLD_S (`UdpLink.send_batch`)."""

    def __init__(self, link: UdpLink, batched: bool = False):
        self.link = link
        self.batched = batched
        self.interval_s = {mid: (1.0 / hz if hz > 0 else None) for mid, hz in DEFAULT_STREAMS_HZ.items()}
        self.next_due_s: dict[int, float] = {}
        self.streams_changed()
        self.next_wall_s: dict[int, float] = {}
        self.upload = None

    def streams_changed(self) -> None:
        """A rate changed: the next stream tick looks at every stream again."""
        self.stream_clock_s = -math.inf  # the clock of the last tick …
        self.stream_wake_s = -math.inf  # … and the earliest time a stream is due after it


class GcsServer(ParameterProtocol, CommandProtocol, MissionProtocol, StandardModesProtocol):
    def __init__(self, autopilot, links: list[UdpLink], signing_key: bytes | None = None, batched=()):
        self.ap = autopilot
        self.links = [GcsLink(link, any(link is b for b in batched)) for link in links]
        # the compiled framing of the logged streams (`_framed_streams`): its buffers, made once
        self._kinds = np.zeros(len(stream_kernels.LAYOUTS), dtype=np.int64)
        self._stream_state = np.zeros(stream_kernels.S_SIZE)
        self._frames = np.zeros(stream_kernels.FRAMES_BYTES, dtype=np.uint8)
        self._ends = np.zeros(stream_kernels.MAX_ROWS * len(stream_kernels.LAYOUTS), dtype=np.int64)
        self.signing_key = signing_key
        self.recent_commands: dict[tuple, tuple[float, int]] = {}
        self.pending_relay: dict[int, tuple[GcsLink, object, float]] = {}
        self._text_id = 0
        self._init_standard_modes()
        if signing_key:
            for link in links:
                link.enable_signing(signing_key)

    # --- sending ------------------------------------------------------------------------------
    def send_all(self, msg) -> None:
        for g in self.links:
            g.link.send(msg)

    def statustext(self, text: str, severity: int = mav.MAV_SEVERITY_INFO) -> None:
        self._text_id = self._text_id % 32767 + 1  # the sim numbers its texts from 32768
        for msg in statustext_messages(text, severity, self._text_id):
            self.send_all(msg)

    def _ack(self, g: GcsLink, msg, command: int, result: int) -> None:
        g.link.send(mav.MAVLink_command_ack_message(command, result, 0, 0, msg.get_srcSystem(),
                                                    msg.get_srcComponent()))

    def heartbeat(self):
        return telemetry.heartbeat(self.ap)

    def bad_datagrams(self) -> int:
        return sum(g.link.bad_datagrams for g in self.links)

    def _sys_status(self):
        return telemetry.sys_status(self.ap, bool(self.store.items[mav.MAV_MISSION_TYPE_FENCE]))

    def _autopilot_version(self):
        return mav.MAVLink_autopilot_version_message(CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8,
                                                     [0] * 8, 0, 0, 0x7472692D667463)

    def message_by_id(self, msg_id: int):
        """The messages REQUEST_MESSAGE can ask for; None for anything else."""
        if msg_id == mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return self._autopilot_version()
        if msg_id == mav.MAVLINK_MSG_ID_HEARTBEAT:
            return self.heartbeat()
        if msg_id == mav.MAVLINK_MSG_ID_SYS_STATUS:
            return self._sys_status()
        return telemetry.stream_messages(self.ap, msg_id) or None

    # --- periodic work ----------------------------------------------------------------------
    def wall_tick(self, now_s: float) -> None:
        for g in self.links:
            if g.batched:
                g.link.flush_held(now_s, STREAM_HOLD_S)
            for mid, period in WALL_STREAMS_S.items():
                if now_s >= g.next_wall_s.get(mid, 0.0):
                    g.next_wall_s[mid] = now_s + period
                    g.link.send(self.heartbeat() if mid == mav.MAVLINK_MSG_ID_HEARTBEAT else self._sys_status())
            self._mission_upload_tick(g, now_s)
        for command, (g, msg, sent_s) in list(self.pending_relay.items()):
            if now_s - sent_s > 1.0:
                del self.pending_relay[command]
                self.statustext("fault injection: simulator did not answer", mav.MAV_SEVERITY_WARNING)
                self._ack(g, msg, command, mav.MAV_RESULT_FAILED)

    def stream_tick(self, clock_s: float) -> None:
        """Telemetry on the autopilot's clock (sim time in lockstep). The due streams `stream_kernels` frames go out
        first, in one call, then the others, each in the order of the link's streams."""
        for g in self.links:
            if g.stream_clock_s <= clock_s < g.stream_wake_s - 1e-9:  # nothing due, and the clock did not go back
                g.stream_clock_s = clock_s
                continue
            wake = math.inf
            due_msgs = []
            framed = 0  # the due streams `stream_kernels` frames in one call, in _kinds[:framed]
            compiled = not g.link.mav.signing.sign_outgoing  # (a signing link signs each frame in Python)
            on_grid = self.ap.lockstep  # (in real time each keeps its own phase, as before: its ticks spread out)
            for mid, interval in g.interval_s.items():
                if interval is None:
                    continue
                due = g.next_due_s.get(mid)
                if due is None or clock_s - due > interval or clock_s < due - 2 * interval:  # new, or the clock jumped
                    due = g.next_due_s[mid] = _slot_from(clock_s, interval) if on_grid else clock_s
                if clock_s >= due - 1e-9:
                    due = g.next_due_s[mid] = due + interval  # the phase kept: the mean rate exact on a 2 ms clock
                    kind = stream_kernels.KIND_OF.get(mid) if compiled else None
                    if kind is None:
                        due_msgs += telemetry.stream_messages(self.ap, mid)
                    else:
                        self._kinds[framed] = kind
                        framed += 1
                wake = min(wake, due)
            frames, ends = self._framed_streams(g.link, framed) if framed else (b"", ())
            if g.batched:
                g.link.send_batch(due_msgs, frames, hold=True)  # filled by the next ticks (`UdpLink.send_batch`)
            else:
                start = 0
                for end in ends:
                    g.link.send_bytes(frames[start:end])
                    start = end
                for msg in due_msgs:
                    g.link.send(msg)  # a datagram each: mavutil's reader takes one message per datagram read
            g.stream_clock_s, g.stream_wake_s = clock_s, wake

    def _framed_streams(self, link: UdpLink, count: int) -> tuple[bytes, list]:
        """The frames of the streams in _kinds[:count] (`stream_kernels.stream_frames`) at the link's sequence
        numbers, and where each ends; none when the link has no peer yet (as `send`, which would not pack them)."""
        if link.peer is None:
            return b"", []
        telemetry.fill_state(self.ap, self._stream_state)
        frames = stream_kernels.frames_of(self._stream_state, self._kinds, count, self._frames, self._ends,
                                          link.mav.seq, link.mav.srcSystem, link.mav.srcComponent)
        link.take_seq(frames)
        ends = self._ends[:frames].tolist()
        return self._frames[:ends[-1]].tobytes() if frames else b"", ends

    # --- receiving ----------------------------------------------------------------------------
    def poll(self, link_index: int, budget: int = 32) -> None:
        g = self.links[link_index]
        for msg in g.link.recv(budget):
            self.handle(g, msg)

    def handle(self, g: GcsLink, msg) -> None:
        kind = msg.get_type()
        target = getattr(msg, "target_system", None)
        if target not in (None, 0, self.ap.sysid):
            return  # addressed to another vehicle
        target_comp = getattr(msg, "target_component", None)
        if target_comp not in (None, 0, self.ap.compid) and kind != "SET_ATTITUDE_TARGET":
            return
        if self.signing_key and kind in WRITE_MESSAGES and not getattr(msg, "_signed", False):
            self._refuse_unsigned(g, msg, kind)
            return
        handler = getattr(self, f"_on_{kind.lower()}", None)
        if handler is not None:
            handler(g, msg)

    def _refuse_unsigned(self, g: GcsLink, msg, kind: str) -> None:
        self.statustext(f"unsigned {kind} refused (signing on)", mav.MAV_SEVERITY_WARNING)
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            self._ack(g, msg, msg.command, mav.MAV_RESULT_DENIED)
        elif kind == "PARAM_SET":
            self._send_param(g, msg.param_id)
        elif kind.startswith("MISSION"):
            g.link.send(mav.MAVLink_mission_ack_message(msg.get_srcSystem(), msg.get_srcComponent(),
                                                        mav.MAV_MISSION_DENIED, getattr(msg, "mission_type", 0)))

    def _on_heartbeat(self, g: GcsLink, msg) -> None:
        """A ground station's heartbeat keeps the GCS-link-loss failsafe quiet (sim time, as every timer here)."""
        if msg.type in GCS_TYPES:
            self.ap.stack.last_gcs_heartbeat_s = self.ap.stack.time_s

    def _on_set_mode(self, g: GcsLink, msg) -> None:
        """SET_MODE (#11): the same 32-bit custom_mode as DO_SET_MODE; answered by the heartbeat and a STATUSTEXT."""
        result = self.ap.stack.commander.set_mode_message(msg.base_mode, msg.custom_mode)
        for text in result.texts:
            self.statustext(text.text, text.severity)
        self.send_all(self.heartbeat())
        self.announce_mode(by_user=True)

    # offboard and attitude set-points
    def _on_set_attitude_target(self, g: GcsLink, msg) -> None:
        self.ap.set_attitude_target(msg)

    def _on_set_position_target_local_ned(self, g: GcsLink, msg) -> None:
        if msg.coordinate_frame != mav.MAV_FRAME_LOCAL_NED:
            self.statustext(f"SET_POSITION_TARGET_LOCAL_NED: frame {msg.coordinate_frame} unsupported (use LOCAL_NED)",
                            mav.MAV_SEVERITY_WARNING)
            return
        self._offboard_setpoint(msg, (msg.x, msg.y, msg.z))

    def _on_set_position_target_global_int(self, g: GcsLink, msg) -> None:
        stack = self.ap.stack
        if stack.home is None:
            self.statustext("SET_POSITION_TARGET_GLOBAL_INT: no home yet", mav.MAV_SEVERITY_WARNING)
            return
        if msg.coordinate_frame not in (mav.MAV_FRAME_GLOBAL, mav.MAV_FRAME_GLOBAL_INT, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                                        mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
            self.statustext(f"SET_POSITION_TARGET_GLOBAL_INT: frame {msg.coordinate_frame} unsupported",
                            mav.MAV_SEVERITY_WARNING)
            return
        alt = msg.alt + (stack.home.alt_m if msg.coordinate_frame in (
            mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT) else 0.0)
        ned = ned_from_geodetic(GeoPoint(msg.lat_int * 1e-7, msg.lon_int * 1e-7, alt), stack.home)
        self._offboard_setpoint(msg, ned)

    def _offboard_setpoint(self, msg, position) -> None:
        """PX4's type_mask: ignored components are NaN (not controlled); NaN inputs are refused whole."""
        mask = msg.type_mask
        values = (*position, msg.vx, msg.vy, msg.vz, msg.afx, msg.afy, msg.afz, msg.yaw)
        used = [i for i in (*_POS_BITS, *_VEL_BITS, *_ACC_BITS, _YAW_BIT) if not mask & (1 << i)]
        if not used or not all(math.isfinite(values[i if i < 9 else 9]) for i in used):
            self.statustext("offboard set-point with NaN or nothing set: ignored", mav.MAV_SEVERITY_WARNING)
            return

        def pick(bits, start):
            return tuple(values[start + k] if not mask & (1 << b) else math.nan for k, b in enumerate(bits))

        stack = self.ap.stack
        stack.offboard_position = PositionSetpoint(pick(_POS_BITS, 0), pick(_VEL_BITS, 3), pick(_ACC_BITS, 6),
                                                   msg.yaw if not mask & (1 << _YAW_BIT) else math.nan)
        stack.offboard_attitude = None
        stack.last_offboard_s = stack.time_s

    def _on_file_transfer_protocol(self, g: GcsLink, msg) -> None:
        """MAVLink FTP is not offered: NAK every request so a client (MAVProxy asks for
        @PARAM/param.pck first) falls back to PARAM_REQUEST_LIST at once instead of after ~12 s."""
        payload = bytearray(msg.payload)
        if len(payload) < 12:
            return
        seq = payload[0] | payload[1] << 8
        reply = bytearray(251)
        reply[0:2] = ((seq + 1) & 0xFFFF).to_bytes(2, "little")
        reply[2] = payload[2]  # session
        reply[3] = 129  # kRspNak
        reply[4] = 1  # size: one error byte
        reply[5] = payload[3]  # req_opcode
        reply[12] = 10 if payload[3] == 4 else 7  # OpenFileRO -> FileNotFound, else UnknownCommand
        g.link.send(mav.MAVLink_file_transfer_protocol_message(0, msg.get_srcSystem(), msg.get_srcComponent(),
                                                              list(reply)))


def _slot_from(clock_s: float, interval_s: float) -> float:
    """A lockstep stream's first due time at or after clock_s, on the sim-time grid k·interval + STREAM_PHASE_S.
    Every stream of a rate then ticks on the same steps, framed in one call, where each kept the phase of the
    moment its rate was set (the six logged streams at 100 Hz: up to five ticks a 10 ms instead of one, the state
    gathered for each); and in lockstep the grid's steps are free of the outer loops (`flight_stack`'s
    POSITION_PHASE and COMMANDER_PHASE) and of the sim's barometer and GPS datagrams (sim steps 0 of 10 and of
    50). The first message of a new rate comes within one interval; every gap is the interval."""
    return math.ceil((clock_s - STREAM_PHASE_S) / interval_s - 1e-9) * interval_s + STREAM_PHASE_S
