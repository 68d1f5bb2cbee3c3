"""tri-sim as a real process over real UDP: lockstep, determinism, garbage, injection, re-sync."""
import math
import os
import socket
import time

import pytest

from autopilot.mavio import mav
from tests.conftest import free_udp_port, recv_until


HELLO = mav.MAVLink_heartbeat_message(15, 0, 0, 0, 3, 3)


def _step(link, sensor, controls=(0.05, 0.05, 0.1, 0.0)):
    link.send(mav.MAVLink_hil_actuator_controls_message(sensor.time_usec, list(controls) + [0.0] * 12, 0, 1))


def _fly(link, steps, controls_for=lambda k: (0.05 * (k % 7), 0.03, 0.1, 0.2)):
    """Answer `steps` lockstep sensor packets; returns the truth states received, one per sim time.
    A step the sim sends again (its reply came late: the sim re-sends after 0.1 s) is answered again."""
    states: dict[int, tuple] = {}
    expected = None
    while len(states) < steps:
        msg = recv_until(link, lambda m: m.get_type() in ("HIL_SENSOR", "HIL_STATE_QUATERNION"), 5.0,
                         hello=HELLO if expected is None else None)
        assert msg is not None, f"no sensor packet after {len(states)} steps"
        if msg.get_type() == "HIL_STATE_QUATERNION":
            states[msg.time_usec] = (msg.time_usec, tuple(msg.attitude_quaternion), msg.rollspeed, msg.pitchspeed,
                                     msg.yawspeed)
            continue
        if expected is not None and msg.time_usec == expected - 2000:
            _step(link, msg, controls_for(len(states) - 1))  # the same step again: the same answer
            continue
        assert expected is None or msg.time_usec == expected, "lockstep: sim time advances one period per reply"
        _step(link, msg, controls_for(len(states)))
        expected = msg.time_usec + 2000
    return list(states.values())


def test_lockstep_is_deterministic_over_udp(spawn, fake_autopilot, tmp_path):
    scenario = tmp_path / "noisy.toml"
    scenario.write_text('name = "noisy"\n[noise]\ngyro_rad_s = 0.01\naccel_m_s2 = 0.2\nmag_gauss = 0.01\n'
                        '[disturbance]\nrandom_std = [0.3, 0.3, 0.3]\n')
    runs = []
    for _ in range(2):
        port = free_udp_port()
        sim = spawn("tri-sim", "--bind", f"127.0.0.1:{port}", "--scenario", scenario, "--seed", 42, "--quiet")
        runs.append(_fly(fake_autopilot(port), 1500))
        assert sim.stop() == 0
    assert runs[0] == runs[1]
    assert runs[0][-1][1] != runs[0][0][1]  # the vehicle did move: the comparison is not vacuous


def test_every_message_of_a_step_has_the_next_sequence_number(spawn):
    """MAVLink counts `seq` up per message: a receiver counts lost packets by it. The frames of one sensor
    datagram and the datagrams after it follow on; a step the sim sends again carries the same numbers."""
    port = free_udp_port()
    spawn("tri-sim", "--bind", f"127.0.0.1:{port}", "--quiet")
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.3)
    ours = mav.MAVLink(None, 1, 1)
    seqs, previous = [], None
    deadline = time.monotonic() + 20
    try:
        while len(seqs) < 120 and time.monotonic() < deadline:
            try:
                data = sock.recv(65535)
            except socket.timeout:  # not listening yet (or a reply lost): say hello, the sim re-sends anyway
                sock.sendto(HELLO.pack(ours), ("127.0.0.1", port))
                continue
            msgs = mav.MAVLink(None).parse_buffer(data)
            sensor = [m for m in msgs if m.get_type() == "HIL_SENSOR"]
            if not sensor:
                continue
            if data != previous:  # not a re-sent step
                seqs += [m.get_seq() for m in msgs]
            previous = data
            sock.sendto(mav.MAVLink_hil_actuator_controls_message(sensor[0].time_usec, [0.1] * 3 + [0.0] * 13, 0, 1)
                        .pack(ours), ("127.0.0.1", port))
    finally:
        sock.close()
    assert all(b == (a + 1) % 256 for a, b in zip(seqs, seqs[1:])), seqs
    assert len(set(seqs)) > 100  # it did wrap past many numbers, not repeat one


