"""The standard modes protocol: AVAILABLE_MODES (#435) and CURRENT_MODE (#436) hand-packed, checked against
pymavlink's own `development` dialect (which has both messages; `common` 2.4.50 does not), then end to end
over real UDP between real processes, with MAV_CMD_DO_SET_STANDARD_MODE."""
import math
import os
import socket
import time

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import development  # noqa: E402

from autopilot.flight.modes import FlightMode, available_modes, mode_name  # noqa: E402
from autopilot.mavio import PROTOCOL_VERSION, EndpointSpec, UdpLink, mav  # noqa: E402
from autopilot.mavlink.standard_modes import (AVAILABLE_MODES, CURRENT_MODE, CURRENT_MODE_HZ,  # noqa: E402
                                              ModeAnnouncer, available_modes_messages, current_mode_message,
                                              decode)
from gcs_tools.connection import GcsClient  # noqa: E402
from tests.conftest import free_udp_port  # noqa: E402

N_MODES = len(FlightMode)
KEY = bytes(range(32))


def _parser(key=None):
    """An independent decoder: pymavlink's generated `development` dialect."""
    parser = development.MAVLink(None)
    if key is not None:
        parser.signing.secret_key = key
    return parser


def _packer(key=None):
    packer = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    if key is not None:
        packer.signing.secret_key = key
        packer.signing.sign_outgoing = True
        packer.signing.link_id = 0
        packer.signing.timestamp = 1
    return packer


# --- packing --------------------------------------------------------------------------------------------
def test_layout_and_crc_extra_are_the_generators():
    for ours, theirs in ((AVAILABLE_MODES, development.MAVLink_available_modes_message),
                         (CURRENT_MODE, development.MAVLink_current_mode_message)):
        assert ours.crc_extra == theirs.crc_extra
        assert ours.struct.format == theirs.unpacker.format
        assert [f.name for f in ours.wire_fields] == theirs.ordered_fieldnames
    assert (AVAILABLE_MODES.crc_extra, CURRENT_MODE.crc_extra) == (134, 193)
    assert PROTOCOL_VERSION.crc_extra == 217  # the other hand-packed message, same algorithm


def test_available_modes_parse_with_pymavlinks_own_dialect():
    packer, parser = _packer(), _parser()
    msgs = available_modes_messages(0)
    assert len(msgs) == N_MODES
    for entry, msg in zip(available_modes(), msgs):
        frame = msg.pack(packer)
        got = parser.parse_char(frame)
        assert isinstance(got, development.MAVLink_available_modes_message), got
        assert (got.number_modes, got.mode_index, got.standard_mode, got.custom_mode, got.properties) == \
            (N_MODES, entry.index, entry.standard_mode, entry.custom_mode, entry.properties)
        # the spec: mode_name "should be omitted for standard modes" (PX4 does); a GCS names those itself
        expected_name = entry.name if entry.standard_mode == mav.MAV_STANDARD_MODE_NON_STANDARD else ""
        assert got.mode_name == expected_name
        mine = decode(frame)
        assert (mine.mode_index, mine.custom_mode, mine.mode_name) == (entry.index, entry.custom_mode, expected_name)
    named = {decode(m.pack(packer)).mode_name for m in msgs} - {""}
    assert {"Manual", "Stabilized", "Hold", "Offboard", "Ready"} <= named


def test_current_mode_round_trip_truncated_payload_and_bad_crc():
    packer, parser = _packer(), _parser()
    msg = current_mode_message(FlightMode.OFFBOARD, FlightMode.AUTO_MISSION)  # standard_mode 0: truncated
    frame = msg.pack(packer)
    assert frame[1] == 8  # payload length: the trailing zero standard_mode byte is cut, as MAVLink 2 does
    got = parser.parse_char(frame)
    assert isinstance(got, development.MAVLink_current_mode_message), got
    assert (got.standard_mode, got.custom_mode, got.intended_custom_mode) == \
        (mav.MAV_STANDARD_MODE_NON_STANDARD, FlightMode.OFFBOARD, FlightMode.AUTO_MISSION)
    mine = decode(frame)
    assert (mine.standard_mode, mine.custom_mode, mine.intended_custom_mode) == \
        (0, FlightMode.OFFBOARD, FlightMode.AUTO_MISSION)
    assert mine.get_srcSystem() == 1 and mine.get_type() == "CURRENT_MODE"
    frame = current_mode_message(FlightMode.AUTO_RTL, FlightMode.POSCTL).pack(packer)
    assert decode(frame).standard_mode == mav.MAV_STANDARD_MODE_SAFE_RECOVERY
    bad = bytearray(frame)
    bad[12] ^= 0xFF
    with pytest.raises(ValueError, match="CRC"):
        decode(bad)
    with pytest.raises(ValueError):
        decode(mav.MAVLink_heartbeat_message(2, 12, 0, 0, 0, 3).pack(packer))


