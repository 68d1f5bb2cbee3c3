"""A lean MAVLink 2 codec for the links' well-formed frames (issue 12): pymavlink for everything else.

In lockstep each step carries HIL_SENSOR + HIL_STATE_QUATERNION one way and HIL_ACTUATOR_CONTROLS back;
pymavlink spends most of a step's budget on them (a byte-wise parser, a generic packer). Here:

* `pack(mav, cls, values)` lays the fields out with `struct` in wire order, truncates the payload as
  MAVLink 2 does and adds the header and CRC: the same bytes pymavlink's `pack` makes (tests check it).
* `split_datagram(data)` splits a datagram into frames by their length fields and checks each CRC;
  `decode_frame` decodes one with `struct` by its message's layout, as pymavlink's `decode` would (the link
  decodes a datagram's frames one by one as its reader takes them, so the autopilot answers HIL_SENSOR
  before the rest of the datagram is decoded; the GCS client reads its telemetry the same way). Anything
  unusual (a signed frame, an unknown id, a bad CRC, a short frame, garbage) is None, and the caller parses
  the whole datagram with pymavlink's robust parser as before: bad input is counted and survived exactly as
  it was.

The layouts are pymavlink's own (`unpacker`, `orders`, `lengths`, `crc_extra` of its message classes), so
nothing here restates the protocol; the CRC is fastcrc's MCRF4XX, the one pymavlink uses when it has fastcrc.
"""
from __future__ import annotations

import re
import struct

from fastcrc.crc16 import mcrf4xx
from pymavlink.dialects.v20 import common as mav  # the dialect mavio speaks

MAGIC_V2 = 0xFD
HEADER = struct.Struct("<BBBBBBBHB")  # magic, len, incompat, compat, seq, sysid, compid, id low 16, id high 8
HEADER_LEN, CRC_LEN = 10, 2


CRC = struct.Struct("<H")
_EXTRA_BYTES = [bytes((i,)) for i in range(256)]


def frame_crc(header_and_payload, crc_extra: int) -> int:
    """MAVLink's checksum of a frame: MCRF4XX over the header after the magic byte and the payload (any
    bytes-like object, a memoryview of a datagram included), then the message's CRC_EXTRA."""
    return mcrf4xx(_EXTRA_BYTES[crc_extra], mcrf4xx(header_and_payload))