def test_sim_waits_for_the_reply_and_resends(spawn, fake_autopilot):
    port = free_udp_port()
    spawn("tri-sim", "--bind", f"127.0.0.1:{port}", "--quiet")
    link = fake_autopilot(port)
    first = recv_until(link, lambda m: m.get_type() == "HIL_SENSOR", 5.0, hello=HELLO)
    again = recv_until(link, lambda m: m.get_type() == "HIL_SENSOR", 5.0)  # no reply sent: same step again
    assert first.time_usec == again.time_usec == 0


def test_garbage_does_not_stop_the_sim(spawn, fake_autopilot):
    port = free_udp_port()
    sim = spawn("tri-sim", "--bind", f"127.0.0.1:{port}")
    link = fake_autopilot(port)
    junk = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    for i in range(500):
        junk.sendto(os.urandom(1 + i % 300), ("127.0.0.1", port))
    junk.sendto(b"\xfd\x09\x00\x00\x00\x01\x01\x00\x00\x00" + b"\x00" * 11, ("127.0.0.1", port))  # bad CRC
    states = _fly(link, 200)
    assert states[-1][0] > states[0][0]
    assert sim.stop() == 0
    assert "bad datagrams ignored" in sim.output()


def test_inject_failure_acks_and_unknown_commands_are_unsupported(spawn, fake_autopilot):
    port = free_udp_port()
    spawn("tri-sim", "--bind", f"127.0.0.1:{port}", "--quiet")
    link = fake_autopilot(port)
    _fly(link, 5)
    link.send(mav.MAVLink_command_long_message(1, 160, mav.MAV_CMD_INJECT_FAILURE, 0,
                                               mav.FAILURE_UNIT_SYSTEM_SERVO, mav.FAILURE_TYPE_STUCK, 1, 0, 0, 0, 0))
    ack = recv_until(link, lambda m: m.get_type() == "COMMAND_ACK", 2.0)
    assert ack.command == mav.MAV_CMD_INJECT_FAILURE and ack.result == mav.MAV_RESULT_ACCEPTED
    link.send(mav.MAVLink_command_long_message(1, 160, mav.MAV_CMD_INJECT_FAILURE, 0,
                                               mav.FAILURE_UNIT_SYSTEM_MOTOR, mav.FAILURE_TYPE_OFF, 7, 0, 0, 0, 0))
    ack = recv_until(link, lambda m: m.get_type() == "COMMAND_ACK", 2.0)
    assert ack.result == mav.MAV_RESULT_DENIED  # there is no motor 7
    link.send(mav.MAVLink_command_long_message(1, 160, mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, 0))
    ack = recv_until(link, lambda m: m.get_type() == "COMMAND_ACK", 2.0)
    assert ack.command == mav.MAV_CMD_NAV_TAKEOFF and ack.result == mav.MAV_RESULT_UNSUPPORTED


def test_sim_parameters_reject_out_of_range_and_echo(spawn, fake_autopilot):
    port = free_udp_port()
    spawn("tri-sim", "--bind", f"127.0.0.1:{port}", "--quiet")
    link = fake_autopilot(port)
    setting = mav.MAVLink_param_set_message(1, 160, b"SIM_SRV_STK_DEG", -2.5, mav.MAV_PARAM_TYPE_REAL32)
    echo = recv_until(link, lambda m: m.get_type() == "PARAM_VALUE", 5.0, hello=setting)
    assert echo.param_id == "SIM_SRV_STK_DEG" and echo.param_value == -2.5
    link.send(mav.MAVLink_param_set_message(1, 160, b"SIM_SRV_STK_DEG", float("nan"), mav.MAV_PARAM_TYPE_REAL32))
    echo = recv_until(link, lambda m: m.get_type() == "PARAM_VALUE", 2.0)
    assert echo.param_value == -2.5  # NaN rejected, old value echoed


def test_restarted_autopilot_resyncs_without_restarting_the_sim(spawn, fake_autopilot):
    port = free_udp_port()
    spawn("tri-sim", "--bind", f"127.0.0.1:{port}", "--quiet")
    first = fake_autopilot(port)
    before = _fly(first, 50)
    first.close()  # the autopilot dies; a new one (new port) appears
    second = fake_autopilot(port)
    msg = recv_until(second, lambda m: m.get_type() == "HIL_SENSOR", 5.0, hello=HELLO)
    assert msg.time_usec >= before[-1][0]  # continues from where it was, not from 0
    _step(second, msg)
    nxt = recv_until(second, lambda m: m.get_type() == "HIL_SENSOR", 5.0)
    assert nxt.time_usec == msg.time_usec + 2000


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_sim_exits_cleanly_on_signals(spawn, sig):
    import select
    import signal
    import time

    port = free_udp_port()
    sim = spawn("tri-sim", "--bind", f"127.0.0.1:{port}")  # its "listening" line comes once it handles signals
    deadline = time.monotonic() + 30.0  # a cold start compiles the physics kernel (sim/physics.py)
    line = ""
    while "listening on" not in line and time.monotonic() < deadline:
        if select.select([sim.p.stdout], [], [], 0.5)[0]:
            line = sim.p.stdout.readline()
            if not line:
                break  # it exited
    assert "listening on" in line
    time.sleep(0.2)
    sim.p.send_signal(getattr(signal, sig))
    assert sim.p.wait(timeout=5) == 0


