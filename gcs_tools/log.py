"""Telemetry logs: MCAP (Foxglove) with one JSON topic per MAVLink message, and a .tlog.

The MCAP writer flushes a chunk every `flush_s` seconds, so a logger killed with SIGKILL
leaves a file that `read_mcap` opens with everything but the last moments. A lockstep run that needs its MCAP
only afterwards records the .tlog alone (`TlogRecorder`, a fraction of the cost while the daemons run) and
makes the MCAP from it when the run is over (`mcap_from_tlog`): the same messages, JSON and log times.
"""
from __future__ import annotations

import json
import math
import operator
import struct
import time
from pathlib import Path

import foxglove
import orjson
from foxglove.mcap import MCAPCompression, MCAPWriteOptions
from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader

from autopilot import fastlink

from .connection import GcsClient, GcsError, mav

# 100 Hz per stream: at 5x real time the logger then parses ~5000 messages per wall second, which one
# core keeps up with while the sim and the autopilot share the other (2-core CI machine).
LOG_RATE_HZ = 100.0
LOG_STREAMS = (mav.MAVLINK_MSG_ID_ATTITUDE, mav.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, mav.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT,
               mav.MAVLINK_MSG_ID_DEBUG_VECT, mav.MAVLINK_MSG_ID_ATTITUDE_TARGET,
               mav.MAVLINK_MSG_ID_HIL_STATE_QUATERNION)
QUIET_STREAMS = (mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,)
_JSON_TYPES = {"float": "number", "double": "number", "char": "string"}


def _json_schema(cls, kind: str) -> dict:
    """The JSON schema of a message class (or of a message: its class's attributes)."""
    props = {}
    for name, ftype, length in zip(cls.fieldnames, cls.fieldtypes, cls.array_lengths):
        base = _JSON_TYPES.get(ftype, "integer")
        if length and ftype != "char":
            props[name] = {"type": "array", "items": {"type": base}}
        else:
            props[name] = {"type": base}
    props["mavpackettype"] = {"type": "string"}
    return {"type": "object", "title": kind, "properties": props}


def json_safe(value):
    """A value as JSON can carry it: non-finite floats as null, tuples as lists, bytes as text, a payload
    pymavlink could not decode as its byte values."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if isinstance(value, bytes):
        return value.decode(errors="replace")
    if isinstance(value, bytearray):  # the payload of a message pymavlink does not know (UNKNOWN_n, BAD_DATA)
        return list(value)
    return value


class _JsonFormat:
    """One message class's JSON from its fields in wire order (`fastlink.Layout.unpack`'s, which a received `Frame`
    has without a message made): the dict `msg.to_dict()` makes, written by orjson (a third of the time json.dumps
    takes; the same values, a NaN or infinity as null). None where a value is of the wrong type (a text that is
    not bytes): the caller's general path says what JSON can."""

    def __init__(self, layout: fastlink.Layout):
        cls = layout.cls
        self.layout = layout
        self._keys = ("mavpackettype", *cls.fieldnames)
        self._name = cls.msgname
        self._in_order = _picker([s for s, _ in layout.slots])  # each field's first value, constructor order
        self._arrays = [(i, s, s + n) for i, ((s, n), ftype) in enumerate(zip(layout.slots, cls.fieldtypes))
                        if n > 1 and ftype != "char"]
        self._texts = [(i, s) for i, ((s, _), ftype) in enumerate(zip(layout.slots, cls.fieldtypes)) if ftype == "char"]
        self._decoded: dict[bytes, str] = {}  # raw char field -> its text

    def __call__(self, wire) -> bytes | None:
        values = self._in_order(wire)
        if self._arrays or self._texts:
            values = list(values)
            for i, start, end in self._arrays:
                values[i] = wire[start:end]
            for i, s in self._texts:
                raw = wire[s]
                if not isinstance(raw, bytes):
                    return None
                text = self._decoded.get(raw)
                if text is None:
                    text = _text(raw)
                    if len(raw) <= 16 and len(self._decoded) < 256:  # the short ones that recur (the names)
                        self._decoded[raw] = text
                values[i] = text
        try:
            return orjson.dumps(dict(zip(self._keys, (self._name, *values))))
        except TypeError:  # not numbers where the dialect has them
            return None