def test_signed_frames_verify_with_the_key():
    packer, parser = _packer(KEY), _parser(KEY)
    for msg in (available_modes_messages(2)[0], current_mode_message(FlightMode.POSCTL, FlightMode.POSCTL)):
        frame = msg.pack(packer)
        got = parser.parse_char(frame)
        assert got is not None and got.get_type() == msg.definition.name and got._signed
        assert decode(frame)._signed
    assert parser.signing.goodsig_count == 2 and parser.signing.badsig_count == 0


def test_sequence_numbers_count_up_across_pymavlink_and_hand_packed_messages():
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(2.0)
    link = UdpLink(EndpointSpec("udpout", "127.0.0.1", rx.getsockname()[1]), 1, 1)
    try:
        link.send(mav.MAVLink_heartbeat_message(2, 12, 0, 0, 0, 3))
        link.send(current_mode_message(FlightMode.MANUAL, FlightMode.MANUAL))
        link.send(mav.MAVLink_heartbeat_message(2, 12, 0, 0, 0, 3))
        assert [rx.recv(300)[4] for _ in range(3)] == [0, 1, 2]
    finally:
        link.close()
        rx.close()


def test_request_indices():
    assert [decode(m.pack(_packer())).mode_index for m in available_modes_messages(0)] == list(range(1, N_MODES + 1))
    assert len(available_modes_messages(math.nan)) == N_MODES  # "not given" asks for all
    one = available_modes_messages(3.0)
    assert len(one) == 1 and one[0].mode_index == 3 and one[0].number_modes == N_MODES
    assert available_modes_messages(N_MODES)[0].mode_index == N_MODES
    assert available_modes_messages(N_MODES + 1) is None and available_modes_messages(-1) is None


def test_intended_mode_survives_a_failsafe_switch():
    a = ModeAnnouncer(FlightMode.STABILIZED)
    assert not a.update(FlightMode.STABILIZED)
    assert a.update(FlightMode.AUTO_TAKEOFF, by_user=True) and a.intended is FlightMode.AUTO_TAKEOFF
    assert a.update(FlightMode.AUTO_LOITER) and a.intended is FlightMode.AUTO_LOITER  # takeoff ends in Hold
    assert a.update(FlightMode.AUTO_MISSION, by_user=True)
    assert a.update(FlightMode.AUTO_RTL, failsafe="battery low (20 %)")  # the failsafe switches
    assert (a.mode, a.intended) == (FlightMode.AUTO_RTL, FlightMode.AUTO_MISSION)
    assert a.update(FlightMode.AUTO_LAND, failsafe="battery critical (5 %)")  # a second one, still not chosen
    assert a.intended is FlightMode.AUTO_MISSION
    assert a.update(FlightMode.POSCTL, by_user=True, failsafe="battery critical (5 %)")  # the pilot takes over
    assert a.intended is FlightMode.POSCTL
    # a failsafe that fired earlier (warning only) and lasts does not make later commander changes failsafes
    b = ModeAnnouncer(FlightMode.AUTO_TAKEOFF)
    assert not b.update(FlightMode.AUTO_TAKEOFF, failsafe="battery low (20 %)")
    assert b.update(FlightMode.AUTO_LOITER, failsafe="battery low (20 %)") and b.intended is FlightMode.AUTO_LOITER


# --- end to end over UDP --------------------------------------------------------------------------------
@pytest.fixture
def vehicle(spawn):
    """tri-sim + tri-autopilot in lockstep; a GcsClient (pymavlink `common`: 435/436 arrive as UNKNOWN_<id>)."""
    sim_port, gcs_port = free_udp_port(), free_udp_port()
    spawn("tri-sim", "--bind", f"127.0.0.1:{sim_port}", "--lockstep", "--quiet")
    spawn("tri-autopilot", "--sim", f"127.0.0.1:{sim_port}", "--gcs", f"udpout:127.0.0.1:{gcs_port}", "--lockstep",
          "--quiet")
    client = GcsClient(f"udpin:127.0.0.1:{gcs_port}")
    client.wait_heartbeat(15)
    yield client
    client.close()


def _collect(client, kind, window_s):
    found = []
    client.wait(lambda m: m.get_type() == kind and found.append(decode(m.get_msgbuf())) and False, window_s)
    return found


def _request(client, msg_id, param2=0):
    client.mav.command_long_send(1, 1, mav.MAV_CMD_REQUEST_MESSAGE, 0, msg_id, param2, 0, 0, 0, 0, 0)


def _set_when_ready(client, command, params, timeout_s=20.0):
    """Retry while the vehicle's estimate is still converging (TEMPORARILY_REJECTED)."""
    deadline = time.monotonic() + timeout_s
    while True:
        result = client.command(command, params)
        if result != mav.MAV_RESULT_TEMPORARILY_REJECTED or time.monotonic() > deadline:
            return result
        client.pump(0.2)


