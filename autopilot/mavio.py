"""Thin MAVLink 2 over UDP: endpoints, a tolerant parser, and the messages pymavlink lacks.

Used by the autopilot, the simulator and the GCS tool alike. Nothing here knows about
control: it moves bytes, counts garbage, and never lets a bad datagram raise.
"""
from __future__ import annotations

import errno
import math
import os
import select
import socket
import struct
import time
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink2
from pymavlink.generator.mavcrc import x25crc

from . import fastlink

mav = mavlink2  # the `common` dialect, MAVLink 2

SIM_COMPONENT_ID = 160  # tri-sim speaks as a peripheral of vehicle 1 on the sim link
SIM_TILT = b"sim_tilt"  # NAMED_VALUE_FLOAT on the sim link: the sim's true servo angle, deg
DATAGRAM_BYTES = 1400  # a batch of messages per datagram stays under a 1500-byte Ethernet MTU
DONTWAIT = getattr(socket, "MSG_DONTWAIT", 0)  # a read or send that never blocks on a blocking socket (not on Windows)
BLOCKING_READ_S = 0.01  # the longest a blocking `recv_first` waits (SO_RCVTIMEO)


class EndpointError(ValueError):
    """An endpoint string that is not `udpin:HOST:PORT` or `udpout:HOST:PORT`."""


@dataclass(frozen=True)
class EndpointSpec:
    mode: str  # "udpin" (bind and answer whoever speaks) or "udpout" (send to a fixed peer)
    host: str
    port: int

    def __str__(self) -> str:
        return f"{self.mode}:{self.host}:{self.port}"


def parse_endpoint(text: str) -> EndpointSpec:
    parts = text.split(":")
    if len(parts) == 2 and parts[0] not in ("udpin", "udpout"):
        parts = ["udpout", *parts]
    if len(parts) != 3 or parts[0] not in ("udpin", "udpout"):
        raise EndpointError(f"bad endpoint '{text}': expected udpin:HOST:PORT or udpout:HOST:PORT")
    try:
        port = int(parts[2])
    except ValueError:
        raise EndpointError(f"bad port in endpoint '{text}'") from None
    if not 0 <= port <= 65535:
        raise EndpointError(f"port out of range in endpoint '{text}'")
    return EndpointSpec(parts[0], parts[1], port)


def parse_hostport(text: str, default_host: str = "127.0.0.1") -> tuple[str, int]:
    host, _, port = text.rpartition(":")
    try:
        number = int(port)
    except ValueError:
        raise EndpointError(f"bad HOST:PORT '{text}'") from None
    if not 0 <= number <= 65535:
        raise EndpointError(f"port out of range in '{text}'")
    return host or default_host, number