class Layout:
    """One message class's wire layout: constructor (XML) order <-> wire order, arrays flattened."""

    def __init__(self, cls):
        self.cls = cls
        self.id = cls.id
        self.name = cls.msgname
        self.struct = cls.unpacker
        self.crc_extra = cls.crc_extra
        starts, at = [], 0
        for n in cls.lengths:  # per wire field: its first slot in the flat tuple
            starts.append(at)
            at += n
        self.slots = [(starts[w], cls.lengths[w]) for w in cls.orders]  # per constructor argument
        self.wire_args = [cls.orders.index(w) for w in range(len(cls.orders))]  # per wire field: its argument
        self.wire_lengths = list(cls.lengths)
        # struct's code and count of each wire field (`<Q4ff`: Q 1, f 4, f 1; a char array `10s`: s 10) …
        self.field_codes = [(char, int(count or 1))
                            for count, char in re.findall(r"(\d*)([A-Za-z?])", self.struct.format.lstrip("<"))]
        # … and of each value as `unpack` gives them (arrays flattened, a char array one bytes field)
        self.codes = "".join(char if char == "s" else char * n for char, n in self.field_codes)
        self._integers = [i for i, code in enumerate(self.codes) if code not in "fds"]
        # Decoding fills a new instance's __dict__ directly: the attributes pymavlink's constructor sets
        # besides the fields (taken from one real instance), then the fields from the unpacked tuple, then
        # what the constructor derives from a char field: its raw bytes and its text up to the first NUL.
        # what pymavlink's own pack reads, in constructor order: a char field's raw bytes, not its decoded text
        self.pack_attrs = [f"_{name}_raw" if ftype == "char" else name
                           for name, ftype in zip(cls.fieldnames, cls.fieldtypes)]
        proto = cls(*[b"" if ftype == "char" else 0 if n == 1 else [0] * n
                      for ftype, (_, n) in zip(cls.fieldtypes, self.slots)])
        self._base = {k: v for k, v in vars(proto).items() if k not in cls.fieldnames and k not in self.pack_attrs}
        self._fields = [(name, s, n) for name, (s, n) in zip(cls.fieldnames, self.slots)]
        self._chars = [(name, raw, s) for name, raw, ftype, (s, _) in zip(cls.fieldnames, self.pack_attrs,
                                                                         cls.fieldtypes, self.slots) if ftype == "char"]
        # the fields a `Frame` reads from its wire-order values with no message made: numbers and arrays, not text
        self.number_at = {name: s for name, ftype, (s, n) in zip(cls.fieldnames, cls.fieldtypes, self.slots)
                          if n == 1 and ftype != "char"}
        self.array_at = {name: (s, s + n) for name, ftype, (s, n) in zip(cls.fieldnames, cls.fieldtypes, self.slots)
                         if n > 1 and ftype != "char"}
        self._wire_names = None
        if all(n == 1 for n in cls.lengths):  # no arrays: the unpacked tuple is the fields in wire order
            self._wire_names = [cls.fieldnames[a] for a in self.wire_args]

    def at(self, name: str) -> int:
        """Where field `name` starts among `unpack`'s values (wire order, arrays flattened)."""
        return self.slots[self.cls.fieldnames.index(name)][0]

    def unpack(self, payload: bytes) -> tuple:
        """A payload's fields in wire order, arrays flattened, MAVLink 2's truncated trailing zeros restored:
        what the 2 ms step's handlers take, with no message object in between."""
        size = self.struct.size
        if len(payload) < size:
            payload = payload + bytes(size - len(payload))
        return self.struct.unpack_from(payload)

    def typed(self, flat) -> list:
        """Fields in wire order as a compiled reader gives them (all floats) with the integer ones int again,
        as `unpack` gives them."""
        flat = list(flat)
        for i in self._integers:
            flat[i] = int(flat[i])
        return flat

    def wire_fields(self, values) -> list:
        """Values in the constructor's order as `unpack` gives them: wire order, arrays flattened."""
        flat = []
        for arg, n in zip(self.wire_args, self.wire_lengths):
            if n == 1:
                flat.append(values[arg])
            else:
                flat.extend(values[arg])
        return flat

    def wire_values(self, msg) -> tuple:
        """A message object's fields as `unpack` gives them (for a message pymavlink's parser made)."""
        return tuple(self.wire_fields([getattr(msg, name) for name in self.pack_attrs]))

    def message(self, flat) -> mav.MAVLink_message:
        """The message object of fields in wire order; strings cut at their first NUL, as pymavlink's decode."""
        return self.cls(*[flat[s].rstrip(b"\x00") if isinstance(flat[s], bytes) else flat[s] if n == 1
                          else list(flat[s:s + n]) for s, n in self.slots])

    def decode(self, payload: bytes, header: tuple) -> mav.MAVLink_message:
        flat = self.unpack(payload)
        msg = self.cls.__new__(self.cls)
        attrs = msg.__dict__
        attrs.update(self._base)
        if self._wire_names is not None:
            attrs.update(zip(self._wire_names, flat))
        else:
            for name, s, n in self._fields:
                attrs[name] = flat[s] if n == 1 else list(flat[s:s + n])
        for name, raw_name, s in self._chars:  # as pymavlink's decode and constructor: trailing NULs cut, text
            raw = attrs[raw_name] = flat[s].rstrip(b"\x00")
            attrs[name] = raw.split(b"\x00", 1)[0].decode("ascii", errors="replace")
        return self._finish(msg, payload, header)

    def _finish(self, msg, payload: bytes, header: tuple) -> mav.MAVLink_message:
        _, mlen, incompat, compat, seq, sysid, compid, _, _ = header
        msg._header = mav.MAVLink_header(self.id, incompat, compat, mlen, seq, sysid, compid)
        msg._payload = payload[:mlen]
        return msg

    def pack(self, link_mav, values) -> bytes:
        """The frame of this message with `values` in its constructor's order, at the link's sequence number;
        a signing link gets pymavlink's own (signed) frame."""
        if link_mav.signing.sign_outgoing:
            return self.cls(*values).pack(link_mav)
        return self.pack_wire(link_mav, self.wire_fields(values))

    def pack_wire(self, link_mav, flat) -> bytes:
        """`pack` with the fields in wire order, arrays flattened (`unpack`'s order): the 2 ms step's messages
        go out without rearranging their fields."""
        if link_mav.signing.sign_outgoing:
            return self.message(flat).pack(link_mav)
        payload = self.struct.pack(*flat).rstrip(b"\x00") or b"\x00"  # MAVLink 2 truncation, one byte kept
        body = HEADER.pack(MAGIC_V2, len(payload), 0, 0, link_mav.seq, link_mav.srcSystem, link_mav.srcComponent,
                           self.id & 0xFFFF, self.id >> 16) + payload
        return body + CRC.pack(frame_crc(memoryview(body)[1:], self.crc_extra))


