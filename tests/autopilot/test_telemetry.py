"""The streams a log records go out packed from their values (`fastlink.Outgoing`): the very bytes pymavlink's
message of the same values packs, for every such stream, while the law flies."""
import math
import struct
from dataclasses import replace

import numpy as np

from autopilot import fastlink, stream_kernels
from autopilot.mavio import EndpointSpec, UdpLink, mav
from autopilot.mavlink import telemetry
from gcs_tools.scenario import LOG_STREAMS
from tests.autopilot.test_answer_kernels import SETTLE_STEPS, _close, _pair, _step


def test_the_logged_streams_pack_the_bytes_of_pymavlink_s_messages():
    sim, ap = _pair("ftc", "truth", True, "paper", "ideal")
    try:
        for _ in range(SETTLE_STEPS):
            _step(sim, ap)
        ap.params.params["SP_ROLL_DEG"].put(5.0)
        assert ap.stack.commander.arm().accepted
        seen = set()
        for _ in range(50):
            _step(sim, ap)
            for msg_id in (*LOG_STREAMS, mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION):
                for out in telemetry.stream_messages(ap, msg_id):
                    assert isinstance(out, fastlink.Outgoing)
                    link, reference = mav.MAVLink(None, 1, 1), mav.MAVLink(None, 1, 1)
                    link.seq = reference.seq = 42
                    assert fastlink.pack_message(link, out) == out.message().pack(reference), out.get_type()
                    assert out.get_type() == out.message().get_type()
                    seen.add(out.get_type())
        assert seen == {"ATTITUDE", "ATTITUDE_QUATERNION", "ATTITUDE_TARGET", "SERVO_OUTPUT_RAW", "NAMED_VALUE_FLOAT",
                        "DEBUG_VECT", "HIL_STATE_QUATERNION"}
    finally:
        _close(sim, ap)


def _python_frames(ap, msg_ids, link_mav) -> bytes:
    """The frames the streams' builders (`stream_messages`) pack one by one, from the link's sequence number on."""
    frames = b""
    for msg_id in msg_ids:
        for out in telemetry.stream_messages(ap, msg_id):
            frames += fastlink.pack_message(link_mav, out)
            link_mav.seq = (link_mav.seq + 1) % 256
    return frames