class UdpLink:
    """One UDP socket speaking MAVLink 2 with one peer at a time.

    udpin binds and replies to the last sender; udpout sends to a fixed address (and
    binds an ephemeral port). ICMP "port unreachable" from a peer that is not listening
    yet is swallowed: it must never kill the sender (DESIGN §6).

    A udpout link to a peer that answers from the port it was sent to (the sim) may be `connected`: the socket
    then takes that peer's datagrams only, and a send skips the address and the route lookup (3.8 µs against
    sendto's 4.3-5.0 here, on the lockstep's every answer).

    The socket blocks, and every read and send but one says MSG_DONTWAIT: `recv_first(block=True)` waits in the
    read itself, for up to BLOCKING_READ_S. A lockstep daemon waiting for the other's datagram so wakes once,
    in the read, where select() and then a read cost ~4 µs more per wake-up on each side (a bare ping-pong:
    63-73× real time against 50-60×). Where MSG_DONTWAIT is missing the socket is non-blocking and `blocks` False.
    """

    def __init__(self, spec: EndpointSpec, source_system: int, source_component: int,
                 rcvbuf_bytes: int = 4 << 20, connected: bool = False):
        self.spec = spec
        try:  # resolved once, here: an unknown host is a start-up error, not a crash mid-flight
            host = socket.gethostbyname(spec.host)
        except OSError:
            raise EndpointError(f"unknown host '{spec.host}' in endpoint '{spec}'") from None
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf_bytes)
        self.blocks = bool(DONTWAIT)
        if self.blocks:
            self.sock.setblocking(True)
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVTIMEO,
                                 struct.pack("ll", 0, round(BLOCKING_READ_S * 1e6)))
        else:
            self.sock.setblocking(False)
        if spec.mode == "udpin":  # no SO_REUSEADDR: a port in use is an error, not two listeners sharing its datagrams
            try:
                self.sock.bind((host, spec.port))
            except OSError as exc:
                self.sock.close()
                raise EndpointError(f"cannot listen on {spec.host}:{spec.port}: {exc.strerror}") from None
            self.peer: tuple[str, int] | None = None
        else:
            self.sock.bind(("127.0.0.1" if host.startswith("127.") else "0.0.0.0", 0))
            self.peer = (host, spec.port)
        self._connected = connected and spec.mode == "udpout"
        if self._connected:
            self.sock.connect(self.peer)
        self.mav = mav.MAVLink(None, srcSystem=source_system, srcComponent=source_component)
        self.mav.robust_parsing = True
        self.parsers: dict[tuple[str, int], mav.MAVLink] = {}
        self.bad_datagrams = 0
        self.received = 0
        self.sent = 0
        self.signing_key: bytes | None = None
        self._held, self._held_since = b"", 0.0  # `send_batch(hold=True)`'s last datagram, not sent yet

    @property
    def local_address(self) -> tuple[str, int]:
        return self.sock.getsockname()

    def enable_signing(self, key: bytes) -> None:
        """Sign what we send; verify what we receive (unsigned is parsed, flagged `_signed = False`)."""
        self.signing_key = key
        self._setup_signing(self.mav)
        for parser in self.parsers.values():
            self._setup_signing(parser)

    def _setup_signing(self, m) -> None:
        m.signing.secret_key = self.signing_key
        m.signing.sign_outgoing = True
        m.signing.link_id = 0
        m.signing.allow_unsigned_callback = lambda _mav, _msgid: True
        m.signing.timestamp = int((time.time() - 1420070400) * 100000)  # 10 µs since 2015 (spec)

    def fileno(self) -> int:
        return self.sock.fileno()

    def send(self, msg) -> None:
        """Pack with this link's sequence number (counted up per message, as pymavlink's MAVLink.send does)
        and its signing state: pymavlink's messages and the hand-packed `HandPacked` ones alike."""
        if self.peer is None:
            return
        self.send_bytes(self._counted(fastlink.pack_message(self.mav, msg)))

    def _counted(self, frame: bytes) -> bytes:
        """A frame just packed at this link's sequence number, which then counts on: one number per message."""
        self.take_seq(1)
        return frame

    def take_seq(self, count: int) -> int:
        """The sequence number for the next `count` frames, packed elsewhere (compiled code); the link counts
        on past them."""
        seq = self.mav.seq
        self.mav.seq = (seq + count) % 256
        return seq

    def frame(self, layout: "fastlink.Layout", values) -> bytes:
        """One frame of `layout` at this link's sequence number, `values` in its constructor's order (to send
        with others in one datagram)."""
        return self._counted(layout.pack(self.mav, values))

    def frame_wire(self, layout: "fastlink.Layout", fields) -> bytes:
        """`frame` with the fields in wire order (`Layout.unpack`'s): the 2 ms step's messages."""
        return self._counted(layout.pack_wire(self.mav, fields))

    def send_batch(self, msgs, framed: bytes = b"", hold: bool = False) -> None:
        """Several messages in as few datagrams as fit in DATAGRAM_BYTES each, as PX4's mavlink module fills its
        network buffer: one system call per batch instead of one per message. Only for a reader that parses
        every frame of a datagram (tri-gcs, QGroundControl, MAVSDK): mavutil returns one message per datagram
        it reads, so at lockstep speed batches pile up in it. `framed`: frames packed elsewhere at this link's
        sequence numbers (the compiled streams', a few hundred bytes), which lead the first datagram.

        `hold`: the last datagram, not full, waits for the next batch to fill it (`flush_held` sends it when it
        is old, any other send on the link first): a Python reader pays ~100 µs a datagram in wake-up, system
        calls and cold caches, about what ten messages in it cost, and a fast lockstep's 100 Hz streams fill a
        datagram in three ticks."""
        if self.peer is None:
            return
        batch, self._held = self._held, b""
        fresh = not batch  # the batch holds nothing older than now
        for data in (framed, *(self._counted(fastlink.pack_message(self.mav, msg)) for msg in msgs)):
            if batch and len(batch) + len(data) > DATAGRAM_BYTES:
                self._send(batch)
                batch, fresh = b"", True
            batch += data
        if batch and hold:
            self._held = batch
            if fresh:
                self._held_since = time.monotonic()
        elif batch:
            self._send(batch)

    def flush_held(self, now_s: float, older_than_s: float = 0.0) -> None:
        """Send what `send_batch` holds back once its oldest frame has waited older_than_s (monotonic clock)."""
        if self._held and now_s - self._held_since >= older_than_s:
            self._send_held()

    def _send_held(self) -> None:
        held, self._held = self._held, b""
        self._send(held)

    def send_fast(self, layout: "fastlink.Layout", fields) -> None:
        """A message of the 2 ms step (`fastlink`'s layouts), its fields in wire order (`Layout.unpack`'s)."""
        if self.peer is None:
            return
        self.send_bytes(self.frame_wire(layout, fields))

    def send_bytes(self, data: bytes) -> None:
        if self.peer is None:
            return
        if self._held:  # what `send_batch` holds goes first: the frames leave in the order of their numbers
            self._send_held()
        self._send(data)

    def _send(self, data: bytes) -> None:
        try:
            if self._connected:
                self.sock.send(data, DONTWAIT)
            else:
                self.sock.sendto(data, DONTWAIT, self.peer)
            self.sent += 1
        except OSError as exc:  # ECONNREFUSED from ICMP, buffer full: drop, never die
            if exc.errno not in (errno.ECONNREFUSED, errno.ENOBUFS, errno.EAGAIN, errno.EHOSTUNREACH,
                                 errno.ENETUNREACH):
                raise

    def recv(self, max_datagrams: int = 256, hot: dict | None = None):
        """The messages waiting now (non-blocking), in order; garbage is counted, never raised. A generator:
        a datagram's well-formed frames are decoded one by one as the reader takes them, so a reader can act
        on the first (HIL_SENSOR, the control step) before the rest of its datagram is decoded.

        `hot` maps the 2 ms step's message ids to (layout, handler): such a frame goes to its handler as its
        fields in wire order (`Layout.unpack`), in its place in the stream, with no message object made.
        What pymavlink's parser takes (anything unusual) is yielded as messages, hot ids included."""
        for _ in range(max_datagrams):
            try:
                data, addr = self.sock.recvfrom(65535, DONTWAIT)
            except (BlockingIOError, InterruptedError):
                return
            except ConnectionRefusedError:
                continue
            yield from self.messages(data, addr, hot)

    def recv_first(self, buffer, take, hot: dict | None = None, block: bool = False):
        """One waiting datagram (non-blocking), read into `buffer` (a uint8 array) and offered to
        `take(size, sender)`, a compiled reader of the 2 ms step's datagram: when it took the datagram (True),
        nothing more (); else its messages, as `recv` yields them. None when no datagram was waiting. An unsigned
        link only. `block`: wait for one for up to BLOCKING_READ_S, where the link `blocks`."""
        flags = 0 if block and self.blocks else DONTWAIT
        while True:
            try:
                size, addr = self.sock.recvfrom_into(buffer, 0, flags)
                break
            except (BlockingIOError, InterruptedError):
                return None
            except ConnectionRefusedError:
                continue
        if take(size, addr):
            return ()
        return self.messages(buffer[:size].tobytes(), addr, hot)

    def messages(self, data: bytes, addr, hot: dict | None = None):
        """One received datagram's messages, as `recv` yields them."""
        parser = self.parsers.get(addr)
        if parser is None:
            parser = mav.MAVLink(None, srcSystem=self.mav.srcSystem, srcComponent=self.mav.srcComponent)
            parser.robust_parsing = True
            if self.signing_key is not None:
                self._setup_signing(parser)
            self.parsers[addr] = parser
        frames = fastlink.split_datagram(data) if self.signing_key is None else None
        if frames is not None:
            self.heard(addr, len(frames))
            for frame, header in frames:
                if hot is not None:
                    taker = hot.get(header[7] | header[8] << 16)
                    if taker is not None:
                        taker[1](taker[0].unpack(frame[fastlink.HEADER_LEN:-fastlink.CRC_LEN]))
                        continue
                try:
                    msg = fastlink.decode_frame(frame, header)
                except Exception:  # a checked frame pymavlink's constructor still refuses: dropped, counted
                    self.bad_datagrams += 1
                    continue
                msg._addr = addr
                yield msg
            return
        try:  # anything but well-formed unsigned frames of known messages: pymavlink's robust parser
            msgs = parser.parse_buffer(data) or []
        except Exception:  # robust_parsing covers framing; this covers anything pymavlink missed
            msgs = []
            parser.buf = bytearray()
            parser.buf_index = 0
        good = [m for m in msgs if m.get_type() != "BAD_DATA" and not m.get_type().startswith("UNKNOWN")]
        if len(good) != len(msgs) or not msgs:
            self.bad_datagrams += 1
        if good:
            self.heard(addr, len(good))
            for m in good:
                m._addr = addr
                yield m

    def heard(self, addr, count: int) -> None:
        """Good messages from `addr`: a udpin link answers whoever spoke last."""
        if self.spec.mode == "udpin":
            self.peer = addr
        self.received += count

    def close(self) -> None:
        if self._held:  # held only while there is a peer (`send_batch`)
            self._send_held()
        self.sock.close()


