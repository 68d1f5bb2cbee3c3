"""The lean HIL codec against pymavlink: the same bytes out, the same messages in, pymavlink for the rest."""
import copy
import random
import select
import socket

import pytest

from autopilot import fastlink
from autopilot.mavio import EndpointSpec, UdpLink, mav


def _link(seq=7):
    m = mav.MAVLink(None, srcSystem=1, srcComponent=160)
    m.seq = seq
    return m


def _values(layout, rng, zero_tail=False):
    """Constructor arguments of the right types; `zero_tail`: the last wire fields zero (payload truncation)."""
    cls = layout.cls
    out = []
    for i, ftype in enumerate(cls.fieldtypes):  # constructor (XML) order; array lengths are in wire order
        n = cls.array_lengths[cls.orders[i]]
        if ftype == "char":  # a string up to the field's length
            out.append(bytes(rng.choice(b"abcxyz_019") for _ in range(rng.randint(1, max(1, n)))))  # char: 1
            continue

        def one():
            if ftype in ("float", "double"):
                return rng.uniform(-1e3, 1e3)
            bits = {"uint8_t": 8, "uint16_t": 16, "uint32_t": 32, "uint64_t": 63}.get(ftype)
            if bits:
                return rng.randrange(0, 2 ** bits)
            bits = {"int8_t": 7, "int16_t": 15, "int32_t": 31, "int64_t": 63}[ftype]
            return rng.randrange(-2 ** bits, 2 ** bits)
        out.append([one() for _ in range(n)] if n else one())
    if zero_tail:
        last = cls.ordered_fieldnames[-1]
        i = cls.fieldnames.index(last)
        out[i] = b"" if isinstance(out[i], bytes) else [0] * len(out[i]) if isinstance(out[i], list) else 0
    return out


@pytest.mark.parametrize("layout", list(fastlink.LAYOUTS.values()), ids=lambda layout: layout.cls.msgname)
@pytest.mark.parametrize("zero_tail", [False, True])
def test_pack_makes_pymavlinks_bytes_and_decode_reads_them_back(layout, zero_tail):
    rng = random.Random(layout.id)
    for _ in range(20):
        values = _values(layout, rng, zero_tail)
        expected = layout.cls(*values).pack(_link())
        ours = layout.pack(_link(), values)
        assert ours == expected
        back = fastlink.decode_datagram(ours)
        reference = mav.MAVLink(None).parse_buffer(expected)
        assert len(back) == 1 and back[0].to_dict() == reference[0].to_dict()
        assert back[0].get_srcComponent() == 160 and back[0].get_seq() == 7 and back[0].get_msgbuf() == expected


def test_a_datagram_of_several_messages_decodes_as_pymavlink_decodes_it():
    rng = random.Random(3)
    m = _link()
    frames = [fastlink.HIL_SENSOR.pack(m, _values(fastlink.HIL_SENSOR, rng)),
              fastlink.HIL_STATE_QUATERNION.pack(m, _values(fastlink.HIL_STATE_QUATERNION, rng)),
              fastlink.NAMED_VALUE_FLOAT.pack(m, (12, b"sim_tilt", -2.5)),
              mav.MAVLink_named_value_int_message(12, b"count", 4).pack(m),  # pymavlink decodes this one
              fastlink.HIL_GPS.pack(m, _values(fastlink.HIL_GPS, rng))]
    data = b"".join(frames)
    ours = fastlink.decode_datagram(data)
    reference = mav.MAVLink(None).parse_buffer(data)
    assert [msg.to_dict() for msg in ours] == [msg.to_dict() for msg in reference]
    assert ours[2].name == "sim_tilt" and ours[3].name == "count"


@pytest.mark.parametrize("msg_id", [*fastlink.LAYOUTS, mav.MAVLINK_MSG_ID_ATTITUDE, mav.MAVLINK_MSG_ID_ATTITUDE_TARGET,
                                    mav.MAVLINK_MSG_ID_DEBUG_VECT, mav.MAVLINK_MSG_ID_STATUSTEXT])