def test_scenario_sim_faults_act_inside_the_sim(spawn, fake_autopilot, tmp_path):
    """A [[sim_faults]] oscillation moves the servo while the autopilot commands 0°."""
    scenario = tmp_path / "osc.toml"
    scenario.write_text('name = "osc"\n[[sim_faults]]\nkind = "servo_oscillation"\nstart_s = 0.2\n'
                        'angle_deg = 0.0\namplitude_deg = 3.0\nfreq_hz = 2.0\n')
    port = free_udp_port()
    spawn("tri-sim", "--bind", f"127.0.0.1:{port}", "--scenario", scenario, "--quiet")
    link = fake_autopilot(port)
    tilts = []
    expected = None
    while len(tilts) < 60:
        msg = recv_until(link, lambda m: m.get_type() in ("HIL_SENSOR", "NAMED_VALUE_FLOAT"), 5.0,
                         hello=HELLO if expected is None else None)
        assert msg is not None
        if msg.get_type() == "NAMED_VALUE_FLOAT":
            tilts.append((msg.time_boot_ms, msg.value))
            continue
        _step(link, msg, (0.0, 0.0, 0.0, 0.0))
        expected = msg.time_usec + 2000
    before = [v for t, v in tilts if t < 200]
    after = [v for t, v in tilts if t > 250]
    assert before and all(v == 0.0 for v in before)
    assert max(after) == pytest.approx(3.0, abs=0.2) and min(after) == pytest.approx(-3.0, abs=0.2)


def _collect(link, steps, types):
    """Answer `steps` lockstep sensor packets; returns the messages of `types` by their sensor time."""
    seen, count, sensor_time = [], 0, None
    while count < steps:
        msg = recv_until(link, lambda m: m.get_type() in ("HIL_SENSOR", *types), 5.0,
                         hello=HELLO if sensor_time is None else None)
        assert msg is not None, f"nothing after {count} steps"
        if msg.get_type() == "HIL_SENSOR":
            sensor_time = msg.time_usec
            seen.append((sensor_time, msg))
            _step(link, msg, (0.0, 0.0, 0.0, 0.0))
            count += 1
        else:
            seen.append((sensor_time, msg))
    return seen


def test_gps_at_10_hz_battery_and_baro_over_udp(spawn, fake_autopilot):
    port = free_udp_port()
    spawn("tri-sim", "--bind", f"127.0.0.1:{port}", "--plant", "free", "--home=-33.8568,151.2153,20", "--quiet")
    seen = _collect(fake_autopilot(port), 260, ("HIL_GPS", "BATTERY_STATUS", "HIL_STATE_QUATERNION"))
    gps = [(t, m) for t, m in seen if m.get_type() == "HIL_GPS"]
    assert [t for t, _ in gps] == [0, 100_000, 200_000, 300_000, 400_000, 500_000]  # every 50th 2 ms step
    g = gps[-1][1]
    assert (g.fix_type, g.lat, g.lon, g.alt) == (3, -338568000, 1512153000, 20000) and g.satellites_visible > 0
    state = next(m for _, m in seen if m.get_type() == "HIL_STATE_QUATERNION")
    assert (state.lat, state.lon, state.alt) == (g.lat, g.lon, g.alt)  # the same home
    battery = [(t, m) for t, m in seen if m.get_type() == "BATTERY_STATUS"]
    assert [t for t, _ in battery] == [42_000, 142_000, 242_000, 342_000, 442_000]  # at 10 Hz, off the GPS's steps
    first = battery[0][1]  # 42 ms into a full pack: the load has sagged it a little
    assert first.voltages[:3] == [pytest.approx(4200, abs=10)] * 3 and first.battery_remaining >= 99
    sensors = [m for _, m in seen if m.get_type() == "HIL_SENSOR"]
    fresh = [bool(m.fields_updated & (1 << 9)) for m in sensors[:20]]
    assert fresh == [k % 10 == 0 for k in range(20)] and all(m.fields_updated & 0x1FF == 0x1FF for m in sensors)
    assert sensors[0].abs_pressure == pytest.approx(1010.83, abs=0.05)  # ISA at 20 m AMSL
    assert sensors[0].pressure_alt == pytest.approx(20.0, abs=0.01)