def test_the_compiled_framer_sends_the_bytes_the_builders_pack():
    """A link's logged streams (but a signing one's) are framed in one compiled call (`stream_kernels.stream_frames`);
    they must be the very frames the builders make, in order, at the link's sequence numbers (which wrap), disarmed
    and armed, before and after the sim's servo angle and truth arrive, with the outputs saturated (a 40° roll
    set-point)."""
    sim, ap = _pair("ftc", "mahony", True, "paper", "ideal")
    gcs = UdpLink(EndpointSpec("udpout", "127.0.0.1", 9), 1, 1)  # a peer, never read: only its sequence counts
    try:
        server, ids = ap.server, list(stream_kernels.KIND_OF)
        kinds_seen, states = set(), set()
        for step in range(SETTLE_STEPS + 120):
            if step == SETTLE_STEPS:
                assert ap.stack.commander.arm().accepted
            if step == SETTLE_STEPS + 60:
                ap.params.params["SP_ROLL_DEG"].put(40.0)
            if step < 3 or step % 7 == 0:
                subset = ids if step % 2 else ids[::-1][:4]  # every stream, or some in another order
                for k, msg_id in enumerate(subset):
                    server._kinds[k] = stream_kernels.KIND_OF[msg_id]
                start = gcs.mav.seq = (step * 37) % 256
                reference = mav.MAVLink(None, 1, 1)
                reference.seq = start
                expected = _python_frames(ap, subset, reference)
                assert server._framed_streams(gcs, len(subset))[0] == expected, step
                assert gcs.mav.seq == reference.seq
                kinds_seen |= {m.get_type() for m in fastlink.decode_datagram(expected) or []}
                states.add((ap.output is not None, ap.sim_tilt_deg is not None, ap.truth_fields is not None))
            _step(sim, ap)
        assert kinds_seen == {"ATTITUDE", "ATTITUDE_TARGET", "SERVO_OUTPUT_RAW", "NAMED_VALUE_FLOAT", "DEBUG_VECT",
                              "HIL_STATE_QUATERNION"}
        assert (False, False, False) in states and (True, True, True) in states
        # DESIGN §6's servo mapping, saturated: motors 1000-2000 µs over 0..f_max, the tilt 1500 ± 500 µs over ±α_max
        f_max, tilt_max = ap.profile.airframe.f_max_n, math.radians(ap.profile.airframe.tilt_max_deg)
        ap.stack.output = replace(ap.output, forces_n=(2 * f_max, -1.0, 0.25 * f_max), tilt_cmd_rad=-2 * tilt_max)
        pwm = telemetry.stream_messages(ap, mav.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW)[0].message()
        assert (pwm.servo1_raw, pwm.servo2_raw, pwm.servo3_raw, pwm.servo4_raw) == (2000, 1000, 1250, 1000)
        ap.stack.output = replace(ap.output, tilt_cmd_rad=0.5 * tilt_max)
        for k, msg_id in enumerate(ids):
            server._kinds[k] = stream_kernels.KIND_OF[msg_id]
        reference = mav.MAVLink(None, 1, 1)
        reference.seq = gcs.mav.seq
        frames, ends = server._framed_streams(gcs, len(ids))
        assert frames == _python_frames(ap, ids, reference)
        # a plain link sends each frame alone (mavutil reads one message a datagram): `ends` cuts them apart
        alone = [frames[a:b] for a, b in zip([0, *ends[:-1]], ends)]
        assert all(len(fastlink.decode_datagram(f) or []) == 1 for f in alone) and b"".join(alone) == frames
        assert len(alone) == 10  # ATTITUDE, SERVO_OUTPUT_RAW, five named values, DEBUG_VECT, the target, the truth
        assert telemetry.stream_messages(ap, mav.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW)[0].message().servo4_raw == 1750
        # and what the fields say: the estimate, the law's output, the set-point's thrust, the sim's values
        msgs = fastlink.decode_datagram(_python_frames(ap, ids, mav.MAVLink(None, 1, 1)))
        f32 = lambda x: struct.unpack("<f", struct.pack("<f", x))[0]  # noqa: E731
        out, by_type = ap.output, {}
        for m in msgs:
            by_type.setdefault(m.get_type(), []).append(m)
        att = by_type["ATTITUDE"][0]
        assert (att.time_boot_ms, att.roll, att.yawspeed) == (ap.sensor_time_usec // 1000, f32(ap.stack.eta[0]),
                                                              f32(ap.stack.omega[2]))
        named = {m.name: m.value for m in by_type["NAMED_VALUE_FLOAT"]}
        assert named == {"lambda1": f32(out.lambda_hat[0]), "lambda2": f32(out.lambda_hat[1]),
                         "s_norm": f32(math.sqrt(sum(x * x for x in out.sliding))),
                         "tilt_cmd": f32(math.degrees(out.tilt_cmd_rad)), "sim_tilt": f32(ap.sim_tilt_deg)}
        debug = by_type["DEBUG_VECT"][0]
        assert (debug.name, debug.time_usec, debug.z) == ("forces_n", ap.sensor_time_usec, f32(out.forces_n[2]))
        target = by_type["ATTITUDE_TARGET"][0]
        thrust = ap.stack.attitude_setpoint.thrust_n / (3 * f_max)
        assert target.thrust == f32(thrust) and abs(target.q[0] ** 2 + sum(q * q for q in target.q[1:]) - 1) < 1e-6
        truth = by_type["HIL_STATE_QUATERNION"][0]
        assert fastlink.HIL_STATE_QUATERNION.unpack(truth.get_payload()) == tuple(
            fastlink.HIL_STATE_QUATERNION.typed(ap.truth_fields))
    finally:
        gcs.close()
        _close(sim, ap)


def _said(state, msg_id: int) -> list:
    kind = stream_kernels.KIND_OF[msg_id]
    rows = np.zeros((stream_kernels.MAX_ROWS, stream_kernels.ROW_WIDTH))
    count = stream_kernels.rows_of(state, kind, rows)
    return [fastlink.Outgoing(stream_kernels.LAYOUTS[kind], stream_kernels.wire_values(kind, rows[r]), wire=True)
            .message() for r in range(count)]