def statustext_messages(text: str, severity: int, text_id: int) -> list:
    """STATUSTEXT for any length: over 50 bytes it goes out in chunks sharing `text_id`
    (MAVLink 2 STATUSTEXT.id/chunk_seq), so a refusal reaches the user whole."""
    data = text.encode()
    if len(data) <= 50:
        return [mav.MAVLink_statustext_message(severity, data)]
    chunks = [data[i:i + 50] for i in range(0, len(data), 50)]
    return [mav.MAVLink_statustext_message(severity, chunk, text_id, seq) for seq, chunk in enumerate(chunks)]


def clamp_int16(x: float) -> int:
    """A scaled MAVLink int16 field (velocities in cm/s), saturated instead of overflowing the packer."""
    return max(-32768, min(32767, int(round(x))))


def safe_int(value: float, default: int = -1) -> int:
    """int() of a MAVLink float parameter; NaN, inf or absurd values become `default` instead of raising."""
    return int(value) if math.isfinite(value) and abs(value) < 2**31 else default


class SpinWait:
    """select() that first polls for up to spin_s while a core is free for it. In lockstep the answer usually
    comes within a few hundred µs, and waking a blocked process costs about as much again; but when a third
    busy process shares the cores (a GCS logging at 100 Hz or more), polling takes the core the answer needs.
    So every CHECK_EVERY waits it reads how many tasks are runnable (Linux's /proc/loadavg, the poller itself
    included) and polls only while they fit on the cores; elsewhere it polls as asked. A logger is runnable
    only part of the time, so it judges by the last LOOKS looks: it polls while at most one found the cores
    taken (a moment's kernel thread is not a logger)."""

    __slots__ = ("spin_s", "_cores", "_waits", "_polling", "_loadavg", "_taken")

    CHECK_EVERY = 64
    LOOKS = 8

    def __init__(self, spin_s: float = 0.0):
        self.spin_s = spin_s
        self._cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
        self._waits = 0
        self._polling = spin_s > 0.0
        self._taken = 0  # one bit per look, the newest lowest: 1 where it found more tasks runnable than cores
        self._loadavg = None
        if self._polling:
            try:
                self._loadavg = open("/proc/loadavg", "rb", buffering=0)
            except OSError:
                pass

    def wait(self, socks: list, timeout_s: float) -> list:
        if self._polls():
            end = time.perf_counter() + min(self.spin_s, timeout_s)
            while True:
                readable = select.select(socks, [], [], 0)[0]
                if readable or time.perf_counter() >= end:
                    break
            if readable:
                return readable
            timeout_s -= self.spin_s
        return select.select(socks, [], [], max(0.0, timeout_s))[0]

    def read(self, read, timeout_s: float) -> tuple:
        """`read()`, a non-blocking read of one socket (None when nothing was waiting), tried in the spin `wait`
        would poll select in, for up to spin_s: a datagram that arrives is read at once, with no select between.
        (Its result, or None when the spin ended without one or did not spin; what is left of timeout_s, to wait
        in select for.)"""
        if not self._polls():
            return None, timeout_s
        start = time.perf_counter()
        end = start + min(self.spin_s, timeout_s)
        while True:
            got = read()
            now = time.perf_counter()
            if got is not None or now >= end:
                return got, timeout_s - (now - start)

    def _polls(self) -> bool:
        """Whether to poll before blocking, judged every CHECK_EVERY waits (the class docstring)."""
        if self._loadavg is not None:
            self._waits += 1
            if self._waits >= self.CHECK_EVERY:
                self._waits = 0
                taken = self._runnable() > self._cores
                self._taken = (self._taken << 1 | taken) & ((1 << self.LOOKS) - 1)
                self._polling = self._taken.bit_count() <= 1
        return self._polling

    def _runnable(self) -> int:
        """The tasks runnable now (the fourth field of /proc/loadavg: 'running/total')."""
        try:
            self._loadavg.seek(0)
            return int(self._loadavg.read(128).split()[3].split(b"/")[0])
        except (OSError, ValueError, IndexError):
            return 0