def _text(raw: bytes) -> str:
    """A char field as pymavlink decodes it: trailing NULs cut, the text up to the first NUL."""
    return raw.rstrip(b"\x00").split(b"\x00", 1)[0].decode("ascii", errors="replace")


def _picker(indices: list[int]):
    """A function giving the values at `indices` of a tuple, as a tuple (operator.itemgetter's, for any count)."""
    if len(indices) > 1:
        return operator.itemgetter(*indices)
    return (lambda values, _i=indices[0]: (values[_i],)) if indices else (lambda values: ())


def prepare(client: GcsClient, rate_hz: float = LOG_RATE_HZ) -> None:
    """Streams the report needs, at rate_hz; the ones it does not need, off. (Here, not in `scenario`: `tri-gcs log`
    then starts without the flight stack's imports.)"""
    for msg_id in LOG_STREAMS:
        if client.set_message_rate(msg_id, rate_hz) != mav.MAV_RESULT_ACCEPTED:
            raise GcsError(f"autopilot refused to stream message {msg_id}")
    for msg_id in QUIET_STREAMS:
        client.set_message_rate(msg_id, 0)


class TlogRecorder:
    """A GcsClient batch listener that writes every message's frame to a .tlog, each after its 8-byte receive time
    (µs since the epoch, big-endian: the format MAVProxy, QGroundControl and MAVExplorer read), and nothing else.
    Flushed every `flush_s` seconds, so a killed process leaves a file `read_tlog` reads up to its last moments."""

    def __init__(self, tlog_path: str | Path, flush_s: float = 1.0):
        self.tlog_path = Path(tlog_path)
        self.tlog_path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.tlog_path, "wb")
        self.flush_s = flush_s
        self._last_flush = time.monotonic()
        self.count = 0

    def log_batch(self, msgs, now_ns: int | None = None) -> None:
        """The messages of one datagram, stamped with one receive time (now, unless given)."""
        if self._file.closed or not msgs:
            return
        frame_type = fastlink.Frame
        self.write_frames([m.frame if type(m) is frame_type else bytes(m.get_msgbuf()) for m in msgs],
                          time.time_ns() if now_ns is None else now_ns)

    def write_frames(self, frames: list[bytes], now_ns: int) -> None:
        stamp = struct.pack(">Q", now_ns // 1000)
        self._file.write(stamp + stamp.join(frames))
        self.count += len(frames)
        if time.monotonic() - self._last_flush >= self.flush_s:
            self.flush()

    def flush(self) -> None:
        if not self._file.closed:
            self._file.flush()
        self._last_flush = time.monotonic()

    def close(self) -> None:
        self._file.close()


TLOG_STAMP_US = (946_684_800_000_000, 4_102_444_800_000_000)  # 2000..2100: a record's stamp when resynchronising


def read_tlog(path: str | Path, skipped: list | None = None):
    """A .tlog's frames as (receive time µs, [frame, ...]) per run of consecutive frames stamped alike, MAVLink 1 and
    2 (signed too). Bytes that are not a record (a corrupt stretch, a file that is not a .tlog, a truncated last
    record) are passed over to the next record that is, (offset, byte count) of each such stretch to `skipped`."""
    return _tlog_records(Path(path).read_bytes(), skipped)


def _tlog_records(data: bytes, skipped: list | None):
    at, size = 0, len(data)
    stamp_us, frames, lost_at = None, [], None  # lost_at: where the bytes that are not records began
    while at + 8 + 3 <= size:  # a stamp and the first three bytes of a frame's header
        end = _record_end(data, at, resynchronising=lost_at is not None)
        if end is None:
            lost_at = at if lost_at is None else lost_at
            at += 1
            continue
        if lost_at is not None and skipped is not None:
            skipped.append((lost_at, at - lost_at))
        lost_at = None
        stamp = int.from_bytes(data[at:at + 8], "big")
        if stamp != stamp_us and frames:
            yield stamp_us, frames
            frames = []
        stamp_us = stamp
        frames.append(data[at + 8:end])
        at = end
    if frames:
        yield stamp_us, frames
    lost_at = at if lost_at is None else lost_at
    if lost_at < size and skipped is not None:
        skipped.append((lost_at, size - lost_at))


def _record_end(data: bytes, at: int, resynchronising: bool) -> int | None:
    """Where the record (stamp, frame) at `at` ends; None where it is not one or runs past the data. While
    resynchronising after bytes that were not, its stamp must be plausible too (`TLOG_STAMP_US`)."""
    start = at + 8
    magic, length = data[start], data[start + 1]
    if magic == 0xFD:
        end = start + 12 + length + (13 if data[start + 2] & 0x01 else 0)  # header 10, CRC 2, signature 13
    elif magic == 0xFE:
        end = start + 8 + length  # header 6, CRC 2
    else:
        return None
    if resynchronising and not TLOG_STAMP_US[0] <= int.from_bytes(data[at:start], "big") < TLOG_STAMP_US[1]:
        return None
    return end if end <= len(data) else None


def mcap_from_tlog(tlog_path: str | Path, mcap_path: str | Path, skipped: list | None = None) -> int:
    """Write the MCAP of a .tlog: every frame's message, read as the client reads a datagram, its receive time as
    the log time. For a .tlog a `TlogRecorder` or `tri-gcs log` wrote, the file the live `TelemetryLogger` writes
    (log times to the µs); another tool's may hold its own messages too (a GCS's outgoing ones), written alike.
    What could not be read goes to `skipped` (`read_tlog`). Returns the number of messages."""
    records = read_tlog(tlog_path, skipped)  # the file read before the MCAP is opened (it may be the same file)
    logger = TelemetryLogger(mcap_path)
    parser = mav.MAVLink(None)
    parser.robust_parsing = True
    try:
        for stamp_us, frames in records:
            data = b"".join(frames)
            msgs = fastlink.frames_of_datagram(data)
            if msgs is None:  # signed, MAVLink 1, outside the dialect: pymavlink's parser, as the client's fallback
                msgs = [m for m in parser.parse_buffer(data) or [] if m.get_type() != "BAD_DATA"]
            logger.log_batch(msgs, stamp_us * 1000)
    finally:
        logger.close()
    return logger.count


class TelemetryLogger:
    """A GcsClient listener (`log_batch` as a batch listener, the cheaper): every message to MCAP (and raw to .tlog).

    The MCAP is written by foxglove-sdk's native writer (zstd chunks, one JSON topic per message type), the
    same file `mcap`'s pure-Python writer made at under a third of the cost a message (issue 12); `read_mcap` and
    the reports read it with the `mcap` package."""

    def __init__(self, mcap_path: str | Path, tlog_path: str | Path | None = None, flush_s: float = 1.0):
        self.mcap_path = Path(mcap_path)
        self.mcap_path.parent.mkdir(parents=True, exist_ok=True)
        self._context = foxglove.Context()  # this log's channels only, whatever else the process logs
        self._writer = foxglove.open_mcap(self.mcap_path, allow_overwrite=True, context=self._context,
                                          writer_options=MCAPWriteOptions(compression=MCAPCompression.Zstd,
                                                                          chunk_size=4 << 20, compression_threads=0,
                                                                          profile=""))
        self._channels: dict[str, object] = {}  # per message type: its channel's `log`
        self._formats: dict[type, _JsonFormat | None] = {}  # per message class
        self._routes: dict[fastlink.Layout, tuple] = {}  # per received frame's layout: (its channel's log, format)
        self._tlog = TlogRecorder(tlog_path, flush_s=math.inf) if tlog_path else None  # flushed with the MCAP
        self.flush_s = flush_s
        self._last_flush = time.monotonic()
        self.count = 0
        self._closed = False

    def _channel(self, kind: str, msg):
        log = self._channels.get(kind)
        if log is None:
            cls = msg.layout.cls if isinstance(msg, fastlink.Frame) else msg
            schema = foxglove.Schema(name=kind, encoding="jsonschema",
                                     data=json.dumps(_json_schema(cls, kind)).encode())
            channel = foxglove.Channel(f"/mavlink/{kind}", message_encoding="json", schema=schema,
                                       context=self._context)
            log = self._channels[kind] = channel.base.log
        return log

    def __call__(self, msg) -> None:
        """A `GcsClient` listener: one message."""
        self.log_batch((msg,))

    def log_batch(self, msgs, now_ns: int | None = None) -> None:
        """A `GcsClient` batch listener: the messages of one datagram, stamped with one receive time (now, unless
        given)."""
        if self._closed:
            return
        if now_ns is None:
            now_ns = time.time_ns()
        routes, frames, frame_type = self._routes, [], fastlink.Frame
        for msg in msgs:
            if type(msg) is frame_type:  # nearly every message: its channel and format in one look-up
                route = routes.get(msg.layout)
                if route is None:
                    route = routes[msg.layout] = (self._channel(msg.get_type(), msg),
                                                  self._format(msg.layout.cls, msg.layout))
                log, fast = route
                data = fast(msg.wire) if fast is not None else None
                log(data if data is not None else self._dict_json(msg), now_ns)
                frames.append(msg.frame)
            else:
                self._channel(msg.get_type(), msg)(self._json(msg), now_ns)
                frames.append(bytes(msg.get_msgbuf()))
        if self._tlog is not None and frames:
            self._tlog.write_frames(frames, now_ns)
        self.count += len(msgs)
        if time.monotonic() - self._last_flush >= self.flush_s:
            self.flush()

    def _json(self, msg) -> bytes:
        if isinstance(msg, fastlink.Frame):
            fast, wire = self._format(msg.layout.cls, msg.layout), msg.wire
        else:
            fast = self._format(type(msg))
            try:
                wire = fast.layout.wire_values(msg) if fast is not None else None
            except (AttributeError, TypeError):  # a field missing or of the wrong shape: the general path
                wire = None
        data = fast(wire) if wire is not None else None
        return data if data is not None else self._dict_json(msg)

    @staticmethod
    def _dict_json(msg) -> bytes:
        """The general path: what JSON can say of `to_dict()`."""
        fields = msg.to_dict()
        try:  # plain numbers: JSON as they are (a NaN as null)
            return orjson.dumps(fields)
        except TypeError:  # bytes, a payload pymavlink could not decode: made JSON-safe first
            safe = {k: json_safe(v) for k, v in fields.items()}
        try:
            return orjson.dumps(safe)
        except TypeError:  # what orjson refuses and json takes (an integer beyond 64 bits): json, the rest as text
            return json.dumps(safe, default=str).encode()

    def _format(self, cls, layout: fastlink.Layout | None = None) -> _JsonFormat | None:
        fast = self._formats.get(cls, False)
        if fast is False:  # a message of the dialect (UNKNOWN_n and BAD_DATA have no fields of their own)
            known = getattr(cls, "fieldnames", None) and getattr(cls, "unpacker", None)
            fast = self._formats[cls] = _JsonFormat(layout or fastlink.Layout(cls)) if known else None
        return fast

    def flush(self) -> None:
        self._writer.flush()
        if self._tlog is not None:
            self._tlog.flush()
        self._last_flush = time.monotonic()

    def close(self) -> None:
        if self._closed:
            return
        self._writer.close()
        if self._tlog is not None:
            self._tlog.close()
        self._closed = True


def read_mcap(path: str | Path) -> dict[str, list[dict]]:
    """All messages by MAVLink type, in file order; a truncated file yields what it holds."""
    out: dict[str, list[dict]] = {}
    with open(path, "rb") as fh:
        reader = NonSeekingReader(fh)
        try:
            for _schema, channel, message in reader.iter_messages(log_time_order=False):
                out.setdefault(channel.topic.rsplit("/", 1)[-1], []).append(json.loads(message.data))
        except (McapError, EOFError, struct.error, ValueError):
            pass  # the end of a log whose writer was killed
    return out
