"""Thin MAVLink 2 over UDP: endpoints, a tolerant parser, and the messages pymavlink lacks.

Used by the autopilot, the simulator and the GCS tool alike. Nothing here knows about
control: it moves bytes, counts garbage, and never lets a bad datagram raise.
"""
from __future__ import annotations

import errno
import math
import select
import socket
import struct
import time
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink2
from pymavlink.generator.mavcrc import x25crc

mav = mavlink2  # the `common` dialect, MAVLink 2

SIM_COMPONENT_ID = 160  # tri-sim speaks as a peripheral of vehicle 1 on the sim link
PROTOCOL_VERSION_ID = 300  # not in pymavlink 2.4.50's dialects (#300); crc_extra 217
PROTOCOL_VERSION_CRC_EXTRA = 217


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
    """

    def __init__(self, spec: EndpointSpec, source_system: int, source_component: int,
                 rcvbuf_bytes: int = 4 << 20):
        self.spec = spec
        try:  # resolved once, here: an unknown host is a start-up error, not a crash mid-flight
            host = socket.gethostbyname(spec.host)
        except OSError:
            raise EndpointError(f"unknown host '{spec.host}' in endpoint '{spec}'") from None
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf_bytes)
        self.sock.setblocking(False)
        if spec.mode == "udpin":
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                self.sock.bind((host, spec.port))
            except OSError as exc:
                self.sock.close()
                raise EndpointError(f"cannot listen on {spec.host}:{spec.port}: {exc.strerror}") from None
            self.peer: tuple[str, int] | None = None
        else:
            self.sock.bind(("127.0.0.1" if host.startswith("127.") else "0.0.0.0", 0))
            self.peer = (host, spec.port)
        self.mav = mav.MAVLink(None, srcSystem=source_system, srcComponent=source_component)
        self.mav.robust_parsing = True
        self.parsers: dict[tuple[str, int], mav.MAVLink] = {}
        self.bad_datagrams = 0
        self.received = 0
        self.sent = 0
        self.signing_key: bytes | None = None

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
        if self.peer is None:
            return
        self.send_bytes(msg.pack(self.mav))

    def send_bytes(self, data: bytes) -> None:
        if self.peer is None:
            return
        try:
            self.sock.sendto(data, self.peer)
            self.sent += 1
        except OSError as exc:  # ECONNREFUSED from ICMP, buffer full: drop, never die
            if exc.errno not in (errno.ECONNREFUSED, errno.ENOBUFS, errno.EAGAIN, errno.EHOSTUNREACH,
                                 errno.ENETUNREACH):
                raise

    def recv(self, max_datagrams: int = 256) -> list:
        """All messages waiting now (non-blocking); garbage is counted, never raised."""
        out = []
        for _ in range(max_datagrams):
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except ConnectionRefusedError:
                continue
            parser = self.parsers.get(addr)
            if parser is None:
                parser = mav.MAVLink(None, srcSystem=self.mav.srcSystem, srcComponent=self.mav.srcComponent)
                parser.robust_parsing = True
                if self.signing_key is not None:
                    self._setup_signing(parser)
                self.parsers[addr] = parser
            try:
                msgs = parser.parse_buffer(data) or []
            except Exception:  # robust_parsing covers framing; this covers anything pymavlink missed
                msgs = []
                parser.buf = bytearray()
                parser.buf_index = 0
            good = [m for m in msgs if m.get_type() != "BAD_DATA" and not m.get_type().startswith("UNKNOWN")]
            if len(good) != len(msgs) or not msgs:
                self.bad_datagrams += 1
            if good:
                if self.spec.mode == "udpin":
                    self.peer = addr
                self.received += len(good)
                for m in good:
                    m._addr = addr
                out.extend(good)
        return out

    def close(self) -> None:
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


def wait_readable(socks: list, timeout_s: float, spin_s: float = 0.0) -> list:
    """select() that first polls for up to spin_s: in lockstep the answer usually comes within
    a few hundred µs, and waking a blocked process costs about as much again."""
    if spin_s > 0.0:
        end = time.perf_counter() + min(spin_s, timeout_s)
        while True:
            readable = select.select(socks, [], [], 0)[0]
            if readable or time.perf_counter() >= end:
                break
        if readable:
            return readable
        timeout_s -= spin_s
    return select.select(socks, [], [], max(0.0, timeout_s))[0]


def protocol_version_bytes(link: UdpLink, version: int = 200, min_version: int = 100,
                           max_version: int = 200) -> bytes:
    """PROTOCOL_VERSION (300) packed by hand: pymavlink 2.4.50 lacks it, QGroundControl asks for it."""
    payload = struct.pack("<HHH8s8s", version, min_version, max_version, bytes(8), bytes(8))
    payload = payload.rstrip(b"\x00") or b"\x00"  # MAVLink 2 payload truncation
    m = link.mav
    seq = m.seq
    m.seq = (m.seq + 1) % 256
    header = struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0, 0, seq, m.srcSystem, m.srcComponent,
                         PROTOCOL_VERSION_ID & 0xFFFF, PROTOCOL_VERSION_ID >> 16)
    crc = x25crc(header[1:] + payload + bytes([PROTOCOL_VERSION_CRC_EXTRA]))
    return header + payload + struct.pack("<H", crc.crc)
