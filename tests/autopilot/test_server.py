"""tri-autopilot + tri-sim as real processes; pymavlink as the ground station, over real UDP."""
import math
import os
import socket
import struct
import time

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from pymavlink.generator.mavcrc import x25crc  # noqa: E402

from gcs_tools.connection import GcsClient, GcsError  # noqa: E402
from tests.conftest import free_udp_port  # noqa: E402

mav = mavutil.mavlink


@pytest.fixture
def vehicle(spawn):
    """Start sim + autopilot; yields a function that opens pymavlink connections to it."""
    state = {}

    def start(*ap_args, sim_args=(), realtime=False):
        sim_port, gcs_port = free_udp_port(), free_udp_port()
        mode = "--realtime" if realtime else "--lockstep"
        state["sim"] = spawn("tri-sim", "--bind", f"127.0.0.1:{sim_port}", mode, "--quiet", *sim_args)
        state["ap"] = spawn("tri-autopilot", "--sim", f"127.0.0.1:{sim_port}", "--gcs",
                            f"udpout:127.0.0.1:{gcs_port}", mode, "--quiet", *ap_args)
        state["sim_port"] = sim_port
        client = GcsClient(f"udpin:127.0.0.1:{gcs_port}")
        state["client"] = client
        client.wait_heartbeat(15)
        return client

    yield start, state
    if "client" in state:
        state["client"].close()


def _acks(client, command, window_s=0.5):
    found = []
    client.wait(lambda m: m.get_type() == "COMMAND_ACK" and m.command == command and found.append(m) and False,
                window_s)
    return found


def test_qgroundcontrol_connect_sequence_within_5s(vehicle):
    start, _ = vehicle
    t0 = time.monotonic()
    c = start()
    hb = c.latest["HEARTBEAT"]
    assert (hb.type, hb.autopilot) == (mav.MAV_TYPE_TRICOPTER, mav.MAV_AUTOPILOT_GENERIC)
    assert hb.get_srcComponent() == mav.MAV_COMP_ID_AUTOPILOT1
    for cmd, param1 in ((mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION),
                        (mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1)):
        c.mav.command_long_send(1, 1, cmd, 0, param1, 0, 0, 0, 0, 0, 0)
        version = c.wait_type("AUTOPILOT_VERSION", 2)
        assert version.capabilities & mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        assert version.capabilities & mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT
        assert version.capabilities & mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
        assert c.wait_type("COMMAND_ACK", 2, lambda m: m.command == cmd).result == mav.MAV_RESULT_ACCEPTED
    # PROTOCOL_VERSION (300) is not in pymavlink's dialect: it arrives as UNKNOWN_300; check its CRC here
    c.mav.command_long_send(1, 1, mav.MAV_CMD_REQUEST_MESSAGE, 0, 300, 0, 0, 0, 0, 0, 0)
    proto = c.wait_type("UNKNOWN_300", 2)
    assert proto is not None
    frame = bytes(proto.get_msgbuf())
    payload = frame[10:-2] + bytes(22 - len(frame[10:-2]))
    assert struct.unpack("<HHH", payload[:6]) == (200, 100, 200)
    assert x25crc(frame[1:-2] + bytes([217])).crc == struct.unpack("<H", frame[-2:])[0]
    assert c.wait_type("COMMAND_ACK", 2, lambda m: m.command == mav.MAV_CMD_REQUEST_MESSAGE).result == 0
    c.mav.command_long_send(1, 1, mav.MAV_CMD_REQUEST_MESSAGE, 0, mav.MAVLINK_MSG_ID_CAMERA_INFORMATION, 0, 0, 0, 0,
                            0, 0)
    acks = _acks(c, mav.MAV_CMD_REQUEST_MESSAGE)
    assert [a.result for a in acks] == [mav.MAV_RESULT_UNSUPPORTED]
    params = c.param_list(timeout_s=4)
    assert "FTC_C2_P" in params and "SYS_FAILURE_EN" in params and "SIM_SRV_STK_DEG" in params
    for mission_type in (mav.MAV_MISSION_TYPE_MISSION, mav.MAV_MISSION_TYPE_FENCE, mav.MAV_MISSION_TYPE_RALLY):
        c.mav.mission_request_list_send(1, 1, mission_type)
        count = c.wait_type("MISSION_COUNT", 2, lambda m, mt=mission_type: m.mission_type == mt)
        assert count.count == 0
    assert time.monotonic() - t0 < 5.0 + 2.0  # + process start-up; the sequence itself is well under 5 s