class Outgoing:
    """A message to send kept as its layout and its field values, with no pymavlink object made: the telemetry
    streams' messages, thousands a second at lockstep speed. `values` in the constructor's order, or in wire
    order (`unpack`'s) with `wire`; `UdpLink.send` and `send_batch` pack it as any message (`pack_message`
    calls its `pack`), and `message()` is the pymavlink message it stands for."""

    __slots__ = ("layout", "values", "wire")

    def __init__(self, layout: Layout, values, wire: bool = False):
        self.layout, self.values, self.wire = layout, values, wire

    def pack(self, link_mav, force_mavlink1: bool = False) -> bytes:
        if force_mavlink1:
            raise ValueError(f"{self.get_type()}: a MAVLink 2 frame only")
        if self.wire:
            return self.layout.pack_wire(link_mav, self.values)
        return self.layout.pack(link_mav, self.values)

    def get_type(self) -> str:
        return self.layout.cls.msgname

    def message(self) -> mav.MAVLink_message:
        return self.layout.message(self.values) if self.wire else self.layout.cls(*self.values)


HIL_SENSOR = Layout(mav.MAVLink_hil_sensor_message)
HIL_STATE_QUATERNION = Layout(mav.MAVLink_hil_state_quaternion_message)
HIL_GPS = Layout(mav.MAVLink_hil_gps_message)
HIL_ACTUATOR_CONTROLS = Layout(mav.MAVLink_hil_actuator_controls_message)
BATTERY_STATUS = Layout(mav.MAVLink_battery_status_message)  # the sim's, at 10 Hz
NAMED_VALUE_FLOAT = Layout(mav.MAVLink_named_value_float_message)  # the sim's servo angle, at 50 Hz
LAYOUTS = {layout.id: layout for layout in (HIL_SENSOR, HIL_STATE_QUATERNION, HIL_GPS, HIL_ACTUATOR_CONTROLS,
                                            BATTERY_STATUS, NAMED_VALUE_FLOAT)}


_BY_ID: dict[int, Layout] = dict(LAYOUTS)  # every dialect message's layout, made when first needed
_PACKERS: dict[type, Layout | None] = {}  # per message class: its layout, None where pymavlink packs


def layout_for(msg_id: int) -> Layout | None:
    """The layout of the dialect's message `msg_id` (None: not in the dialect)."""
    layout = _BY_ID.get(msg_id)
    if layout is None:
        cls = mav.mavlink_map.get(msg_id)
        if cls is None:
            return None
        layout = _BY_ID[msg_id] = Layout(cls)
    return layout


def pack_message(link_mav, msg) -> bytes:
    """A message's frame at the link's sequence number: by its class's layout when it is one of the dialect's
    messages (the same bytes, in half the time; a char field as pymavlink packs it, its raw bytes), else, or
    for fields the layout cannot pack, by its own `pack`."""
    cls = type(msg)
    layout = _PACKERS.get(cls, False)
    if layout is False:
        known = mav.mavlink_map.get(getattr(cls, "id", None)) is cls
        layout = _PACKERS[cls] = layout_for(cls.id) if known else None
    if layout is None:
        return msg.pack(link_mav)
    try:
        return layout.pack(link_mav, [getattr(msg, name) for name in layout.pack_attrs])
    except (AttributeError, struct.error):  # e.g. text given as str: pymavlink's pack says what is wrong
        return msg.pack(link_mav)


