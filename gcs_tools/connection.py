"""A small pymavlink client: what `tri-gcs`, the scenario runner and the pytest plugin share.

Every message read passes through `pump`, which hands it to listeners (per message, or a datagram's at once:
the logger) before anything waits on it, so waiting for an ACK never loses telemetry.
"""
from __future__ import annotations

import math
import os
import select
import socket
import time
from typing import Callable

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from autopilot import fastlink  # noqa: E402

mav = mavutil.mavlink
PUMP_BUDGET_S = 0.05  # wall time one pump() spends reading at most
RCVBUF_BYTES = 4 << 20  # as the autopilot's links (mavio.UdpLink); pymavlink leaves the system's default
RESULT_NAMES = {k: v.name for k, v in mav.enums["MAV_RESULT"].items()}
# the timestamped telemetry the sim clock is read from: its time field and that field's units a second
SIM_CLOCKS = {"ATTITUDE": ("time_boot_ms", 1000.0), "NAMED_VALUE_FLOAT": ("time_boot_ms", 1000.0),
              "ATTITUDE_TARGET": ("time_boot_ms", 1000.0), "SERVO_OUTPUT_RAW": ("time_usec", 1e6),
              "HIL_STATE_QUATERNION": ("time_usec", 1e6), "DEBUG_VECT": ("time_usec", 1e6)}


class GcsError(RuntimeError):
    """A GCS operation that failed: no vehicle, no answer, a refusal. The message says which."""


class CommandResult(int):
    """A MAV_RESULT (compares as the int) that also carries the vehicle's own words: the
    STATUSTEXTs that arrived between the command and its ACK, so a refusal can say why."""

    reason: str

    def __new__(cls, result: int, reason: str = ""):
        obj = super().__new__(cls, result)
        obj.reason = reason
        return obj

    @property
    def name(self) -> str:
        return RESULT_NAMES.get(int(self), str(int(self)))

    @property
    def accepted(self) -> bool:
        return self == mav.MAV_RESULT_ACCEPTED

    def describe(self) -> str:
        """`DENIED: failure injection disabled (SYS_FAILURE_EN=0)`; the name alone when the vehicle said nothing."""
        return f"{self.name}: {self.reason}" if self.reason else self.name