# --- messages pymavlink 2.4.50's `common` dialect lacks, packed by hand -------------------------------
_TYPES = {"char": ("c", 1), "uint8_t": ("B", 1), "int8_t": ("b", 1), "uint16_t": ("H", 2), "int16_t": ("h", 2),
          "uint32_t": ("I", 4), "int32_t": ("i", 4), "float": ("f", 4), "uint64_t": ("Q", 8), "int64_t": ("q", 8),
          "double": ("d", 8)}


@dataclass(frozen=True)
class Field:
    """One <field> of a message definition: its base type, name, array length (0: not an array) and
    whether it comes after <extensions/>."""

    type: str
    name: str
    array_length: int = 0
    extension: bool = False

    @property
    def code(self) -> str:
        code, size = _TYPES[self.type]
        if not self.array_length:
            return code
        return f"{self.array_length}s" if size == 1 else f"{self.array_length}{code}"  # byte arrays as bytes


def crc_extra(name: str, wire_fields) -> int:
    """pymavlink's generator (mavparse.message_checksum): x25 over "NAME " and, for each field before the
    extensions in wire order, "type name " (+ the array length as one byte), folded to 8 bits."""
    crc = x25crc()
    crc.accumulate(name + " ")
    for f in wire_fields:
        if f.extension:
            break
        crc.accumulate(f.type + " ")
        crc.accumulate(f.name + " ")
        if f.array_length:
            crc.accumulate(bytes([f.array_length]))
    return (crc.crc & 0xFF) ^ (crc.crc >> 8)


