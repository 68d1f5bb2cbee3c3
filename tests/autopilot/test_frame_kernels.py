"""The compiled frame writer makes pymavlink's bytes and the reader reads them: field types, truncation, seq."""
import random

import numpy as np
import pytest

from autopilot.fastlink import (HIL_ACTUATOR_CONTROLS, HIL_GPS, HIL_SENSOR, HIL_STATE_QUATERNION, NAMED_VALUE_FLOAT,
                                mav)
from autopilot.frame_kernels import put_frame, read_frame, struct_codes

_RANGES = {0: (0, 2 ** 52), 4: (0, 2 ** 32), 5: (-2 ** 31, 2 ** 31), 6: (0, 2 ** 16), 7: (-2 ** 15, 2 ** 15),
           8: (0, 256), 9: (-128, 128)}


def _values(rng, codes, zero_tail: bool) -> list:
    values = []
    for i, code in enumerate(codes):
        if zero_tail and i >= 3:
            values.append(0)
        elif code == 3:  # float32: ordinary, zero, negative zero, NaN, infinite
            values.append(rng.choice([rng.uniform(-1e4, 1e4), 0.0, -0.0, float("nan"), float("inf")]))
        else:
            lo, hi = _RANGES[code]
            values.append(rng.choice([0, lo, hi - 1, rng.randrange(lo, hi)]))
    return values


@pytest.mark.parametrize("layout", [HIL_SENSOR, HIL_STATE_QUATERNION, HIL_ACTUATOR_CONTROLS, HIL_GPS],
                         ids=lambda layout: layout.cls.__name__)
def test_put_frame_writes_pymavlink_s_bytes(layout):
    rng = random.Random(layout.id)
    link = mav.MAVLink(None, srcSystem=7, srcComponent=51)
    codes = struct_codes(layout)
    out = np.full(600, 0xAA, dtype=np.uint8)
    for trial in range(200):
        values = _values(rng, codes, zero_tail=trial % 4 == 0)
        link.seq = seq = (trial * 37) % 256
        expected = layout.pack_wire(link, values)
        end = put_frame(out, 3, np.array(values, dtype=np.float64), codes, layout.id, layout.crc_extra, seq, 7, 51)
        assert bytes(out[3:end]) == expected, (trial, values)
        # and pymavlink's parser takes it, CRC and all
        parsed = mav.MAVLink(None).parse_buffer(bytes(out[3:end]))
        assert [m.get_type() for m in parsed] == [layout.cls.msgname]


def test_struct_codes_flatten_arrays_and_refuse_what_they_cannot_write():
    for layout in (HIL_SENSOR, HIL_STATE_QUATERNION, HIL_ACTUATOR_CONTROLS, HIL_GPS):  # one code per unpacked field
        assert len(struct_codes(layout)) == len(layout.unpack(b"")), layout.cls.__name__
    assert len(struct_codes(HIL_ACTUATOR_CONTROLS)) == 1 + 1 + 16 + 1  # time, flags, controls[16], mode
    with pytest.raises(ValueError, match="no compiled writer"):
        struct_codes(NAMED_VALUE_FLOAT)  # a char[10] name


@pytest.mark.parametrize("layout", [HIL_SENSOR, HIL_STATE_QUATERNION, HIL_ACTUATOR_CONTROLS, HIL_GPS],
                         ids=lambda layout: layout.cls.__name__)
def test_read_frame_gives_the_fields_pymavlink_packed(layout):
    """Every field type (signed ones sign-extended), truncated payloads, a frame at an offset in a longer
    datagram: the values `Layout.unpack` gives, bit for bit (NaN as NaN)."""
    rng = random.Random(1000 + layout.id)
    link = mav.MAVLink(None, srcSystem=7, srcComponent=51)
    codes = struct_codes(layout)
    got = np.zeros(len(codes))
    for trial in range(200):
        values = _values(rng, codes, zero_tail=trial % 4 == 0)
        frame = layout.pack_wire(link, values)
        data = np.frombuffer(b"\x01\x02" + frame + b"\xfd\x00", dtype=np.uint8)
        end = read_frame(data, 2, len(data), got, codes, layout.id, layout.crc_extra)
        assert end == 2 + len(frame)
        expected = np.array(layout.unpack(frame[10:-2]), dtype=np.float64)
        assert np.array_equal(got, expected, equal_nan=True), (trial, values)


def test_read_frame_refuses_what_is_not_a_whole_good_frame_of_its_message():
    link = mav.MAVLink(None, srcSystem=7, srcComponent=51)
    codes = struct_codes(HIL_SENSOR)
    frame = bytearray(HIL_SENSOR.pack_wire(link, [123456, *range(1, 14), 7, 3]))
    got = np.zeros(len(codes))

    def read(data, msg_id=HIL_SENSOR.id):
        return read_frame(np.frombuffer(bytes(data), dtype=np.uint8), 0, len(data), got, codes, msg_id,
                          HIL_SENSOR.crc_extra)

    assert read(frame) == len(frame)
    assert got[0] == 123456 and got[15] == 3
    assert read(frame[:-1]) == -1  # cut short
    assert read(frame, HIL_ACTUATOR_CONTROLS.id) == -1  # another message
    for at, flip in ((12, 0x01), (len(frame) - 1, 0x80), (5, 0x01)):  # payload, checksum, header (sysid)
        bad = bytearray(frame)
        bad[at] ^= flip
        assert read(bad) == -1, at
    signed = bytearray(frame)
    signed[2] = 0x01  # MAVLINK_IFLAG_SIGNED: the general parser's business
    assert read(signed) == -1
    v1 = bytearray(frame)
    v1[0] = 0xFE  # a MAVLink 1 frame
    assert read(v1) == -1
    assert read(b"") == -1
