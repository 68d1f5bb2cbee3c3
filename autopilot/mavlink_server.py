"""The GCS side of the autopilot: heartbeat, telemetry streams, parameters, commands, missions.

What QGroundControl, MAVProxy and MAVSDK need to connect (DESIGN §6). It holds no control
state: it reads and writes the `Autopilot` it serves through a handful of attributes.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

from .mavio import UdpLink, mav, protocol_version_bytes
from .params import ParamError

MSG_HIL_STATE_QUATERNION = 115
DEFAULT_STREAMS_HZ = {
    mav.MAVLINK_MSG_ID_ATTITUDE: 50.0,
    mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 50.0,
    mav.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 50.0,
    mav.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT: 50.0,  # lambda1, lambda2, s_norm, tilt_cmd, sim_tilt
    mav.MAVLINK_MSG_ID_DEBUG_VECT: 50.0,  # "forces_n": the controller's f1, f2, f3 (signed, N)
    mav.MAVLINK_MSG_ID_ATTITUDE_TARGET: 0.0,
    MSG_HIL_STATE_QUATERNION: 0.0,  # the sim's truth, relayed for logging
}
MAX_STREAM_HZ = 500.0
WALL_STREAMS_S = {mav.MAVLINK_MSG_ID_HEARTBEAT: 1.0, mav.MAVLINK_MSG_ID_SYS_STATUS: 1.0}
CAPABILITIES = (mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT | mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
                | mav.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET | mav.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
                | mav.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY | mav.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT)
SENSORS = (mav.MAV_SYS_STATUS_SENSOR_3D_GYRO | mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL | mav.MAV_SYS_STATUS_SENSOR_3D_MAG
           | mav.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL | mav.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
           | mav.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS)
IMU_SENSORS = mav.MAV_SYS_STATUS_SENSOR_3D_GYRO | mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL | mav.MAV_SYS_STATUS_SENSOR_3D_MAG
WRITE_MESSAGES = ("COMMAND_LONG", "COMMAND_INT", "PARAM_SET", "SET_ATTITUDE_TARGET", "MISSION_COUNT",
                  "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_CLEAR_ALL")
FLIGHT_SW_VERSION = (0 << 24) | (1 << 16) | (0 << 8) | 255  # 0.1.0 release


@dataclass
class MissionUpload:
    mission_type: int
    count: int
    items: list = field(default_factory=list)
    last_request_s: float = 0.0
    retries: int = 0


class GcsLink:
    """One GCS endpoint with its own stream rates (SET_MESSAGE_INTERVAL is per link, as in PX4)."""

    def __init__(self, link: UdpLink):
        self.link = link
        self.interval_s = {mid: (1.0 / hz if hz > 0 else None) for mid, hz in DEFAULT_STREAMS_HZ.items()}
        self.next_due_s: dict[int, float] = {}
        self.next_wall_s: dict[int, float] = {}
        self.upload: MissionUpload | None = None


class GcsServer:
    def __init__(self, autopilot, links: list[UdpLink], signing_key: bytes | None = None):
        self.ap = autopilot
        self.links = [GcsLink(link) for link in links]
        self.signing_key = signing_key
        self.missions: dict[int, list] = {0: [], 1: [], 2: []}
        self.recent_commands: dict[tuple, tuple[float, int]] = {}
        self.pending_relay: dict[int, tuple[GcsLink, object, float]] = {}
        if signing_key:
            for link in links:
                link.enable_signing(signing_key)

    # --- sending ------------------------------------------------------------------------------
    def send_all(self, msg) -> None:
        for g in self.links:
            g.link.send(msg)

    def statustext(self, text: str, severity: int = mav.MAV_SEVERITY_INFO) -> None:
        """Texts over 50 bytes go out in chunks sharing an id (MAVLink 2 STATUSTEXT.id/chunk_seq)."""
        data = text.encode()
        if len(data) <= 50:
            self.send_all(mav.MAVLink_statustext_message(severity, data))
            return
        self._text_id = getattr(self, "_text_id", 0) % 65535 + 1
        chunks = [data[i:i + 50] for i in range(0, len(data), 50)]
        for seq, chunk in enumerate(chunks):
            self.send_all(mav.MAVLink_statustext_message(severity, chunk, self._text_id, seq))

    def _ack(self, g: GcsLink, msg, command: int, result: int) -> None:
        g.link.send(mav.MAVLink_command_ack_message(command, result, 0, 0, msg.get_srcSystem(),
                                                    msg.get_srcComponent()))

    def heartbeat(self):
        ap = self.ap
        base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mav.MAV_MODE_FLAG_STABILIZE_ENABLED
        if ap.armed:
            base |= mav.MAV_MODE_FLAG_SAFETY_ARMED
        state = mav.MAV_STATE_CRITICAL if ap.failsafe else (mav.MAV_STATE_ACTIVE if ap.armed else mav.MAV_STATE_STANDBY)
        return mav.MAVLink_heartbeat_message(mav.MAV_TYPE_TRICOPTER, mav.MAV_AUTOPILOT_GENERIC, base, 0, state, 3)

    def _sys_status(self):
        ap = self.ap
        health = SENSORS & ~IMU_SENSORS if ap.failsafe else SENSORS
        bad = sum(g.link.bad_datagrams for g in self.links)
        return mav.MAVLink_sys_status_message(SENSORS, SENSORS, health, min(1000, int(ap.load_permille)), 12600, -1,
                                              -1, 0, min(65535, bad), min(65535, ap.failsafe_count), 0, 0, 0)

    def _autopilot_version(self):
        return mav.MAVLink_autopilot_version_message(CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8,
                                                     [0] * 8, 0, 0, 0x7472692D667463)

    def message_by_id(self, msg_id: int):
        """The messages REQUEST_MESSAGE can ask for; None for anything else."""
        ap = self.ap
        if msg_id == mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return self._autopilot_version()
        if msg_id == mav.MAVLINK_MSG_ID_HEARTBEAT:
            return self.heartbeat()
        if msg_id == mav.MAVLINK_MSG_ID_SYS_STATUS:
            return self._sys_status()
        if msg_id == mav.MAVLINK_MSG_ID_HOME_POSITION:
            return mav.MAVLink_home_position_message(ap.home_lat_e7, ap.home_lon_e7, 0, 0.0, 0.0, 0.0,
                                                     [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, ap.time_usec())
        if msg_id == mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
            landed = mav.MAV_LANDED_STATE_IN_AIR if ap.armed else mav.MAV_LANDED_STATE_ON_GROUND
            return mav.MAVLink_extended_sys_state_message(mav.MAV_VTOL_STATE_UNDEFINED, landed)
        return ap.stream_messages(msg_id) or None

    # --- periodic work ----------------------------------------------------------------------
    def wall_tick(self, now_s: float) -> None:
        for g in self.links:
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
        """Telemetry on the autopilot's clock (sim time in lockstep)."""
        for g in self.links:
            for mid, interval in g.interval_s.items():
                if interval is None:
                    continue
                due = g.next_due_s.get(mid)
                if due is None or clock_s >= due - 1e-9 or clock_s < due - 2 * interval:
                    # keep the phase (due + interval) so the mean rate is exact on a 2 ms clock
                    late = due is None or clock_s - due > interval or clock_s < due - 2 * interval
                    g.next_due_s[mid] = clock_s + interval if late else due + interval
                    for msg in self.ap.stream_messages(mid):
                        g.link.send(msg)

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

    # parameters
    def _send_param(self, g: GcsLink, name: str) -> None:
        reg = self.ap.params
        try:
            value = reg.get(name)
        except ParamError:
            return
        ptype = mav.MAV_PARAM_TYPE_INT32 if reg.is_integer(name) else mav.MAV_PARAM_TYPE_REAL32
        g.link.send(mav.MAVLink_param_value_message(name.encode(), value, ptype, reg.count(), reg.index(name)))

    def _on_param_request_list(self, g: GcsLink, msg) -> None:
        for name in self.ap.params.names():
            self._send_param(g, name)

    def _on_param_request_read(self, g: GcsLink, msg) -> None:
        names = self.ap.params.names()
        name = msg.param_id
        if msg.param_index >= 0:
            if msg.param_index >= len(names):
                return
            name = names[msg.param_index]
        if name in names:
            self._send_param(g, name)
        else:
            self.statustext(f"unknown parameter {name}", mav.MAV_SEVERITY_WARNING)

    def _on_param_set(self, g: GcsLink, msg) -> None:
        name, value = msg.param_id, msg.param_value
        reg = self.ap.params
        if name in reg.remote:
            if not math.isfinite(value):
                self.statustext(f"{name}: {value} is not a finite number", mav.MAV_SEVERITY_WARNING)
                self._send_param(g, name)
            else:
                self.ap.relay_param_set(name, value, reg.remote_types.get(name, mav.MAV_PARAM_TYPE_REAL32))
            return  # the sim's PARAM_VALUE echo is forwarded to every GCS
        try:
            reg.set(name, value)
            self.ap.on_param_changed(name)
        except ParamError as exc:
            self.statustext(str(exc), mav.MAV_SEVERITY_WARNING)
            if name not in reg.names():
                return
        self._send_param(g, name)

    def broadcast_param(self, name: str) -> None:
        for g in self.links:
            self._send_param(g, name)

    # commands
    def _on_command_int(self, g: GcsLink, msg) -> None:
        self._command(g, msg, msg.command, (msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z),
                      0)

    def _on_command_long(self, g: GcsLink, msg) -> None:
        self._command(g, msg, msg.command, (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5,
                                            msg.param6, msg.param7), msg.confirmation)

    def _command(self, g: GcsLink, msg, command: int, p: tuple, confirmation: int) -> None:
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

    def _execute(self, g: GcsLink, msg, command: int, p: tuple) -> int | None:
        ap = self.ap
        if command == mav.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] not in (0.0, 1.0):
                return mav.MAV_RESULT_DENIED
            return ap.arm(p[0] == 1.0)
        if command == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
            return self._set_interval(g, int(p[0]), p[1])
        if command == mav.MAV_CMD_GET_MESSAGE_INTERVAL:
            mid = int(p[0])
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
                msg_id = 300
            else:
                msg_id = int(p[0])
            if msg_id == 300:
                g.link.send_bytes(protocol_version_bytes(g.link))
                return mav.MAV_RESULT_ACCEPTED
            reply = self.message_by_id(msg_id)
            if reply is None:
                return mav.MAV_RESULT_UNSUPPORTED
            for m in reply if isinstance(reply, list) else [reply]:
                g.link.send(m)
            return mav.MAV_RESULT_ACCEPTED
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

    def _set_interval(self, g: GcsLink, mid: int, interval_us: float) -> int:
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
        return mav.MAV_RESULT_ACCEPTED

    # attitude set-point
    def _on_set_attitude_target(self, g: GcsLink, msg) -> None:
        self.ap.set_attitude_target(msg)

    # missions, fences, rally points: stored and handed back, not flown
    def _mission_ack(self, g: GcsLink, msg, result: int, mission_type: int) -> None:
        g.link.send(mav.MAVLink_mission_ack_message(msg.get_srcSystem(), msg.get_srcComponent(), result,
                                                    mission_type))

    def _on_mission_request_list(self, g: GcsLink, msg) -> None:
        mt = msg.mission_type
        if mt not in self.missions:
            self._mission_ack(g, msg, mav.MAV_MISSION_UNSUPPORTED, mt)
            return
        g.link.send(mav.MAVLink_mission_count_message(msg.get_srcSystem(), msg.get_srcComponent(),
                                                      len(self.missions[mt]), mt))

    def _on_mission_request_int(self, g: GcsLink, msg) -> None:
        items = self.missions.get(msg.mission_type, [])
        if not 0 <= msg.seq < len(items):
            self._mission_ack(g, msg, mav.MAV_MISSION_INVALID_SEQUENCE, msg.mission_type)
            return
        item = items[msg.seq]
        g.link.send(mav.MAVLink_mission_item_int_message(
            msg.get_srcSystem(), msg.get_srcComponent(), msg.seq, item.frame, item.command, item.current,
            item.autocontinue, item.param1, item.param2, item.param3, item.param4, item.x, item.y, item.z,
            msg.mission_type))

    _on_mission_request = _on_mission_request_int

    def _on_mission_count(self, g: GcsLink, msg) -> None:
        mt = msg.mission_type
        if mt not in self.missions:
            self._mission_ack(g, msg, mav.MAV_MISSION_UNSUPPORTED, mt)
            return
        if msg.count == 0:
            self.missions[mt] = []
            self._mission_ack(g, msg, mav.MAV_MISSION_ACCEPTED, mt)
            return
        g.upload = MissionUpload(mt, msg.count)
        g.upload.peer = (msg.get_srcSystem(), msg.get_srcComponent())
        self._request_next_item(g)

    def _request_next_item(self, g: GcsLink) -> None:
        up = g.upload
        up.last_request_s = time.monotonic()
        g.link.send(mav.MAVLink_mission_request_int_message(up.peer[0], up.peer[1], len(up.items), up.mission_type))

    def _mission_upload_tick(self, g: GcsLink, now_wall_s: float) -> None:
        up = g.upload
        if up is None or time.monotonic() - up.last_request_s < 0.5:
            return
        up.retries += 1
        if up.retries > 5:
            g.upload = None
            self.statustext("mission upload timed out", mav.MAV_SEVERITY_WARNING)
            return
        self._request_next_item(g)

    def _on_mission_item_int(self, g: GcsLink, msg) -> None:
        up = g.upload
        if up is None or msg.mission_type != up.mission_type:
            return
        if msg.seq != len(up.items):
            self._request_next_item(g)
            return
        up.items.append(msg)
        up.retries = 0
        if len(up.items) == up.count:
            self.missions[up.mission_type] = up.items
            g.upload = None
            self._mission_ack(g, msg, mav.MAV_MISSION_ACCEPTED, up.mission_type)
        else:
            self._request_next_item(g)

    def _on_mission_item(self, g: GcsLink, msg) -> None:
        """Float MISSION_ITEM: stored in the integer form (deg × 1e7 for global frames)."""
        scale = 1e7 if msg.frame in (mav.MAV_FRAME_GLOBAL, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                                     mav.MAV_FRAME_GLOBAL_INT, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT) else 1e4
        msg.x, msg.y = int(msg.x * scale), int(msg.y * scale)
        self._on_mission_item_int(g, msg)

    def _on_mission_clear_all(self, g: GcsLink, msg) -> None:
        mt = msg.mission_type
        if mt == mav.MAV_MISSION_TYPE_ALL:
            for k in self.missions:
                self.missions[k] = []
        elif mt in self.missions:
            self.missions[mt] = []
        else:
            self._mission_ack(g, msg, mav.MAV_MISSION_UNSUPPORTED, mt)
            return
        self._mission_ack(g, msg, mav.MAV_MISSION_ACCEPTED, mt)

    def _on_mission_set_current(self, g: GcsLink, msg) -> None:
        g.link.send(mav.MAVLink_mission_current_message(msg.seq))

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
