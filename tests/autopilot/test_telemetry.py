"""The streams a log records go out packed from their values (`fastlink.Outgoing`): the very bytes pymavlink's
message of the same values packs, for every such stream, while the law flies."""
from autopilot import fastlink
from autopilot.mavio import mav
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