def test_parameter_download_has_fixed_count_and_indices(vehicle):
    start, _ = vehicle
    c = start()
    c.mav.param_request_list_send(1, 1)
    seen = {}
    while True:
        m = c.wait_type("PARAM_VALUE", 1.0)
        if m is None:
            break
        seen[m.param_index] = (m.param_id, m.param_count)
    counts = {count for _, count in seen.values()}
    assert len(counts) == 1 and sorted(seen) == list(range(counts.pop()))


@pytest.mark.parametrize("name,value,why", [
    ("FTC_C2_P", float("nan"), "finite"), ("FTC_C2_P", float("inf"), "finite"), ("FTC_C2_P", -1.0, "outside"),
    ("FTC_P", 4.0, "odd"), ("FTC_TILT_LO", -25.0, "det"), ("CTL_MODE", 1.5, "integer")])
def test_bad_parameter_values_are_rejected_with_old_value_echoed(vehicle, name, value, why):
    start, _ = vehicle
    c = start()
    old = c.param_get(name)
    echoed, reason = c.param_set(name, value)
    assert echoed == old and reason is not None and why in reason
    assert c.param_get(name) == old


def test_parameter_set_reaches_the_controller_and_is_echoed(vehicle):
    start, _ = vehicle
    c = start()
    echoed, reason = c.param_set("FTC_C2_P", 3.5)
    assert reason is None and echoed == pytest.approx(3.5)
    assert c.param_get("FTC_C2_P") == pytest.approx(3.5)
    marker = len(c.statustexts)
    c.mav.param_set_send(1, 1, b"NO_SUCH_PARAM", 1.0, mav.MAV_PARAM_TYPE_REAL32)
    assert c.wait_type("PARAM_VALUE", 0.5, lambda m: m.param_id == "NO_SUCH_PARAM") is None
    assert c.wait(lambda m: m.get_type() == "STATUSTEXT" and "unknown" in m.text, 1.0) or any(
        "unknown" in t for t in c.statustexts[marker:])


def _rate(c, kind, sim_s=2.0):
    t0 = c.sim_time_s
    stamps = []
    c.wait(lambda m: (m.get_type() == kind and stamps.append(c.sim_time_s)) or c.sim_time_s > t0 + sim_s, 30)
    return len(stamps) / sim_s


def test_message_interval_changes_the_received_rate(vehicle):
    start, _ = vehicle
    c = start()
    assert _rate(c, "ATTITUDE") == pytest.approx(50, rel=0.1)
    assert c.set_message_rate(mav.MAVLINK_MSG_ID_ATTITUDE, 200) == mav.MAV_RESULT_ACCEPTED
    assert _rate(c, "ATTITUDE") == pytest.approx(200, rel=0.1)
    assert c.set_message_rate(mav.MAVLINK_MSG_ID_ATTITUDE, 1000) == mav.MAV_RESULT_ACCEPTED
    assert _rate(c, "ATTITUDE") == pytest.approx(500, rel=0.1)  # capped at the loop rate
    c.set_message_rate(mav.MAVLINK_MSG_ID_ATTITUDE, 0)
    c.pump(0.2)
    assert _rate(c, "ATTITUDE", 1.0) == 0