def test_a_frame_gives_its_numbers_without_decoding_and_is_its_message_for_the_rest(msg_id):
    """What a logging GCS reads of most messages (type, header, bytes, a time stamp) costs no decoding; anything
    else is the message pymavlink would have made."""
    layout = fastlink.layout_for(msg_id)
    rng = random.Random(msg_id)
    data = layout.pack(_link(), _values(layout, rng)) + fastlink.HIL_GPS.pack(_link(), _values(fastlink.HIL_GPS, rng))
    frames = fastlink.frames_of_datagram(data)
    reference = mav.MAVLink(None).parse_buffer(data)
    assert [f.get_type() for f in frames] == [m.get_type() for m in reference]
    frame, expected = frames[0], reference[0]
    assert (frame.get_srcSystem(), frame.get_srcComponent(), frame.get_seq(), frame.get_msgId()) == \
        (expected.get_srcSystem(), expected.get_srcComponent(), expected.get_seq(), expected.get_msgId())
    assert frame.get_msgbuf() == expected.get_msgbuf()
    numbers = [name for name, ftype, (_, n) in zip(layout.cls.fieldnames, layout.cls.fieldtypes, layout.slots)
               if ftype != "char" and n == 1]
    assert numbers and all(getattr(frame, name) == getattr(expected, name) for name in numbers)
    arrays = [name for name, ftype, (_, n) in zip(layout.cls.fieldnames, layout.cls.fieldtypes, layout.slots)
              if ftype != "char" and n > 1]
    for name in arrays:  # a list of the same values, as pymavlink's
        assert type(getattr(frame, name)) is list and getattr(frame, name) == getattr(expected, name), name
    assert frame._msg is None  # nothing decoded yet
    assert frame.to_dict() == expected.to_dict() and frame._msg is not None
    assert copy.copy(frames[1]).to_dict() == reference[1].to_dict()  # a copy (made with no slot set) decodes too


def test_anything_unusual_is_left_to_pymavlinks_robust_parser():
    m = _link()
    good = fastlink.HIL_SENSOR.pack(m, _values(fastlink.HIL_SENSOR, random.Random(1)))
    bad_crc = good[:-1] + bytes([good[-1] ^ 0xFF])
    signed = good[:2] + bytes([mav.MAVLINK_IFLAG_SIGNED]) + good[3:]
    unknown = good[:7] + bytes([0xAB, 0xCD, 0x0E]) + good[10:]  # an id no dialect has
    for data in (b"", b"\x00garbage", good[:-3], good + good[:5], bad_crc, signed, unknown, b"\xfe" + good[1:]):
        assert fastlink.decode_datagram(data) is None and fastlink.frames_of_datagram(data) is None


def test_a_signing_link_gets_pymavlinks_signed_frame():
    def signing_link():
        m = _link()
        m.signing.secret_key, m.signing.sign_outgoing, m.signing.link_id, m.signing.timestamp = bytes(32), True, 0, 1
        return m

    values = _values(fastlink.HIL_ACTUATOR_CONTROLS, random.Random(5))
    ours = fastlink.HIL_ACTUATOR_CONTROLS.pack(signing_link(), values)
    assert ours == fastlink.HIL_ACTUATOR_CONTROLS.cls(*values).pack(signing_link())
    assert ours[2] & mav.MAVLINK_IFLAG_SIGNED and fastlink.decode_datagram(ours) is None


def test_the_link_decodes_a_datagrams_frames_as_they_are_read(monkeypatch):
    """The autopilot answers HIL_SENSOR before the truth behind it in the same datagram is decoded."""

    rx = UdpLink(EndpointSpec("udpin", "127.0.0.1", 0), 1, 1)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rng, m = random.Random(4), _link()
    tx.sendto(fastlink.HIL_SENSOR.pack(m, _values(fastlink.HIL_SENSOR, rng))
              + fastlink.HIL_STATE_QUATERNION.pack(m, _values(fastlink.HIL_STATE_QUATERNION, rng)),
              rx.local_address)
    decoded = []
    real = fastlink.decode_frame
    monkeypatch.setattr(fastlink, "decode_frame", lambda *a: decoded.append(a[1][7]) or real(*a))
    select.select([rx.sock], [], [], 2.0)
    messages = rx.recv()
    first = next(messages)
    assert first.get_type() == "HIL_SENSOR" and decoded == [mav.MAVLINK_MSG_ID_HIL_SENSOR]
    assert [msg.get_type() for msg in messages] == ["HIL_STATE_QUATERNION"] and len(decoded) == 2
    assert rx.received == 2 and rx.bad_datagrams == 0 and rx.peer is not None
    rx.close()
    tx.close()