class MessageDef:
    """A message definition as in the MAVLink XML (fields in XML order), laid out as the generator does:
    wire order sorts the base fields by type size, largest first (stable), extensions follow unsorted."""

    def __init__(self, msg_id: int, name: str, fields: list[Field]):
        self.id = msg_id
        self.name = name
        self.fields = tuple(fields)
        base = [f for f in fields if not f.extension]
        self.wire_fields = tuple(sorted(base, key=lambda f: _TYPES[f.type][1], reverse=True)) + \
            tuple(f for f in fields if f.extension)
        self.crc_extra = crc_extra(name, self.wire_fields)
        self.struct = struct.Struct("<" + "".join(f.code for f in self.wire_fields))

    def payload(self, values: dict) -> bytes:
        """The untruncated payload; missing fields are zero, strings are encoded."""
        out = []
        for f in self.wire_fields:
            v = values.get(f.name, 0)
            if f.array_length and _TYPES[f.type][1] == 1:
                out.append(v.encode() if isinstance(v, str) else bytes(v or b""))
            elif f.array_length:
                out.extend(list(v or ()) + [0] * (f.array_length - len(v or ())))
            else:
                out.append(v)
        return self.struct.pack(*out)

    def unpack(self, payload: bytes) -> dict:
        """Field values of a (possibly truncated) MAVLink 2 payload; char arrays as str up to the first NUL."""
        data = bytes(payload[:self.struct.size]) + bytes(max(0, self.struct.size - len(payload)))
        flat = list(self.struct.unpack(data))
        values = {}
        for f in self.wire_fields:
            if f.array_length and _TYPES[f.type][1] == 1:
                raw = flat.pop(0)
                values[f.name] = raw.split(b"\0", 1)[0].decode("ascii", "replace") if f.type == "char" else raw
            elif f.array_length:
                values[f.name] = [flat.pop(0) for _ in range(f.array_length)]
            else:
                values[f.name] = flat.pop(0)
        return values

    def message(self, **values) -> HandPacked:
        return HandPacked(self, values)

    def decode_frame(self, frame: bytes) -> HandPacked:
        """A received MAVLink 2 frame of this message (e.g. `get_msgbuf()` of pymavlink's UNKNOWN_<id>):
        header and CRC checked, the signature (if any) left alone. ValueError when it is not one."""
        frame = bytes(frame)
        if len(frame) < 12 or frame[0] != 0xFD:
            raise ValueError("not a MAVLink 2 frame")
        length, incompat, compat, seq, sysid, compid = frame[1:7]
        msg_id = frame[7] | frame[8] << 8 | frame[9] << 16
        if msg_id != self.id:
            raise ValueError(f"message id {msg_id}, not {self.id} ({self.name})")
        signed = bool(incompat & mav.MAVLINK_IFLAG_SIGNED)
        if len(frame) != 12 + length + (13 if signed else 0):
            raise ValueError(f"frame of {len(frame)} bytes for a payload of {length}")
        crc = fastlink.frame_crc(frame[1:10 + length], self.crc_extra)
        if crc != struct.unpack("<H", frame[10 + length:12 + length])[0]:
            raise ValueError(f"{self.name}: bad CRC (crc_extra {self.crc_extra})")
        msg = HandPacked(self, self.unpack(frame[10:10 + length]))
        msg._header = mav.MAVLink_header(msg_id, incompat_flags=incompat, compat_flags=compat, mlen=length,
                                          seq=seq, srcSystem=sysid, srcComponent=compid)
        msg._msgbuf = bytearray(frame)
        msg._signed = signed
        return msg