class GcsClient:
    def __init__(self, endpoint: str = "udpin:0.0.0.0:14550", source_system: int = 255,
                 source_component: int = mav.MAV_COMP_ID_MISSIONPLANNER, target_system: int = 1,
                 target_component: int = 1):
        self.endpoint = endpoint
        self.conn = mavutil.mavlink_connection(endpoint, source_system=source_system,
                                               source_component=source_component, dialect="common")
        self.conn.mav.robust_parsing = True
        self._datagrams = isinstance(self.conn, mavutil.mavudp)  # frames never split across reads: fastlink
        if self._datagrams:  # room for what a fast lockstep streams while the logger writes (the kernel caps it)
            self.conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF_BYTES)
            if endpoint.startswith("udpin:") and endpoint.endswith(":0"):  # a port the kernel picked: this client's
                # alone (pymavlink binds with SO_REUSEADDR, and Linux gives a port held so to another such socket
                # binding port 0), and named as it is in errors
                self.conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 0)
                self.endpoint = "udpin:%s:%d" % self.conn.port.getsockname()
        self.target_system = target_system
        self.target_component = target_component
        self.listeners: list[Callable] = []  # each message the vehicle sends, as it is read
        self.batch_listeners: list[Callable] = []  # a datagram's messages at once (the logger), after `listeners`
        self.latest: dict[str, object] = {}
        self.statustexts: list[str] = []
        self.sim_time_s = 0.0
        self._leftover: list = []
        self._text_id = 0

    @property
    def mav(self):
        return self.conn.mav

    def close(self) -> None:
        self.conn.close()

    # --- reading -------------------------------------------------------------------------------
    def pump(self, timeout_s: float = 0.0) -> list:
        """Read what is waiting (blocking up to timeout_s for the first message), for at most PUMP_BUDGET_S:
        a client that cannot parse the streams as fast as a fast lockstep sends them still returns to its
        caller (the rest waits for the next call; what overflows the socket's buffer is lost, as on any link)."""
        fd = self.conn.port.fileno()
        if timeout_s > 0:
            select.select([fd], [], [], timeout_s)
        out = []
        stop = time.monotonic() + PUMP_BUDGET_S
        while time.monotonic() < stop:
            data = self.conn.recv()  # a datagram (mavutil keeps the peer's address for replies), or a stream's bytes
            if not data:
                break
            first = len(out)
            self._take(self._messages(data), out)
            if self.batch_listeners and len(out) > first:
                batch = out[first:]
                for listener in self.batch_listeners:
                    listener(batch)
        return out

    def _messages(self, data: bytes) -> list:
        """A datagram's messages: well-formed unsigned frames as `fastlink.Frame`s, decoded only where something
        reads more than their numbers (pymavlink's byte-wise parser, then the decoding, was most of what logging
        cost), anything else by pymavlink's robust parser as before."""
        if self.conn.first_byte:
            self.conn.auto_mavlink_version(data)
        msgs = fastlink.frames_of_datagram(data) if self._datagrams else None
        return msgs if msgs is not None else self.conn.mav.parse_buffer(data) or []

    def _take(self, msgs, out: list) -> None:
        """A datagram's messages read: the vehicle's ones to `out`, `latest`, the sim clock and the listeners."""
        latest, listeners, target, frame_type = self.latest, self.listeners, self.target_system, fastlink.Frame
        for msg in msgs:
            frame = type(msg) is frame_type  # nearly every message: its type, source and clock with no decoding
            if frame:
                kind, source = msg.layout.name, msg.header[5]
            else:
                kind = msg.get_type()
                if kind == "BAD_DATA":
                    continue
                # pymavlink leaves the header of a message outside its dialect unset: read it from the frame
                source = msg.get_msgbuf()[5] if kind.startswith("UNKNOWN") else msg.get_srcSystem()
            if source != target:
                continue
            out.append(msg)
            latest[kind] = msg
            clock = SIM_CLOCKS.get(kind)
            if clock is not None:
                field, per_s = clock
                t = (msg.wire[msg.layout.number_at[field]] if frame else getattr(msg, field)) / per_s
                if t > self.sim_time_s:
                    self.sim_time_s = t
            elif kind == "STATUSTEXT":
                if msg.id and msg.chunk_seq > 0 and self._text_id == msg.id:
                    self.statustexts[-1] += msg.text  # a long text arrives in chunks sharing an id
                else:
                    self.statustexts.append(msg.text)
                self._text_id = msg.id
            for listener in listeners:
                listener(msg)

    def wait(self, predicate: Callable, timeout_s: float):
        """The first message from now on that matches; the rest of its batch is kept for the next wait."""
        deadline = time.monotonic() + timeout_s
        while True:
            batch, self._leftover = self._leftover, []
            if not batch:
                remaining = deadline - time.monotonic()
                batch = self.pump(max(0.0, min(remaining, 0.05)))
                if not batch and remaining <= 0:
                    return None
            for i, msg in enumerate(batch):
                if predicate(msg):
                    self._leftover = batch[i + 1:]
                    return msg
            if time.monotonic() > deadline:
                return None

    def wait_type(self, kind: str, timeout_s: float, where: Callable | None = None):
        return self.wait(lambda m: m.get_type() == kind and (where is None or where(m)), timeout_s)

    def wait_heartbeat(self, timeout_s: float = 10.0):
        hb = self.wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == self.target_component,
                       timeout_s)
        if hb is None:
            raise GcsError(f"no heartbeat from vehicle {self.target_system} on {self.endpoint} within {timeout_s:g} s")
        return hb

    def wait_sim_time(self, t_s: float, timeout_s: float) -> bool:
        """Wait until timestamped telemetry says the vehicle's clock (sim time) reached t_s."""
        return self.sim_time_s >= t_s or self.wait(lambda m: self.sim_time_s >= t_s, timeout_s) is not None

    # --- commands -------------------------------------------------------------------------------
    def command(self, command: int, params=(0, 0, 0, 0, 0, 0, 0), timeout_s: float = 2.0,
                retries: int = 2) -> CommandResult:
        """COMMAND_LONG with retransmission (confirmation counts up); the MAV_RESULT and the vehicle's reason."""
        p = list(params) + [0] * (7 - len(params))
        mark = len(self.statustexts)
        for attempt in range(retries + 1):
            self.mav.command_long_send(self.target_system, self.target_component, command, attempt, *p)
            ack = self.wait_type("COMMAND_ACK", timeout_s, lambda m: m.command == command)
            if ack is not None:
                return CommandResult(ack.result, "; ".join(self.statustexts[mark:]))
        raise GcsError(f"no COMMAND_ACK for command {command} after {retries + 1} tries")

    def command_int(self, command: int, params=(0, 0, 0, 0), x: int = 0, y: int = 0, z: float = 0.0,
                    frame: int = mavutil.mavlink.MAV_FRAME_GLOBAL, timeout_s: float = 2.0, retries: int = 2) -> CommandResult:
        """COMMAND_INT (positions as degE7 x/y, z in the frame's sense), resent until its COMMAND_ACK."""
        p = list(params) + [0] * (4 - len(params))
        mark = len(self.statustexts)
        for _ in range(retries + 1):
            self.mav.command_int_send(self.target_system, self.target_component, frame, command, 0, 0, *p, x, y, z)
            ack = self.wait_type("COMMAND_ACK", timeout_s, lambda m: m.command == command)
            if ack is not None:
                return CommandResult(ack.result, "; ".join(self.statustexts[mark:]))
        raise GcsError(f"no COMMAND_ACK for command {command} after {retries + 1} tries")

    def set_message_rate(self, msg_id: int, hz: float) -> CommandResult:
        interval = -1 if hz <= 0 else 1e6 / hz
        return self.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, (msg_id, interval))

    def wait_armable(self, timeout_s: float = 5.0) -> bool:
        """Until SYS_STATUS says the pre-arm checks pass (the bit MAVSDK's is_armable reads)."""
        bit = mav.MAV_SYS_STATUS_PREARM_CHECK
        return self.wait(lambda m: m.get_type() == "SYS_STATUS" and m.onboard_control_sensors_health & bit,
                         timeout_s) is not None

    def arm_when_ready(self, timeout_s: float = 10.0, not_before_s: float | None = None,
                       every_s: float | None = None) -> CommandResult:
        """Arm at the first moment the vehicle allows (retrying while its checks refuse, as a pilot would);
        the last refusal, with its reason, when it never does within `timeout_s` of wall time. The attempts come
        every 0.1 s of wall time, or with `not_before_s` and `every_s` at not_before_s + k·every_s of the vehicle's
        sim time (the in-process run's grid: a fast lockstep covers many sim seconds in 0.1 s of wall time)."""
        deadline = time.monotonic() + timeout_s
        attempt_s = not_before_s
        while True:
            if attempt_s is not None and not self.wait_sim_time(attempt_s, max(0.1, deadline - time.monotonic())):
                raise GcsError(f"the vehicle's clock did not reach t={attempt_s:g}s")
            result = self.arm(True)
            if result.accepted or result not in (mav.MAV_RESULT_DENIED, mav.MAV_RESULT_TEMPORARILY_REJECTED) \
                    or time.monotonic() >= deadline:
                return result
            if attempt_s is None:
                self.pump(0.1)
            else:  # the grid's next attempt after the vehicle's clock now
                attempt_s += every_s * max(1, math.ceil((self.sim_time_s - attempt_s) / every_s))

    def arm(self, arm: bool = True) -> CommandResult:
        return self.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, (1 if arm else 0,))

    # --- parameters -------------------------------------------------------------------------------
    def param_set(self, name: str, value: float, timeout_s: float = 2.0, retries: int = 2) -> tuple[float, str | None]:
        """PARAM_SET; returns (echoed value, reason or None). A reason means the value was refused."""
        if len(name) > 16:
            raise GcsError(f"parameter name '{name}' is longer than 16 characters")
        mark = len(self.statustexts)
        for _ in range(retries + 1):
            self.mav.param_set_send(self.target_system, self.target_component, name.encode(), float(value),
                                    mav.MAV_PARAM_TYPE_REAL32)
            echo = self.wait_type("PARAM_VALUE", timeout_s, lambda m: m.param_id == name)
            if echo is not None:
                accepted = (math.isfinite(value) and abs(echo.param_value - value) <= 1e-6 * max(1.0, abs(value)))
                reason = None if accepted else ("; ".join(self.statustexts[mark:]) or "value refused")
                return echo.param_value, reason
            if any(name in t and "unknown" in t for t in self.statustexts[mark:]):
                raise GcsError(f"unknown parameter '{name}'")
        raise GcsError(f"no PARAM_VALUE for '{name}' (unknown parameter?)")

    def param_get(self, name: str, timeout_s: float = 2.0) -> float:
        for _ in range(3):
            self.mav.param_request_read_send(self.target_system, self.target_component, name.encode(), -1)
            msg = self.wait_type("PARAM_VALUE", timeout_s / 3, lambda m: m.param_id == name)
            if msg is not None:
                return msg.param_value
        raise GcsError(f"unknown parameter '{name}'")

    def param_list(self, timeout_s: float = 10.0) -> dict[str, float]:
        self.mav.param_request_list_send(self.target_system, self.target_component)
        values: dict[int, tuple[str, float]] = {}
        count = None
        deadline = time.monotonic() + timeout_s
        last_ask = time.monotonic()
        while time.monotonic() < deadline and (count is None or len(values) < count):
            msg = self.wait_type("PARAM_VALUE", 0.3)
            if msg is not None:
                count = msg.param_count
                values[msg.param_index] = (msg.param_id, msg.param_value)
            elif count is not None and time.monotonic() - last_ask > 0.3:  # fill the gaps one by one
                for i in range(count):
                    if i not in values:
                        self.mav.param_request_read_send(self.target_system, self.target_component, b"", i)
                last_ask = time.monotonic()
        if count is None or len(values) < count:
            raise GcsError(f"parameter download incomplete: {len(values)} of {count}")
        return {name: value for _, (name, value) in sorted(values.items())}