def test_wind_and_battery_drain_parameters_are_settable(spawn, fake_autopilot):
    port = free_udp_port()
    spawn("tri-sim", "--bind", f"127.0.0.1:{port}", "--quiet")
    link = fake_autopilot(port)
    for name, value in (("SIM_WIND_N", 4.5), ("SIM_WIND_E", -2.0), ("SIM_WIND_D", 0.5), ("SIM_WIND_GUST", 1.5),
                        ("SIM_BAT_DRAIN", 20.0)):
        setting = mav.MAVLink_param_set_message(1, 160, name.encode(), value, mav.MAV_PARAM_TYPE_REAL32)
        echo = recv_until(link, lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name, 5.0, hello=setting)
        assert echo.param_value == value
    link.send(mav.MAVLink_param_set_message(1, 160, b"SIM_WIND_GUST", -1.0, mav.MAV_PARAM_TYPE_REAL32))
    echo = recv_until(link, lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "SIM_WIND_GUST", 2.0)
    assert echo.param_value == 1.5  # a negative std is refused


def test_sim_speedup_holds_the_lockstep_to_its_pace_and_changes_live(spawn, fake_autopilot):
    """SIM_SPEEDUP caps the lockstep (for a GCS that cannot follow 15x). The checks are lower bounds on wall
    time, which a busy machine only makes larger; the second one fails if the live change did not apply."""
    port = free_udp_port()
    spawn("tri-sim", "--bind", f"127.0.0.1:{port}", "--quiet", "--param", "SIM_SPEEDUP=8")

    def wall_s_for(steps):
        started = time.monotonic()
        states = _fly(link, steps)
        return time.monotonic() - started, (states[-1][0] - states[0][0]) * 1e-6

    link = fake_autopilot(port)
    _fly(link, 10)
    wall, sim = wall_s_for(500)
    assert wall >= 0.95 * sim / 8.0
    link.send(mav.MAVLink_param_set_message(1, 160, b"SIM_SPEEDUP", 1.0, mav.MAV_PARAM_TYPE_REAL32))
    _fly(link, 10)  # the sim takes the PARAM_SET while it waits for an answer
    link.send(mav.MAVLink_param_request_read_message(1, 160, b"SIM_SPEEDUP", -1))
    echoed = recv_until(link, lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "SIM_SPEEDUP", 5.0)
    assert echoed is not None and echoed.param_value == 1.0
    wall, sim = wall_s_for(250)
    assert wall >= 0.95 * sim  # at 8x this half second of sim time would have taken 62 ms


class _Capture:
    """A link that keeps what the server sends (in-process, no socket)."""

    def __init__(self):
        from autopilot.mavio import mav as dialect

        self.mav = dialect.MAVLink(None, srcSystem=1, srcComponent=1)
        self.sent = []

    def send(self, msg):
        self.sent.append(msg)

    from autopilot.mavio import UdpLink
    frame, frame_wire = UdpLink.frame, UdpLink.frame_wire  # they use `mav` only
    _counted, take_seq = UdpLink._counted, UdpLink.take_seq
    del UdpLink


def test_touchdown_and_sim_parameters_reach_the_world_in_process():
    from autopilot.control import load_profile
    from sim.link import SimServer
    from sim.world import World, WorldConfig

    world = World(load_profile("tri1").airframe, WorldConfig(plant="free"))
    server = SimServer(world, _Capture(), log=lambda text: None)
    assert server.set_param("SIM_WIND_N", 3.0) is None and server.set_param("SIM_BAT_DRAIN", 7.0) is None
    world.state[2] = -0.5
    touchdowns = []
    for _ in range(500):
        data = server._sensor_datagram()
        for msg in server.link.mav.parse_buffer(data) or []:
            if msg.get_type() == "NAMED_VALUE_FLOAT" and msg.name == "touchdown":
                touchdowns.append(msg.value)
        world.step((0.0, 0.0, 0.0), 0.0)
    texts = [m.text for m in server.link.sent if m.get_type() == "STATUSTEXT"]
    assert world.wind.spec.mean_ned_m_s == (3.0, 0.0, 0.0) and world.battery.drain_factor == 7.0
    assert touchdowns == [pytest.approx(math.sqrt(2 * 9.80665 * 0.5), rel=0.02)]  # drag on: a little slower
    assert texts == [f"SIM: hard landing at {touchdowns[0]:.2f} m/s"]