@pytest.mark.parametrize("layout", [fastlink.HIL_SENSOR, fastlink.HIL_STATE_QUATERNION, fastlink.HIL_ACTUATOR_CONTROLS,
                                    fastlink.HIL_GPS, fastlink.BATTERY_STATUS], ids=lambda layout: layout.cls.msgname)
def test_wire_order_fields_pack_and_unpack_as_the_message_does(layout):
    """The 2 ms step's path: fields in wire order in (`pack_wire`) and out (`unpack`), the same frame and
    the same fields as pymavlink's message, truncated tails included; `wire_values` of a message agrees."""
    rng = random.Random(layout.id + 1)
    for zero_tail in (False, True) * 5:
        msg = layout.cls(*_values(layout, rng, zero_tail))
        expected = msg.pack(_link())
        fields = layout.wire_values(msg)
        assert layout.pack_wire(_link(), fields) == expected
        payload = expected[fastlink.HEADER_LEN:-fastlink.CRC_LEN]
        assert len(payload) < layout.struct.size or not zero_tail  # the tail really was cut
        assert layout.unpack(payload) == pytest.approx(fields, rel=1e-7)  # floats through float32
        assert layout.message(layout.unpack(payload)).to_dict() == mav.MAVLink(None).parse_buffer(expected)[0].to_dict()


def test_the_steps_message_fields_come_in_the_order_their_handlers_unpack():
    """The handlers name HIL_SENSOR's, HIL_STATE_QUATERNION's and HIL_ACTUATOR_CONTROLS' fields by position:
    a pymavlink that reordered them must fail here, not fly."""
    assert fastlink.HIL_SENSOR.cls.ordered_fieldnames == [
        "time_usec", "xacc", "yacc", "zacc", "xgyro", "ygyro", "zgyro", "xmag", "ymag", "zmag", "abs_pressure",
        "diff_pressure", "pressure_alt", "temperature", "fields_updated", "id"]
    assert fastlink.HIL_STATE_QUATERNION.cls.ordered_fieldnames[:11] == [
        "time_usec", "attitude_quaternion", "rollspeed", "pitchspeed", "yawspeed", "lat", "lon", "alt", "vx", "vy",
        "vz"]
    assert fastlink.HIL_STATE_QUATERNION.wire_lengths[1] == 4
    assert fastlink.HIL_ACTUATOR_CONTROLS.cls.ordered_fieldnames == ["time_usec", "flags", "controls", "mode"]


def test_hot_frames_go_to_their_handlers_in_stream_order_and_the_rest_are_messages():
    rx = UdpLink(EndpointSpec("udpin", "127.0.0.1", 0), 1, 1)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rng, m = random.Random(9), _link()
    sensor = fastlink.HIL_SENSOR.cls(*_values(fastlink.HIL_SENSOR, rng))
    named = mav.MAVLink_named_value_float_message(12, b"sim_tilt", -2.5)
    tx.sendto(sensor.pack(m) + named.pack(m), rx.local_address)
    tx.sendto(sensor.pack(m)[:-1] + b"\x00", rx.local_address)  # a bad CRC: pymavlink's parser, no handler
    seen = []
    hot = {fastlink.HIL_SENSOR.id: (fastlink.HIL_SENSOR, lambda fields: seen.append(("hot", fields)))}
    select.select([rx.sock], [], [], 2.0)
    for msg in rx.recv(1, hot):  # one datagram: the handler first, then the message behind it
        seen.append(("msg", msg.get_type()))
    frame = sensor.pack(_link())
    fields = fastlink.HIL_SENSOR.unpack(frame[fastlink.HEADER_LEN:-fastlink.CRC_LEN])
    assert seen == [("hot", fields), ("msg", "NAMED_VALUE_FLOAT")]
    select.select([rx.sock], [], [], 2.0)
    assert list(rx.recv(8, hot)) == [] and rx.bad_datagrams == 1 and len(seen) == 2
    rx.close()
    tx.close()