def test_fault_injection_denied_then_accepted_with_one_ack_each(vehicle):
    start, _ = vehicle
    c = start()
    args = (mav.FAILURE_UNIT_SYSTEM_SERVO, mav.FAILURE_TYPE_STUCK, 1, 0, 0, 0, 0)
    c.mav.command_long_send(1, 1, mav.MAV_CMD_INJECT_FAILURE, 0, *args)
    assert [a.result for a in _acks(c, mav.MAV_CMD_INJECT_FAILURE, 1.0)] == [mav.MAV_RESULT_DENIED]
    assert c.param_set("SYS_FAILURE_EN", 1)[1] is None
    c.mav.command_long_send(1, 1, mav.MAV_CMD_INJECT_FAILURE, 0, *args)
    c.mav.command_long_send(1, 1, mav.MAV_CMD_INJECT_FAILURE, 1, *args)  # a retransmission
    acks = _acks(c, mav.MAV_CMD_INJECT_FAILURE, 1.5)
    assert [a.result for a in acks] == [mav.MAV_RESULT_ACCEPTED]
    assert any("stuck" in t for t in c.statustexts)
    c.mav.command_long_send(1, 1, mav.MAV_CMD_IMAGE_START_CAPTURE, 0, 0, 0, 0, 0, 0, 0, 0)
    assert [a.result for a in _acks(c, mav.MAV_CMD_IMAGE_START_CAPTURE)] == [mav.MAV_RESULT_UNSUPPORTED]


def test_arming_makes_the_motors_spin(vehicle):
    start, _ = vehicle
    c = start()
    c.set_message_rate(mav.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, 50)
    idle = c.wait_type("SERVO_OUTPUT_RAW", 2)
    assert (idle.servo1_raw, idle.servo4_raw) == (1000, 1500)
    assert c.latest["HEARTBEAT"].base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED == 0
    assert c.arm(True) == mav.MAV_RESULT_ACCEPTED
    hb = c.wait(lambda m: m.get_type() == "HEARTBEAT" and m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED, 3)
    assert hb is not None
    c.param_set("SP_ROLL_DEG", 5.0)
    c.run = c.wait_sim_time(c.sim_time_s + 3.0, 30)
    assert math.degrees(c.latest["ATTITUDE"].roll) == pytest.approx(5.0, abs=0.3)


def test_missions_fences_and_rally_points_round_trip(vehicle):
    start, _ = vehicle
    c = start()
    commands = {mav.MAV_MISSION_TYPE_MISSION: (mav.MAV_CMD_NAV_WAYPOINT, 0.0),
                mav.MAV_MISSION_TYPE_FENCE: (mav.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, 500.0),
                mav.MAV_MISSION_TYPE_RALLY: (mav.MAV_CMD_NAV_RALLY_POINT, 0.0)}
    for mission_type, (command, param1) in commands.items():
        c.mav.mission_count_send(1, 1, 2, mission_type)
        for seq in range(2):
            req = c.wait_type("MISSION_REQUEST_INT", 2, lambda m: m.seq == seq)
            assert req is not None and req.mission_type == mission_type
            c.mav.mission_item_int_send(1, 1, seq, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command,
                                        0, 1, param1, 0, 0, 0, 473977420 + seq, 85455940, 10.0 + seq, mission_type)
        ack = c.wait_type("MISSION_ACK", 2)
        assert ack.type == mav.MAV_MISSION_ACCEPTED and ack.mission_type == mission_type, ack.type
        c.mav.mission_request_list_send(1, 1, mission_type)
        assert c.wait_type("MISSION_COUNT", 2, lambda m, mt=mission_type: m.mission_type == mt).count == 2
        c.mav.mission_request_int_send(1, 1, 1, mission_type)
        item = c.wait_type("MISSION_ITEM_INT", 2)
        assert (item.x, item.z) == (473977421, 11.0)
    _upload(c, [(mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 31337, 0.0, 473977420, 85455940, 10.0)])
    refused = c.wait_type("MISSION_ACK", 2)
    assert refused.type == mav.MAV_MISSION_UNSUPPORTED  # an unknown command: refused, the old mission kept
    assert any("31337" in t or "unsupported" in t.lower() for t in c.statustexts), c.statustexts[-3:]
    c.mav.mission_request_list_send(1, 1, mav.MAV_MISSION_TYPE_MISSION)
    assert c.wait_type("MISSION_COUNT", 2, lambda m: m.mission_type == 0).count == 2
    c.mav.mission_clear_all_send(1, 1, mav.MAV_MISSION_TYPE_ALL)
    assert c.wait_type("MISSION_ACK", 2).type == mav.MAV_MISSION_ACCEPTED
    c.mav.mission_request_list_send(1, 1, mav.MAV_MISSION_TYPE_MISSION)
    assert c.wait_type("MISSION_COUNT", 2).count == 0


