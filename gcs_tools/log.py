"""Telemetry logs: MCAP (Foxglove) with one JSON topic per MAVLink message, and a .tlog.

The MCAP writer flushes a chunk every `flush_s` seconds, so a logger killed with SIGKILL
leaves a file that `read_mcap` opens with everything but the last moments.
"""
from __future__ import annotations

import json
import math
import operator
import struct
import time
from pathlib import Path

from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader
from mcap.writer import CompressionType, Writer

_JSON_TYPES = {"float": "number", "double": "number", "char": "string"}


def _json_schema(msg) -> dict:
    props = {}
    for name, ftype, length in zip(msg.fieldnames, msg.fieldtypes, msg.array_lengths):
        base = _JSON_TYPES.get(ftype, "integer")
        if length and ftype != "char":
            props[name] = {"type": "array", "items": {"type": base}}
        else:
            props[name] = {"type": base}
    props["mavpackettype"] = {"type": "string"}
    return {"type": "object", "title": msg.get_type(), "properties": props}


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
    """One message class's JSON, the text `json.dumps(msg.to_dict())` writes, by one %-format of its fields read
    in one call: about half what building the dict and encoding it cost per logged message. None where the
    message is not all finite numbers and text (a NaN, bytes): the caller's general path says what JSON can."""

    def __init__(self, cls):
        names = cls.fieldnames
        self._get = operator.attrgetter(*names) if len(names) > 1 else (lambda m, _n=names[0]: (getattr(m, _n),))
        self._text = [i for i, ftype in enumerate(cls.fieldtypes) if ftype == "char"]
        self._arrays = [i for i, ftype in enumerate(cls.fieldtypes)  # array lengths are in wire order
                        if cls.array_lengths[cls.orders[i]] and ftype != "char"]
        self._numbers = [i for i in range(len(names)) if i not in self._text and i not in self._arrays]
        fields = "".join(f", {json.dumps(name)}: %s" if i in self._text else f", {json.dumps(name)}: %r"
                         for i, name in enumerate(names))
        self._format = "{" + f'"mavpackettype": {json.dumps(cls.msgname)}' + fields + "}"

    def __call__(self, msg) -> str | None:
        values = list(self._get(msg))
        try:
            total = math.fsum([values[i] for i in self._numbers])
            for i in self._arrays:
                total += math.fsum(values[i])
        except (TypeError, OverflowError):  # not numbers where the dialect has them
            return None
        if not math.isfinite(total):  # a NaN or an infinity somewhere (or a sum too large: the general path)
            return None
        for i in self._text:
            if not isinstance(values[i], str):
                return None
            values[i] = json.dumps(values[i])
        return self._format % tuple(values)


class TelemetryLogger:
    """A GcsClient listener: every message to MCAP (and raw to .tlog)."""

    def __init__(self, mcap_path: str | Path, tlog_path: str | Path | None = None, flush_s: float = 1.0):
        self.mcap_path = Path(mcap_path)
        self.mcap_path.parent.mkdir(parents=True, exist_ok=True)
        self._fh = open(self.mcap_path, "wb")
        self._writer = Writer(self._fh, compression=CompressionType.ZSTD, chunk_size=4 << 20)
        self._writer.start(profile="", library="tri-ftc")
        self._channels: dict[str, int] = {}
        self._formats: dict[type, _JsonFormat | None] = {}  # per message class
        self._tlog = open(tlog_path, "wb") if tlog_path else None
        self.flush_s = flush_s
        self._last_flush = time.monotonic()
        self.count = 0
        self._closed = False

    def _channel(self, msg) -> int:
        kind = msg.get_type()
        channel = self._channels.get(kind)
        if channel is None:
            schema = self._writer.register_schema(kind, "jsonschema", json.dumps(_json_schema(msg)).encode())
            channel = self._writer.register_channel(f"/mavlink/{kind}", "json", schema)
            self._channels[kind] = channel
        return channel

    def __call__(self, msg) -> None:
        if self._closed:
            return
        now_ns = time.time_ns()
        data = self._json(msg)
        self._writer.add_message(self._channel(msg), log_time=now_ns, data=data.encode(), publish_time=now_ns)
        if self._tlog is not None:
            self._tlog.write(struct.pack(">Q", now_ns // 1000) + bytes(msg.get_msgbuf()))
        self.count += 1
        if time.monotonic() - self._last_flush >= self.flush_s:
            self.flush()

    def _json(self, msg) -> str:
        cls = type(msg)
        fast = self._formats.get(cls, False)
        if fast is False:  # a message of the dialect (UNKNOWN_n and BAD_DATA have no fields of their own)
            fast = self._formats[cls] = _JsonFormat(cls) if getattr(cls, "fieldnames", None) else None
        data = fast(msg) if fast is not None else None
        if data is not None:
            return data
        fields = msg.to_dict()
        try:  # plain numbers: JSON as they are
            return json.dumps(fields, allow_nan=False)
        except (ValueError, TypeError):  # a NaN, bytes: made JSON-safe first
            return json.dumps({k: json_safe(v) for k, v in fields.items()})

    def flush(self) -> None:
        self._writer.flush()
        if self._tlog is not None:
            self._tlog.flush()
        self._last_flush = time.monotonic()

    def close(self) -> None:
        if self._closed:
            return
        self._writer.finish()
        self._fh.close()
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