@pytest.mark.parametrize("make", [
    lambda: mav.MAVLink_attitude_message(1234, 0.1, -0.2, 3.0, 0.01, 0.02, -0.03),
    lambda: mav.MAVLink_attitude_target_message(99, 0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0.4),
    lambda: mav.MAVLink_servo_output_raw_message(5, 0, 1100, 1200, 1300, 1500, 0, 0, 0, 0),
    lambda: mav.MAVLink_global_position_int_message(7, 473977000, 85455000, 488000, 10000, -5, 3, 0, 18000),
    lambda: mav.MAVLink_named_value_float_message(12, b"lambda1", 0.25),  # a char field: pymavlink's pack
    lambda: mav.MAVLink_statustext_message(4, b"hello", 3, 0),
], ids=lambda make: make().get_type())
def test_any_message_packs_to_pymavlinks_bytes(make):
    assert fastlink.pack_message(_link(), make()) == make().pack(_link())


def test_every_message_of_the_dialect_packs_to_pymavlinks_bytes():
    """Telemetry packs through the layouts: each message of the dialect, char fields and truncated tails
    included, the frame pymavlink's own pack makes; a field the layout cannot pack falls back to it."""
    rng = random.Random(21)
    for msg_id, cls in sorted(mav.mavlink_map.items()):
        layout = fastlink.layout_for(msg_id)
        for zero_tail in (False, True):
            msg = cls(*_values(layout, rng, zero_tail))
            expected = msg.pack(_link())
            assert layout.pack(_link(), [getattr(msg, name) for name in layout.pack_attrs]) == expected, cls.msgname
            assert fastlink.pack_message(_link(), msg) == expected
    text = mav.MAVLink_statustext_message(4, b"hello")
    text._text_raw = "hello"  # a str where pymavlink's pack wants bytes: its own error, not ours
    with pytest.raises(Exception) as ours:
        fastlink.pack_message(_link(), text)
    with pytest.raises(Exception) as theirs:
        text.pack(_link())
    assert type(ours.value) is type(theirs.value)


def _attributes(msg) -> dict:
    return {k: v for k, v in vars(msg).items() if k not in ("_header", "_payload")}  # pymavlink's _payload starts at
    # byte 6 of a MAVLink 2 frame, ours at the payload


def test_every_message_of_the_dialect_decodes_as_pymavlink_decodes_it():
    """What the GCS client reads through the same path: each message of the dialect, random fields and a
    truncated tail, field for field what pymavlink's own parser makes of the frame."""
    rng = random.Random(12)
    checked = 0
    for msg_id, cls in sorted(mav.mavlink_map.items()):
        layout = fastlink.layout_for(msg_id)
        for zero_tail in (False, True):
            frame = cls(*_values(layout, rng, zero_tail)).pack(_link())
            ours = fastlink.decode_datagram(frame)
            reference = mav.MAVLink(None).parse_buffer(frame)
            assert len(ours) == 1 and ours[0].to_dict() == reference[0].to_dict(), cls.msgname
            assert ours[0].get_msgbuf() == frame and ours[0].get_seq() == 7
            # every attribute pymavlink sets (a char field's raw bytes, which its pack reads, included)
            assert _attributes(ours[0]) == _attributes(reference[0]), cls.msgname
            assert fastlink.pack_message(_link(), ours[0]) == frame
        checked += 1
    assert checked > 200


@pytest.mark.parametrize("layout", [fastlink.HIL_STATE_QUATERNION, fastlink.HIL_GPS, fastlink.HIL_ACTUATOR_CONTROLS],
                         ids=lambda layout: layout.cls.__name__)
def test_typed_gives_back_the_integers_a_compiled_reader_read_as_floats(layout):
    """The compiled answer reads HIL_STATE_QUATERNION's fields as floats; relayed to a GCS they must pack as the
    message's integers again."""
    link = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    values = [7 + i for i in range(len(layout.unpack(b"")))]
    frame = layout.pack_wire(link, values)
    fields = layout.unpack(frame[10:-2])
    typed = layout.typed([float(v) for v in fields])
    assert typed == list(fields) and [type(v) for v in typed] == [type(v) for v in fields]
    assert layout.pack_wire(link, typed)[10:] == frame[10:]