def split_datagram(data: bytes, make=None) -> list | None:
    """The frames of one datagram of well-formed, unsigned MAVLink 2 frames of known messages, each checked
    (lengths, CRC) and not yet decoded: (frame, header) pairs, or `make(frame, header, layout)` of each; None for
    anything else (the caller's pymavlink parser then takes the whole datagram)."""
    frames = []
    at, size = 0, len(data)
    if not size:
        return None
    view = memoryview(data)
    while at < size:
        if size - at < HEADER_LEN + CRC_LEN or data[at] != MAGIC_V2 or data[at + 2] != 0:
            return None
        header = HEADER.unpack_from(data, at)
        end = at + HEADER_LEN + header[1] + CRC_LEN
        msg_id = header[7] | header[8] << 16
        layout = _BY_ID.get(msg_id) or layout_for(msg_id)
        if end > size or layout is None:
            return None
        if frame_crc(view[at + 1:end - CRC_LEN], layout.crc_extra) != data[end - 2] | data[end - 1] << 8:
            return None
        frames.append((data[at:end], header) if make is None else make(data[at:end], header, layout))
        at = end
    return frames


def decode_datagram(data: bytes) -> list | None:
    """All of a datagram's messages at once (`split_datagram`, `decode_frame`); None for anything unusual,
    a frame a message's constructor refuses included: the caller's pymavlink parser then takes the datagram."""
    frames = split_datagram(data)
    if frames is None:
        return None
    try:
        return [decode_frame(frame, header) for frame, header in frames]
    except Exception:
        return None


class Frame:
    """A checked frame (`split_datagram`'s) that stands for its pymavlink message and makes it only when asked for
    more than its type, header, bytes, numbers or arrays: a ground station that logs a thousand messages a sim
    second reads most of them only to write them down (issue 12). Anything else (a text, `to_dict`) comes from
    the message `decode_frame` makes, once."""

    __slots__ = ("frame", "header", "layout", "_wire", "_msg")

    def __init__(self, frame: bytes, header: tuple, layout: Layout):
        self.frame, self.header, self.layout = frame, header, layout
        self._wire = self._msg = None

    def get_type(self) -> str:
        return self.layout.name

    def get_msgId(self) -> int:
        return self.layout.id

    def get_srcSystem(self) -> int:
        return self.header[5]

    def get_srcComponent(self) -> int:
        return self.header[6]

    def get_seq(self) -> int:
        return self.header[4]

    def get_msgbuf(self) -> bytearray:
        return bytearray(self.frame)

    @property
    def wire(self) -> tuple:
        """The fields in wire order, arrays flattened (`Layout.unpack`'s)."""
        if self._wire is None:
            self._wire = self.layout.unpack(self.frame[HEADER_LEN:-CRC_LEN])
        return self._wire

    def message(self) -> mav.MAVLink_message:
        if self._msg is None:
            self._msg = decode_frame(self.frame, self.header)
        return self._msg

    def __getattr__(self, name: str):
        if name in Frame.__slots__:  # not set yet (a copy being made): no message to ask
            raise AttributeError(name)
        at = self.layout.number_at.get(name)
        if at is not None:
            return self.wire[at]
        span = self.layout.array_at.get(name)  # a list, as pymavlink's decode makes it
        return list(self.wire[span[0]:span[1]]) if span is not None else getattr(self.message(), name)

    def __repr__(self) -> str:
        return repr(self.message())


def frames_of_datagram(data: bytes) -> list | None:
    """A datagram's messages as `Frame`s, checked and not yet decoded; None where `split_datagram` says None."""
    return split_datagram(data, Frame)


def decode_frame(frame: bytes, header: tuple) -> mav.MAVLink_message:
    """One checked frame (`split_datagram`'s) as a pymavlink message, by its layout: what pymavlink's decode
    makes of it (which may raise, as pymavlink's does, on a payload a message's constructor refuses)."""
    msg = layout_for(header[7] | header[8] << 16).decode(frame[HEADER_LEN:-CRC_LEN], header)
    msg._msgbuf = bytearray(frame)
    msg._crc = frame[-2] | frame[-1] << 8
    return msg
