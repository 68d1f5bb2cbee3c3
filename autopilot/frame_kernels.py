"""MAVLink 2 frames written by compiled code, for a 2 ms step that packs its messages in one call (issue 12).

`put_frame` lays a message's fields out by its struct codes (`struct_codes` of a `fastlink.Layout`), truncates
the payload's trailing zeros as MAVLink 2 does, and adds the header and the checksum (MCRF4XX over the
header after the magic byte and the payload, then the message's CRC_EXTRA): the bytes of
`fastlink.Layout.pack_wire`, which tests check against pymavlink's own. Unsigned frames only.

The fields come as float64 in wire order: integers up to 2⁵³ are exact in it (a uint64 time_usec in µs is
exact for 285 years). The caller keeps integer fields within their type's range.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from .jit import njit

from . import fastlink
from .fastlink import CRC_LEN, HEADER_LEN, MAGIC_V2
from .kernel_cache import cache_dir_of, drop_stale_cache

HERE = Path(__file__).resolve()
SOURCES = (HERE, HERE.parent / "fastlink.py")  # fastlink's frame constants are frozen into the cached code


def _here() -> None:
    """A function of this file, for `cache_dir_of`."""


drop_stale_cache(cache_dir_of(_here), HERE.stem, SOURCES)  # before the first @njit below loads anything

# struct's codes -> `put_frame`'s, and their sizes in bytes
_CODES = {"Q": 0, "q": 1, "d": 2, "f": 3, "I": 4, "i": 5, "H": 6, "h": 7, "B": 8, "b": 9}
_SIZES = (8, 8, 8, 4, 4, 4, 2, 2, 1, 1)
_DOUBLE, _FLOAT = 2, 3
_Q, _I, _H, _B = _CODES["q"], _CODES["i"], _CODES["h"], _CODES["b"]  # the signed integers


def struct_codes(layout, chars_as_bytes: bool = False) -> np.ndarray:
    """A layout's wire fields as `put_frame`'s codes, arrays flattened (`<Q4ff` -> Q f f f f f); with
    `chars_as_bytes`, a char array as its bytes (`<If10s` -> I f B × 10: `read_frame` gives each byte's value)."""
    codes = []
    for char, n in layout.field_codes:
        if char == "s" and chars_as_bytes:
            codes += [_CODES["B"]] * n
        elif char in _CODES:
            codes += [_CODES[char]] * n
        else:
            raise ValueError(f"{layout.cls.__name__}: field type {char!r} has no compiled writer")
    return np.array(codes, dtype=np.int64)


# the 2 ms step's messages: the sim's datagram (`sim.hil_frames`), the autopilot's answer (`answer_kernels`)
SENSOR_CODES, STATE_CODES, ACTUATOR_CODES = (struct_codes(layout) for layout in (
    fastlink.HIL_SENSOR, fastlink.HIL_STATE_QUATERNION, fastlink.HIL_ACTUATOR_CONTROLS))
NAMED_VALUE_CODES = struct_codes(fastlink.NAMED_VALUE_FLOAT, chars_as_bytes=True)  # the sim's servo angle


@njit(cache=True)
def _crc(crc, byte):
    """One byte into MCRF4XX (X.25), MAVLink's checksum."""
    tmp = (byte ^ (crc & 0xFF)) & 0xFF
    tmp = (tmp ^ (tmp << 4)) & 0xFF
    return ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF


@njit(cache=True)
def put_frame(out, at, values, codes, msg_id, crc_extra, seq, sysid, compid):
    """The frame of one message at out[at:]; returns where it ends. `values` are its fields in wire order."""
    f4 = np.empty(1, np.float32)
    u4 = f4.view(np.uint32)
    f8 = np.empty(1, np.float64)
    u8 = f8.view(np.uint64)
    p = at + HEADER_LEN
    for i in range(codes.shape[0]):
        code = codes[i]
        if code == _FLOAT:
            f4[0] = values[i]
            bits = np.uint64(u4[0])
            size = 4
        elif code == _DOUBLE:
            f8[0] = values[i]
            bits = u8[0]
            size = 8
        else:
            bits = np.uint64(np.int64(values[i]))  # a negative field as two's complement, cut to its size below
            size = _SIZES[code]
        for b in range(size):
            out[p + b] = (bits >> np.uint64(8 * b)) & np.uint64(0xFF)
        p += size
    end = p
    while end > at + HEADER_LEN + 1 and out[end - 1] == 0:  # MAVLink 2 truncation, one byte kept
        end -= 1
    length = end - at - HEADER_LEN
    out[at] = MAGIC_V2
    out[at + 1] = length
    out[at + 2] = 0
    out[at + 3] = 0
    out[at + 4] = seq & 0xFF
    out[at + 5] = sysid
    out[at + 6] = compid
    out[at + 7] = msg_id & 0xFF
    out[at + 8] = (msg_id >> 8) & 0xFF
    out[at + 9] = (msg_id >> 16) & 0xFF
    crc = 0xFFFF
    for k in range(at + 1, end):
        crc = _crc(crc, out[k])
    crc = _crc(crc, crc_extra)
    out[end] = crc & 0xFF
    out[end + 1] = crc >> 8
    return end + CRC_LEN


@njit(cache=True)
def read_frame(data, at, size, values, codes, msg_id, crc_extra):
    """The fields of the frame at data[at:size] into `values` (float64, wire order), when it is an unsigned
    MAVLink 2 frame of `msg_id` whose length fits and whose checksum holds (MAVLink 2's truncated trailing
    zeros restored); returns where it ends, or -1 for anything else (the caller's general parser takes it)."""
    if size - at < HEADER_LEN + CRC_LEN or data[at] != MAGIC_V2 or data[at + 2] != 0:
        return -1
    length = np.int64(data[at + 1])
    end = at + HEADER_LEN + length
    if end + CRC_LEN > size:
        return -1
    if np.int64(data[at + 7]) | np.int64(data[at + 8]) << 8 | np.int64(data[at + 9]) << 16 != msg_id:
        return -1
    crc = 0xFFFF
    for k in range(at + 1, end):
        crc = _crc(crc, np.int64(data[k]))
    crc = _crc(crc, crc_extra)
    if crc != np.int64(data[end]) | np.int64(data[end + 1]) << 8:
        return -1
    f4 = np.empty(1, np.float32)
    u4 = f4.view(np.uint32)
    p = at + HEADER_LEN
    for i in range(codes.shape[0]):
        code = codes[i]
        size_i = _SIZES[code]
        bits = np.uint64(0)
        for b in range(size_i):
            if p + b < end:  # past the payload's end: a truncated zero
                bits |= np.uint64(data[p + b]) << np.uint64(8 * b)
        if code == _FLOAT:
            u4[0] = np.uint32(bits)
            values[i] = f4[0]
        elif code == _DOUBLE:
            values[i] = np.array([bits], np.uint64).view(np.float64)[0]
        elif code == _Q or code == _I or code == _H or code == _B:  # signed: sign-extend from its size
            shift = np.uint64(64 - 8 * size_i)
            values[i] = np.int64(bits << shift) >> np.int64(shift)
        else:
            values[i] = bits
        p += size_i
    return end + CRC_LEN