def test_available_modes_current_mode_and_set_standard_mode_over_udp(vehicle):
    c = vehicle
    events = []
    c.listeners.append(lambda m: events.append(m))

    _request(c, AVAILABLE_MODES.id, 0)
    entries = _collect(c, "UNKNOWN_435", 1.0)
    acks = [m for m in events if m.get_type() == "COMMAND_ACK" and m.command == mav.MAV_CMD_REQUEST_MESSAGE]
    assert [a.result for a in acks] == [mav.MAV_RESULT_ACCEPTED]
    assert [e.mode_index for e in entries] == list(range(1, N_MODES + 1))
    assert {e.number_modes for e in entries} == {N_MODES}
    by_mode = {FlightMode(e.custom_mode): e for e in entries}
    assert set(by_mode) == set(FlightMode)
    for mode, e in by_mode.items():
        assert e.mode_name in ("", mode_name(mode))
        assert e.mode_name or e.standard_mode != mav.MAV_STANDARD_MODE_NON_STANDARD
    assert by_mode[FlightMode.ALTCTL].standard_mode == mav.MAV_STANDARD_MODE_ALTITUDE_HOLD
    assert by_mode[FlightMode.OFFBOARD].mode_name == "Offboard"

    _request(c, AVAILABLE_MODES.id, 4)  # QGroundControl asks one index at a time
    one = _collect(c, "UNKNOWN_435", 0.5)
    assert len(one) == 1 and one[0].mode_index == 4 and one[0].custom_mode == entries[3].custom_mode
    _request(c, AVAILABLE_MODES.id, N_MODES + 1)
    assert c.wait_type("COMMAND_ACK", 2, lambda m: m.command == mav.MAV_CMD_REQUEST_MESSAGE).result == \
        mav.MAV_RESULT_DENIED

    _request(c, CURRENT_MODE.id)
    now = decode(c.wait_type("UNKNOWN_436", 2).get_msgbuf())
    assert (now.custom_mode, now.intended_custom_mode) == (FlightMode.STABILIZED, FlightMode.STABILIZED)
    assert now.standard_mode == mav.MAV_STANDARD_MODE_NON_STANDARD

    # DO_SET_STANDARD_MODE end to end: CURRENT_MODE goes out on the change, before the command's ACK
    events.clear()
    result = _set_when_ready(c, mav.MAV_CMD_DO_SET_STANDARD_MODE, (mav.MAV_STANDARD_MODE_ALTITUDE_HOLD,))
    assert result.accepted and "mode: Altitude" in result.reason, result.describe()
    kinds = [m.get_type() for m in events]
    ack_at = max(i for i, m in enumerate(events) if m.get_type() == "COMMAND_ACK"
                 and m.command == mav.MAV_CMD_DO_SET_STANDARD_MODE and m.result == mav.MAV_RESULT_ACCEPTED)
    changes = [decode(m.get_msgbuf()) for m in events[:ack_at] if m.get_type() == "UNKNOWN_436"]
    assert changes, kinds
    assert (changes[-1].standard_mode, changes[-1].custom_mode, changes[-1].intended_custom_mode) == \
        (mav.MAV_STANDARD_MODE_ALTITUDE_HOLD, FlightMode.ALTCTL, FlightMode.ALTCTL)
    assert c.latest["HEARTBEAT"].custom_mode == FlightMode.ALTCTL or \
        c.wait_type("HEARTBEAT", 2, lambda m: m.custom_mode == FlightMode.ALTCTL)

    refused = c.command(mav.MAV_CMD_DO_SET_STANDARD_MODE, (mav.MAV_STANDARD_MODE_ORBIT,))
    assert refused == mav.MAV_RESULT_UNSUPPORTED
    events.clear()
    assert c.command(mav.MAV_CMD_DO_SET_MODE, (1, 7, 0)).accepted  # PX4 Stabilized: no standard mode
    stabilized = [decode(m.get_msgbuf()) for m in events if m.get_type() == "UNKNOWN_436"]
    assert stabilized and (stabilized[-1].custom_mode, stabilized[-1].standard_mode) == \
        (FlightMode.STABILIZED, mav.MAV_STANDARD_MODE_NON_STANDARD)

    # and the low-rate stream (sim time: lockstep runs as fast as the processes can)
    start = c.sim_time_s
    streamed = []
    while c.sim_time_s < start + 8.0:
        streamed += [m for m in c.pump(0.05) if m.get_type() == "UNKNOWN_436"]
    assert abs(len(streamed) - 8.0 * CURRENT_MODE_HZ) <= 1, len(streamed)
    assert {decode(m.get_msgbuf()).custom_mode for m in streamed} == {FlightMode.STABILIZED}