def test_the_stream_rows_say_what_design_6_says_with_the_outputs_on_off_and_absent():
    """`stream_rows` against values worked out here by hand: the servo mapping, the named values, the times beyond
    32 bits (time_boot_ms and SERVO_OUTPUT_RAW's time_usec wrap as the wire's uint32), nothing where there is none."""
    k = stream_kernels
    state = np.zeros(k.S_SIZE)
    t_usec = 2 ** 33 + 1_234_567
    state[k.S_TIME_USEC], state[k.S_F_MAX], state[k.S_TILT_MAX] = t_usec, 10.0, 0.5
    state[k.S_HAS_OUTPUT], state[k.S_OUTPUTS_ON] = 1.0, 1.0
    state[k.S_FORCES:k.S_FORCES + 3], state[k.S_TILT] = (3.0, 12.0, -1.0), -0.25
    state[k.S_LAMBDA:k.S_LAMBDA + 2], state[k.S_SLIDING:k.S_SLIDING + 3] = (0.75, -0.25), (3.0, 4.0, 0.0)
    servo = _said(state, mav.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW)[0]
    assert (servo.time_usec, servo.servo1_raw, servo.servo2_raw, servo.servo3_raw, servo.servo4_raw) == (
        t_usec & 0xFFFFFFFF, 1300, 2000, 1000, 1250)
    named = _said(state, mav.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT)
    assert [(m.name, m.time_boot_ms) for m in named] == [(n, (t_usec // 1000) & 0xFFFFFFFF)
                                                         for n in ("lambda1", "lambda2", "s_norm", "tilt_cmd")]
    assert [m.value for m in named[:3]] == [0.75, -0.25, 5.0] and abs(named[3].value - math.degrees(-0.25)) < 1e-5
    state[k.S_HAS_SIM_TILT], state[k.S_SIM_TILT] = 1.0, -2.5
    assert [(m.name, m.value) for m in _said(state, mav.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT)][4:] == [("sim_tilt", -2.5)]
    state[k.S_OUTPUTS_ON] = 0.0  # disarmed or in failsafe: the servos idle
    servo = _said(state, mav.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW)[0]
    assert (servo.servo1_raw, servo.servo2_raw, servo.servo3_raw, servo.servo4_raw) == (1000, 1000, 1000, 1500)
    state[k.S_HAS_OUTPUT] = 0.0  # the law has not run: only the sim's servo angle, no forces, no truth yet
    assert [m.name for m in _said(state, mav.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT)] == ["sim_tilt"]
    assert _said(state, mav.MAVLINK_MSG_ID_DEBUG_VECT) == [] == _said(state, mav.MAVLINK_MSG_ID_HIL_STATE_QUATERNION)


def test_the_streams_of_one_rate_tick_together_on_one_grid_however_their_rates_were_set():
    """Each stream used to keep the phase of the moment its rate was set: the six logged streams, set one command
    after another, ticked on up to five steps of every 10 ms, the state gathered each time. Now a rate's streams
    tick together on the sim-time grid k·interval + STREAM_PHASE_S (in lockstep a step free of the outer loops),
    the first message within one interval, every gap the interval."""
    import socket

    from autopilot.mavlink.server import STREAM_PHASE_S, GcsLink

    sim, ap = _pair("ftc", "mahony", True, "paper", "ideal")
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.setblocking(False)
    g = GcsLink(UdpLink(EndpointSpec("udpout", "127.0.0.1", sock.getsockname()[1]), 1, 1))
    try:
        ap.server.links.append(g)
        server, streams = ap.server, (mav.MAVLINK_MSG_ID_ATTITUDE, mav.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW)
        for mid in g.interval_s:
            server._set_interval(g, mid, -1)
        sent: dict[str, list[int]] = {"ATTITUDE": [], "SERVO_OUTPUT_RAW": []}
        parser = mav.MAVLink(None)
        for step in range(200):
            clock_ms = 2 * step + 1000
            if step in (3, 7):  # the two rates set 8 ms apart, neither on the grid
                assert server._set_interval(g, streams[step == 7], 10_000) == mav.MAV_RESULT_ACCEPTED
            server.stream_tick(clock_ms / 1000)
            while True:
                try:
                    data = sock.recv(65535)
                except BlockingIOError:
                    break
                for msg in parser.parse_buffer(data) or []:
                    sent[msg.get_type()].append(clock_ms)
        attitude, servo = sent["ATTITUDE"], sent["SERVO_OUTPUT_RAW"]
        assert attitude[0] - 1006 < 10 and servo[0] - 1014 < 10  # within one interval of their rates' setting
        assert servo == attitude[1:] and all(t % 10 == round(STREAM_PHASE_S * 1000) for t in attitude)
        assert set(np.diff(attitude)) == {10} and len(attitude) >= 38
    finally:
        g.link.close()
        sock.close()
        _close(sim, ap)