def _server_with_a_servo_fault_at_0_1_s():
    """A stand world's SimServer (in-process) whose next servo fault holds -2.5 deg from t = 0.1 s."""
    from autopilot.control import load_profile
    from sim.link import SimServer
    from sim.world import World, WorldConfig

    world = World(load_profile("tri1").airframe, WorldConfig(plant="stand"))
    server = SimServer(world, _Capture(), log=lambda text: None)
    for name, value in (("SIM_SRV_STK_EN", 1), ("SIM_SRV_STK_DEG", -2.5), ("SIM_FLT_AT_S", 0.1)):
        assert server.set_param(name, value) is None
    return world, server


def _servo_command(server, ftype: int) -> int:
    """MAV_CMD_INJECT_FAILURE for servo 1 (stuck, or 0: clear) handled by `server`; its COMMAND_ACK's result."""
    server.handle(mav.MAVLink_command_long_message(1, 1, mav.MAV_CMD_INJECT_FAILURE, 0, mav.FAILURE_UNIT_SYSTEM_SERVO,
                                                   ftype, 1, 0, 0, 0, 0))
    return [m for m in server.link.sent if m.get_type() == "COMMAND_ACK"][-1].result


def test_an_injection_sent_ahead_takes_effect_at_sim_flt_at_s():
    """A GCS lags a fast lockstep by its wall-clock lag × the speed-up: with SIM_FLT_AT_S set, the command is
    accepted at once and the fault acts from that sim time, to the step; a clear can be sent ahead too."""
    world, server = _server_with_a_servo_fault_at_0_1_s()
    assert server.set_param("SIM_FLT_AT_S", math.nan) is not None and server.params["SIM_FLT_AT_S"].value == 0.1
    assert _servo_command(server, mav.FAILURE_TYPE_STUCK) == mav.MAV_RESULT_ACCEPTED
    assert server.set_param("SIM_FLT_AT_S", 0.2) is None
    assert _servo_command(server, mav.FAILURE_TYPE_OK) == mav.MAV_RESULT_ACCEPTED
    server.controls = [0.3, 0.3, 0.3, 0.5]  # the servo slews towards half its range
    seen, servo_deg = {}, {}
    for _ in range(150):
        server._apply_controls_and_step()
        t_ms = round(world.t_s * 1000)
        servo_deg[t_ms] = math.degrees(world.servo_rad)
        for m in server.link.sent:
            if m.get_type() == "STATUSTEXT" and m.text not in seen:
                seen[m.text] = t_ms
    assert list(seen) == ["SIM: servo 1 stuck from t=0.100s (scheduled)", "SIM: faults cleared from t=0.200s (scheduled)",
                          "SIM: servo 1 stuck at -2.50 deg t=0.100s", "SIM: faults cleared at t=0.200s"]
    assert seen["SIM: servo 1 stuck at -2.50 deg t=0.100s"] == 100 and seen["SIM: faults cleared at t=0.200s"] == 200
    assert servo_deg[98] > 0.0 and all(servo_deg[t] == pytest.approx(-2.5) for t in range(102, 202, 2))
    assert servo_deg[300] > servo_deg[204] > -2.5  # following its command again after the clear


def test_a_fault_sent_ahead_and_cleared_before_its_time_never_acts():
    world, server = _server_with_a_servo_fault_at_0_1_s()
    assert _servo_command(server, mav.FAILURE_TYPE_STUCK) == mav.MAV_RESULT_ACCEPTED
    assert server.set_param("SIM_FLT_AT_S", 0.0) is None
    server.controls = [0.3, 0.3, 0.3, 0.5]
    for _ in range(25):
        server._apply_controls_and_step()
    assert _servo_command(server, mav.FAILURE_TYPE_OK) == mav.MAV_RESULT_ACCEPTED
    servo_deg = []
    for _ in range(75):
        server._apply_controls_and_step()
        servo_deg.append(math.degrees(world.servo_rad))
    texts = [m.text for m in server.link.sent if m.get_type() == "STATUSTEXT"]
    assert texts == ["SIM: servo 1 stuck from t=0.100s (scheduled)", "SIM: faults cleared at t=0.050s",
                     "SIM: servo 1 stuck from t=0.100s: cleared before"]
    assert all(d == pytest.approx(15.0) for d in servo_deg[25:])  # at its command, half its range, not -2.5