def _upload(c, items, mission_type=0):
    """MISSION_COUNT, then each item as asked for; returns nothing (the caller reads the MISSION_ACK)."""
    c.mav.mission_count_send(1, 1, len(items), mission_type)
    for seq, (frame, command, param1, x, y, z) in enumerate(items):
        req = c.wait_type("MISSION_REQUEST_INT", 2, lambda m, s=seq: m.seq == s)
        assert req is not None, f"no request for item {seq}"
        c.mav.mission_item_int_send(1, 1, seq, frame, command, 0, 1, param1, 0, 0, math.nan, x, y, z, mission_type)


def test_signing_refuses_unsigned_writes_but_telemetry_flows(vehicle):
    key = bytes(range(32))
    start, _ = vehicle
    c = start("--signing-key", key.hex())
    assert c.wait_type("ATTITUDE", 2) is not None  # telemetry flows to an unsigned GCS
    old = c.param_get("FTC_C2_P")
    echoed, reason = c.param_set("FTC_C2_P", 4.0)
    assert echoed == old and reason is not None
    assert c.arm(True) == mav.MAV_RESULT_DENIED
    c.conn.setup_signing(key, sign_outgoing=True)
    echoed, reason = c.param_set("FTC_C2_P", 4.0)
    assert reason is None and echoed == pytest.approx(4.0)
    assert c.arm(True) == mav.MAV_RESULT_ACCEPTED


def test_several_gcs_endpoints_at_once(spawn):
    sim_port, p1, p2 = free_udp_port(), free_udp_port(), free_udp_port()
    spawn("tri-sim", "--bind", f"127.0.0.1:{sim_port}", "--quiet")
    spawn("tri-autopilot", "--sim", f"127.0.0.1:{sim_port}", "--gcs", f"udpout:127.0.0.1:{p1}",
          "--gcs", f"udpin:127.0.0.1:{p2}", "--quiet")
    a = GcsClient(f"udpin:127.0.0.1:{p1}")
    b = GcsClient(f"udpout:127.0.0.1:{p2}")
    try:
        a.wait_heartbeat(15)
        b.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        b.wait_heartbeat(5)
        assert b.param_set("FTC_B0", 0.9)[1] is None
        assert a.param_get("FTC_B0") == pytest.approx(0.9)
    finally:
        a.close()
        b.close()


