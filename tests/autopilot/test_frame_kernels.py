"""The compiled frame writer makes pymavlink's bytes: every field type, truncation, sequence numbers."""
import random

import numpy as np
import pytest

from autopilot.fastlink import (HIL_ACTUATOR_CONTROLS, HIL_GPS, HIL_SENSOR, HIL_STATE_QUATERNION, NAMED_VALUE_FLOAT,
                                mav)
from autopilot.frame_kernels import put_frame, struct_codes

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
