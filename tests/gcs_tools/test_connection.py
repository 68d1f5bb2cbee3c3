"""The GCS client's reading: every message of the vehicle to `out`, the per-message listeners and the batch
listeners (a datagram's messages at once, as the logger takes them), the sim clock from timestamped telemetry."""
import socket
import time

from gcs_tools.connection import GcsClient, mav
from gcs_tools.log import TelemetryLogger, read_mcap


def _frames(sysid: int, msgs) -> bytes:
    link = mav.MAVLink(None, srcSystem=sysid, srcComponent=1)
    return b"".join(m.pack(link) for m in msgs)


def _datagrams():
    """Three datagrams of batched telemetry: the vehicle's, one with another vehicle's frame among them."""
    return [
        _frames(1, [mav.MAVLink_attitude_message(1500, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0),
                    mav.MAVLink_named_value_float_message(1500, b"lambda1", 0.5),
                    mav.MAVLink_servo_output_raw_message(1_502_000, 0, 1100, 1200, 1300, 1500, 0, 0, 0, 0)]),
        _frames(7, [mav.MAVLink_attitude_message(9_999_000, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)])
        + _frames(1, [mav.MAVLink_debug_vect_message(b"forces_n", 1_504_000, 1.0, 2.0, 3.0)]),
        _frames(1, [mav.MAVLink_statustext_message(4, b"stuck servo", 0, 0),
                    mav.MAVLink_hil_state_quaternion_message(1_506_000, [1.0, 0.0, 0.0, 0.0], 0, 0, 0, 0, 0, 0,
                                                             0, 0, 0, 0, 0, 0, 0, 0)]),
    ]


def test_batch_listeners_get_each_datagram_s_messages_once_in_order_after_the_per_message_ones(tmp_path):
    client = GcsClient("udpin:127.0.0.1:0")
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    logger = TelemetryLogger(tmp_path / "x.mcap", tmp_path / "x.tlog")
    try:
        port = client.conn.port.getsockname()[1]
        singles, batches, seen_by_batch = [], [], []
        client.listeners.append(lambda m: singles.append(m.get_type()))
        client.batch_listeners.append(lambda batch: (batches.append([m.get_type() for m in batch]),
                                                     seen_by_batch.append(len(singles))))
        client.batch_listeners.append(logger.log_batch)
        for data in _datagrams():
            sender.sendto(data, ("127.0.0.1", port))
        out, deadline = [], time.monotonic() + 5
        while len(out) < 6 and time.monotonic() < deadline:
            out += client.pump(0.1)
        logger.close()
        assert [m.get_type() for m in out] == ["ATTITUDE", "NAMED_VALUE_FLOAT", "SERVO_OUTPUT_RAW", "DEBUG_VECT",
                                               "STATUSTEXT", "HIL_STATE_QUATERNION"]  # vehicle 7's left out
        assert batches == [["ATTITUDE", "NAMED_VALUE_FLOAT", "SERVO_OUTPUT_RAW"], ["DEBUG_VECT"],
                           ["STATUSTEXT", "HIL_STATE_QUATERNION"]]
        assert singles == [t for batch in batches for t in batch]
        assert seen_by_batch == [3, 4, 6]  # each batch after its datagram's per-message listeners
        assert client.sim_time_s == 1.506 and client.statustexts == ["stuck servo"]
        assert client.latest["ATTITUDE"].roll == out[0].roll
        logged = read_mcap(tmp_path / "x.mcap")
        assert {k: len(v) for k, v in logged.items()} == {"ATTITUDE": 1, "NAMED_VALUE_FLOAT": 1, "SERVO_OUTPUT_RAW": 1,
                                                          "DEBUG_VECT": 1, "STATUSTEXT": 1, "HIL_STATE_QUATERNION": 1}
        assert logged["NAMED_VALUE_FLOAT"][0]["name"] == "lambda1"
        assert logged["SERVO_OUTPUT_RAW"][0]["servo3_raw"] == 1300
        tlog = (tmp_path / "x.tlog").read_bytes()
        assert len(tlog) == 6 * 8 + sum(len(m.get_msgbuf()) for m in out)  # a stamp and the frame, each message
    finally:
        sender.close()
        client.close()