def test_a_batched_gcs_endpoint_gets_the_same_telemetry_in_fewer_datagrams(spawn):
    """--gcs-batched: the stream messages of several ticks in one datagram (the lockstep runs ahead of the
    4 ms a datagram may wait to fill); the same messages, at the same rates and none missing, as the plain
    endpoint beside it gets one per datagram."""
    sim_port, plain_port, batched_port = free_udp_port(), free_udp_port(), free_udp_port()
    socks = {}
    for name, port in (("plain", plain_port), ("batched", batched_port)):
        socks[name] = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        socks[name].setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
        socks[name].bind(("127.0.0.1", port))
        socks[name].settimeout(0.2)
    spawn("tri-sim", "--bind", f"127.0.0.1:{sim_port}", "--lockstep", "--quiet")
    spawn("tri-autopilot", "--sim", f"127.0.0.1:{sim_port}", "--gcs", f"udpout:127.0.0.1:{plain_port}",
          "--gcs-batched", f"udpout:127.0.0.1:{batched_port}", "--lockstep", "--quiet")
    seen = {name: {"datagrams": 0, "types": {}, "sim_ms": [], "most_ticks": 0} for name in socks}
    parsers = {name: mav.MAVLink(None) for name in socks}
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and min(len(seen[n]["sim_ms"]) for n in socks) < 400:
        for name, sock in socks.items():
            try:
                data = sock.recv(65535)
            except socket.timeout:
                continue
            seen[name]["datagrams"] += 1
            ticks = 0
            for msg in parsers[name].parse_buffer(data) or []:
                kind = msg.get_type()
                seen[name]["types"][kind] = seen[name]["types"].get(kind, 0) + 1
                if kind == "ATTITUDE":
                    seen[name]["sim_ms"].append(msg.time_boot_ms)
                    ticks += 1
            seen[name]["most_ticks"] = max(seen[name]["most_ticks"], ticks)
    for sock in socks.values():
        sock.close()
    plain, batched = seen["plain"], seen["batched"]
    assert len(plain["sim_ms"]) >= 400 and len(batched["sim_ms"]) >= 400, (plain["types"], batched["types"])
    streamed = ("ATTITUDE", "SERVO_OUTPUT_RAW", "NAMED_VALUE_FLOAT", "ATTITUDE_QUATERNION")
    for name in (plain, batched):  # ATTITUDE at its 50 Hz of sim time, and the other streams beside it
        span_s = (name["sim_ms"][-1] - name["sim_ms"][0]) / 1000
        assert (len(name["sim_ms"]) - 1) / span_s == pytest.approx(50.0, rel=0.02)
        assert all(name["types"].get(kind, 0) >= len(name["sim_ms"]) - 5 for kind in streamed), name["types"]
    assert plain["datagrams"] >= sum(plain["types"].values())  # one message per datagram
    assert batched["datagrams"] * 3 < sum(batched["types"].values())  # several per datagram
    assert batched["most_ticks"] >= 2  # … of several ticks
    gaps = np.diff(batched["sim_ms"])
    assert gaps.min() == gaps.max() == 20, (gaps.min(), gaps.max())  # in order, none lost or held back for good


def test_garbage_flood_leaves_telemetry_rates_unchanged(vehicle):
    """10 000 random datagrams at a GCS port (udpin) of a real-time autopilot."""
    start, _ = vehicle
    flood_port = free_udp_port()
    c = start("--gcs", f"udpin:127.0.0.1:{flood_port}", realtime=True)

    def rates(duration_s=3.0):
        counts = {"HEARTBEAT": 0, "ATTITUDE": 0}
        end = time.monotonic() + duration_s
        while time.monotonic() < end:
            for m in c.pump(0.05):
                if m.get_type() in counts:
                    counts[m.get_type()] += 1
        return {k: v / duration_s for k, v in counts.items()}

    before = rates()
    junk = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    during = {"ATTITUDE": 0}
    t0 = time.monotonic()
    for i in range(10000):
        junk.sendto(os.urandom(20 + i % 200), ("127.0.0.1", flood_port))
        if i % 200 == 0:
            during["ATTITUDE"] += sum(m.get_type() == "ATTITUDE" for m in c.pump(0.0))
    flood_s = time.monotonic() - t0
    after = rates()
    assert before["ATTITUDE"] == pytest.approx(50, rel=0.15)
    assert after["ATTITUDE"] == pytest.approx(before["ATTITUDE"], rel=0.15)
    assert after["HEARTBEAT"] == pytest.approx(before["HEARTBEAT"], abs=0.5)
    if flood_s > 1.0:  # long enough to measure the rate during the flood itself
        assert during["ATTITUDE"] / flood_s == pytest.approx(before["ATTITUDE"], rel=0.3)
    c.pump(0.5)
    assert c.latest["SYS_STATUS"].errors_comm > 0  # the garbage was seen and counted