class HandPacked(mav.MAVLink_message):
    """A message of a `MessageDef`, framed by pymavlink's own `_pack`: the link's sequence number, MAVLink 2
    payload truncation and signing apply as to every other message (send it with `UdpLink.send`)."""

    def __init__(self, definition: MessageDef, values: dict):
        super().__init__(definition.id, definition.name)
        self.definition = definition
        self._fieldnames = [f.name for f in definition.fields]
        for f in definition.fields:
            setattr(self, f.name, values.get(f.name, 0))

    def pack(self, mav_, force_mavlink1: bool = False) -> bytes:
        if force_mavlink1:
            raise ValueError(f"{self.definition.name} (#{self.definition.id}) needs MAVLink 2")
        values = {name: getattr(self, name) for name in self._fieldnames}
        return self._pack(mav_, self.definition.crc_extra, self.definition.payload(values))


PROTOCOL_VERSION = MessageDef(300, "PROTOCOL_VERSION", [  # QGroundControl asks for it; crc_extra 217
    Field("uint16_t", "version"), Field("uint16_t", "min_version"), Field("uint16_t", "max_version"),
    Field("uint8_t", "spec_version_hash", 8), Field("uint8_t", "library_version_hash", 8)])


def protocol_version_message(version: int = 200, min_version: int = 100, max_version: int = 200) -> HandPacked:
    return PROTOCOL_VERSION.message(version=version, min_version=min_version, max_version=max_version)