def test_sim_link_loss_triggers_and_clears_the_failsafe(vehicle, spawn):
    start, state = vehicle
    c = start(realtime=True)
    assert c.wait_armable(5.0)
    assert c.arm(True) == mav.MAV_RESULT_ACCEPTED
    state["sim"].stop()
    text = c.wait(lambda m: m.get_type() == "STATUSTEXT" and "failsafe" in m.text, 3)
    assert text is not None and text.severity == mav.MAV_SEVERITY_CRITICAL
    status = c.wait_type("SYS_STATUS", 3)
    assert not status.onboard_control_sensors_health & mav.MAV_SYS_STATUS_SENSOR_3D_GYRO
    hb = c.wait_type("HEARTBEAT", 3)
    assert hb.system_status == mav.MAV_STATE_CRITICAL
    assert c.arm(False) == mav.MAV_RESULT_ACCEPTED
    refused = c.arm(True)  # no arming without sensor data
    assert refused == mav.MAV_RESULT_TEMPORARILY_REJECTED and "no sensor data" in refused.describe(), refused.describe()
    spawn("tri-sim", "--bind", f"127.0.0.1:{state['sim_port']}", "--realtime", "--quiet")
    assert c.wait(lambda m: m.get_type() == "STATUSTEXT" and "restored" in m.text, 5) is not None
    status = c.wait(lambda m: m.get_type() == "SYS_STATUS"
                    and m.onboard_control_sensors_health & mav.MAV_SYS_STATUS_SENSOR_3D_GYRO, 3)
    assert status is not None
    assert c.wait_type("ATTITUDE", 2) is not None


def test_a_sim_that_starts_after_the_autopilot_gave_up_waiting_still_lists_its_parameters(spawn):
    """fetch_sim_parameters waits 2 s; a sim that starts later (a busy machine) is asked again."""
    sim_port, gcs_port = free_udp_port(), free_udp_port()
    spawn("tri-autopilot", "--sim", f"127.0.0.1:{sim_port}", "--gcs", f"udpout:127.0.0.1:{gcs_port}", "--quiet")
    c = GcsClient(f"udpin:127.0.0.1:{gcs_port}")
    try:
        assert c.wait_heartbeat(15) is not None  # it serves GCSs: its own wait for the sim is over
        with pytest.raises(GcsError, match="SIM_SPEEDUP"):
            c.param_get("SIM_SPEEDUP", timeout_s=1.0)
        spawn("tri-sim", "--bind", f"127.0.0.1:{sim_port}", "--quiet")
        deadline = time.monotonic() + 10.0
        value = None
        while value is None and time.monotonic() < deadline:
            try:
                value = c.param_get("SIM_SPEEDUP", timeout_s=1.0)
            except GcsError:
                pass
        assert value is not None and value >= 0.0
        assert c.param_set("SIM_SRV_STK_DEG", -2.5)[1] is None
    finally:
        c.close()


def test_autopilot_exits_cleanly_on_sigint(vehicle):
    import signal

    start, state = vehicle
    start()
    state["ap"].p.send_signal(signal.SIGINT)
    assert state["ap"].p.wait(timeout=5) == 0


NAN = float("nan")


@pytest.mark.parametrize("command,params,expected", [
    (mav.MAV_CMD_COMPONENT_ARM_DISARM, (NAN,), mav.MAV_RESULT_DENIED),
    (mav.MAV_CMD_SET_MESSAGE_INTERVAL, (NAN, 1e5), mav.MAV_RESULT_DENIED),
    (mav.MAV_CMD_SET_MESSAGE_INTERVAL, (mav.MAVLINK_MSG_ID_ATTITUDE, NAN), mav.MAV_RESULT_DENIED),
    (mav.MAV_CMD_GET_MESSAGE_INTERVAL, (float("inf"),), mav.MAV_RESULT_DENIED),
    (mav.MAV_CMD_REQUEST_MESSAGE, (NAN,), mav.MAV_RESULT_UNSUPPORTED),
    (mav.MAV_CMD_REQUEST_MESSAGE, (1e30,), mav.MAV_RESULT_UNSUPPORTED),
    (mav.MAV_CMD_INJECT_FAILURE, (NAN, NAN, NAN), mav.MAV_RESULT_UNSUPPORTED),
    (mav.MAV_CMD_INJECT_FAILURE, (mav.FAILURE_UNIT_SYSTEM_SERVO, mav.FAILURE_TYPE_STUCK, 3), mav.MAV_RESULT_DENIED),
    (mav.MAV_CMD_DO_SET_ROI, (NAN,) * 7, mav.MAV_RESULT_UNSUPPORTED),
])
def test_bad_command_parameters_get_a_result_and_the_vehicle_lives_on(vehicle, command, params, expected):
    start, state = vehicle
    c = start()
    c.param_set("SYS_FAILURE_EN", 1)
    result = c.command(command, params)
    assert result == expected, result.describe()
    if command == mav.MAV_CMD_INJECT_FAILURE:
        assert result.reason.startswith("SIM: "), result.reason  # the sim's own words, relayed whole
    assert c.param_get("FTC_C2_P") == pytest.approx(2.64)  # both processes still serve
    assert state["ap"].p.poll() is None and state["sim"].p.poll() is None


def test_parameters_and_mission_survive_kill_9(spawn, private_storage):
    """A killed autopilot comes back with what it had stored (atomic files), and a reset clears it."""
    sim_port, gcs_port = free_udp_port(), free_udp_port()
    spawn("tri-sim", "--bind", f"127.0.0.1:{sim_port}", "--quiet")
    args = ("--sim", f"127.0.0.1:{sim_port}", "--gcs", f"udpout:127.0.0.1:{gcs_port}", "--quiet")
    first = spawn("tri-autopilot", *args)
    c = GcsClient(f"udpin:127.0.0.1:{gcs_port}")
    try:
        c.wait_heartbeat(15)
        assert c.param_set("FTC_C2_P", 3.0)[1] is None
        _upload(c, [(mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mav.MAV_CMD_NAV_WAYPOINT, 0.0, 473977420 + i, 85455940,
                     10.0 + i) for i in range(3)])
        assert c.wait_type("MISSION_ACK", 2).type == mav.MAV_MISSION_ACCEPTED
        first.p.kill()
        first.p.wait()
        spawn("tri-autopilot", *args)
        c.latest.pop("HEARTBEAT", None)
        c.wait_heartbeat(15)
        assert c.param_get("FTC_C2_P") == pytest.approx(3.0)
        c.mav.mission_request_list_send(1, 1, 0)
        assert c.wait_type("MISSION_COUNT", 2, lambda m: m.mission_type == 0).count == 3
        c.mav.mission_request_int_send(1, 1, 2, 0)
        assert c.wait_type("MISSION_ITEM_INT", 2).x == 473977422
        assert c.command(mav.MAV_CMD_PREFLIGHT_STORAGE, (2,)).accepted  # reset parameters to defaults
        assert c.param_get("FTC_C2_P") == pytest.approx(2.64)
    finally:
        c.close()
    assert "FTC_C2_P" not in (private_storage / "tri1" / "params.json").read_text()  # the reset reached the disk


def test_a_float_mission_item_with_nan_coordinates_is_refused_and_the_vehicle_lives_on(vehicle):
    start, state = vehicle
    c = start()
    c.mav.mission_count_send(1, 1, 1, 0)
    assert c.wait_type("MISSION_REQUEST_INT", 2) is not None
    c.mav.mission_item_send(1, 1, 0, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, mav.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, 0,
                            math.nan, 8.5, 10.0, 0)
    assert c.wait_type("MISSION_ACK", 2).type == mav.MAV_MISSION_INVALID_PARAM5_X
    assert any("not a number" in t for t in c.statustexts)
    assert c.param_get("FTC_C2_P") == pytest.approx(2.64) and state["ap"].p.poll() is None
