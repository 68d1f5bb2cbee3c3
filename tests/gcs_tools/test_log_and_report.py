"""MCAP logging survives SIGKILL; the report's metrics on data with known answers."""
import math
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from gcs_tools.log import read_mcap
from gcs_tools.report import RunData, markdown_table, metrics


def test_killed_logger_leaves_a_readable_mcap(tmp_path, spawn):
    from tests.conftest import free_udp_port

    sim_port, gcs_port = free_udp_port(), free_udp_port()
    spawn("tri-sim", "--bind", f"127.0.0.1:{sim_port}", "--quiet")
    spawn("tri-autopilot", "--sim", f"127.0.0.1:{sim_port}", "--gcs", f"udpout:127.0.0.1:{gcs_port}", "--quiet")
    out = tmp_path / "killed.mcap"
    logger = subprocess.Popen([sys.executable, "-m", "gcs_tools.cli", "--connect", f"udpin:127.0.0.1:{gcs_port}",
                               "log", "--out", str(out), "--tlog", str(tmp_path / "killed.tlog"), "--rate-hz", "100"],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    time.sleep(6.0)
    logger.send_signal(signal.SIGKILL)
    logger.wait()
    msgs = read_mcap(out)
    att = msgs.get("ATTITUDE", [])
    assert len(att) > 100, f"only {len(att)} ATTITUDE messages survived"
    # everything but roughly the last second is there: the flush interval is 1 s
    assert out.stat().st_size > 0 and (tmp_path / "killed.tlog").stat().st_size > 0
    assert {"HEARTBEAT", "SERVO_OUTPUT_RAW", "NAMED_VALUE_FLOAT"} <= set(msgs)


def test_clean_logger_writes_a_complete_file_the_mcap_reader_indexes(tmp_path, spawn):
    from mcap.reader import make_reader

    from tests.conftest import free_udp_port

    sim_port, gcs_port = free_udp_port(), free_udp_port()
    spawn("tri-sim", "--bind", f"127.0.0.1:{sim_port}", "--quiet")
    spawn("tri-autopilot", "--sim", f"127.0.0.1:{sim_port}", "--gcs", f"udpout:127.0.0.1:{gcs_port}", "--quiet")
    out = tmp_path / "clean.mcap"
    done = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "--connect", f"udpin:127.0.0.1:{gcs_port}", "log",
                           "--out", str(out), "--duration", "3"], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    with open(out, "rb") as fh:
        summary = make_reader(fh).get_summary()
    topics = {c.topic for c in summary.channels.values()}
    assert "/mavlink/ATTITUDE" in topics
    assert all(s.encoding == "jsonschema" for s in summary.schemas.values())
    assert summary.statistics.message_count > 100


def test_the_logger_writes_json_for_nan_text_and_undecoded_payloads(tmp_path):
    """Plain numbers go to JSON as they are; a NaN becomes null, a string stays text, a payload pymavlink
    could not decode its bytes (JSON has no NaN, no bytes)."""
    from gcs_tools.connection import mav
    from gcs_tools.log import TelemetryLogger

    parser = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    logger = TelemetryLogger(tmp_path / "x.mcap")
    for msg in (mav.MAVLink_attitude_message(10, 0.5, float("nan"), 1.0, 0.0, float("inf"), 0.0),
                mav.MAVLink_statustext_message(4, b"stuck servo", 0, 0),
                mav.MAVLink_attitude_message(20, 0.25, -0.5, 1.0, 0.0, 0.0, 0.0)):
        logger(parser.parse_buffer(msg.pack(parser))[0])
    unknown = mav.MAVLink_unknown(60123, bytearray(b"\xfd\x02\x00\x00\x00\x01\x01\xdb\xea\x00\x07\x08\x00\x00"))
    logger(unknown)
    logger.close()
    msgs = read_mcap(tmp_path / "x.mcap")
    first, second = msgs["ATTITUDE"]
    assert first["pitch"] is None and first["pitchspeed"] is None and first["roll"] == 0.5
    assert second["pitch"] == -0.5 and second["time_boot_ms"] == 20
    assert msgs["STATUSTEXT"][0]["text"] == "stuck servo"
    assert [m["data"] for m in msgs["UNKNOWN_60123"]] == [list(unknown.data)]


def _logged(path) -> list[tuple]:
    """An MCAP's messages as (topic, schema, JSON, log time µs), in file order."""
    import json

    from mcap.reader import make_reader

    with open(path, "rb") as fh:
        return [(channel.topic, schema.data, json.loads(message.data), message.log_time // 1000)
                for schema, channel, message in make_reader(fh).iter_messages(log_time_order=False)]


def test_the_mcap_made_from_a_tlog_is_the_one_the_live_logger_writes(tmp_path):
    """A lockstep run records the .tlog alone and makes its MCAP afterwards (issue 12): every message of the
    dialect, in datagrams of one to five, a MAVLink 1 and a signed frame among them, a NaN, must come out with the
    live logger's topic, schema, JSON and log time (to the .tlog's µs); a .tlog cut inside its last frame (a killed
    writer) gives everything before that frame."""
    import random

    from autopilot import fastlink
    from gcs_tools.connection import mav
    from gcs_tools.log import TelemetryLogger, TlogRecorder, mcap_from_tlog, read_tlog
    from tests.autopilot.test_fastlink import _values

    rng = random.Random(11)
    packer = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    frames = [cls(*_values(fastlink.Layout(cls), rng)).pack(packer) for _, cls in sorted(mav.mavlink_map.items())]
    frames.append(mav.MAVLink_attitude_message(7, math.nan, 0.5, 0, 0, 0, 0).pack(packer))
    frames.append(mav.MAVLink_heartbeat_message(2, 3, 0, 0, 4, 3).pack(packer, force_mavlink1=True))
    signer = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    signer.signing.secret_key, signer.signing.sign_outgoing, signer.signing.link_id = bytes(range(32)), True, 1
    frames.append(mav.MAVLink_attitude_message(9, 0.1, 0.2, 0.3, 0, 0, 0).pack(signer))
    reader = mav.MAVLink(None)
    reader.robust_parsing = True
    live = TelemetryLogger(tmp_path / "live.mcap", tmp_path / "live.tlog")
    only_tlog = TlogRecorder(tmp_path / "only.tlog")
    at, now_ns, datagrams = 0, 1_700_000_000_123_456_789, 0
    while at < len(frames):
        count = rng.randint(1, 5)
        data, at = b"".join(frames[at:at + count]), at + count
        msgs = fastlink.frames_of_datagram(data) or reader.parse_buffer(data)  # as GcsClient._messages reads it
        now_ns += rng.randint(1, 3_000_000)
        live.log_batch(msgs, now_ns)
        only_tlog.log_batch(msgs, now_ns)
        datagrams += 1
    live.close()
    only_tlog.close()
    assert (tmp_path / "live.tlog").read_bytes() == (tmp_path / "only.tlog").read_bytes()

    assert mcap_from_tlog(tmp_path / "only.tlog", tmp_path / "made.mcap") == len(frames) == live.count
    expected = _logged(tmp_path / "live.mcap")
    assert _logged(tmp_path / "made.mcap") == expected
    assert datagrams > 100 and len({t for *_, t in expected}) == datagrams

    whole = (tmp_path / "only.tlog").read_bytes()
    (tmp_path / "cut.tlog").write_bytes(whole[:-3])
    skipped = []
    kept = sum(len(group) for _, group in read_tlog(tmp_path / "cut.tlog", skipped))
    assert kept == len(frames) - 1 and len(skipped) == 1 and skipped[0][0] + skipped[0][1] == len(whole) - 3
    assert mcap_from_tlog(tmp_path / "cut.tlog", tmp_path / "cut.mcap") == kept
    assert _logged(tmp_path / "cut.mcap") == expected[:-1]

    # a corrupt stretch between two records (a disk's, another tool's junk): passed over, every frame read
    second = 8 + len(frames[0])
    junk = b"\xfd\x07garbage!" + bytes(5)
    (tmp_path / "junk.tlog").write_bytes(whole[:second] + junk + whole[second:])
    skipped = []
    assert mcap_from_tlog(tmp_path / "junk.tlog", tmp_path / "junk.mcap", skipped) == len(frames)
    assert skipped == [(second, len(junk))] and _logged(tmp_path / "junk.mcap") == expected


def _run(errors_deg, t_s):
    eta = np.array(errors_deg, dtype=float)
    return RunData("x", np.array(t_s, dtype=float), eta, np.zeros_like(eta), "test", {}, None, None)


def test_metrics_split_pre_and_post_fault():
    t = np.arange(0, 40, 0.01)
    err = np.zeros((len(t), 3))
    err[t >= 30, 1] = 2.0  # pitch offset after the fault
    err[(t >= 10) & (t < 30), 0] = -0.5
    m = metrics(_run(err, t), 30.0)
    assert m["pre_fault"]["max_abs_deg"] == [0.5, 0.0, 0.0]
    assert m["pre_fault"]["mean_deg"][0] == -0.5
    assert m["post_fault"]["mean_deg"] == [0.0, 2.0, 0.0]
    assert m["post_fault"]["rms_deg"] == [0.0, 2.0, 0.0]
    assert not m["diverged"]


def test_metrics_cut_at_divergence():
    t = np.arange(0, 40, 0.01)
    err = np.zeros((len(t), 3))
    err[t >= 31.0, 2] = 90.0
    err[(t >= 30) & (t < 31), 2] = 1.0
    m = metrics(_run(err, t), 30.0)
    assert m["diverged"] and m["diverged_at_s"] == pytest.approx(31.0)
    assert m["post_fault"]["max_abs_deg"][2] == 1.0  # only the samples before leaving ±60°


def test_paper_columns_only_for_the_papers_scenario():
    t = np.arange(0, 40, 0.01)
    m = metrics(_run(np.zeros((len(t), 3)), t), 30.0)
    paper = markdown_table("demo", {"ftc": m, "smc": m}, 30.0, 12.0, reference="paper_table1")
    assert "Table 1, reproduced" in paper and "ftc (paper)" in paper
    assert "1.0050°" in paper and "4.3880°" in paper and "-1.0050" not in paper  # one convention: max |error|
    other = markdown_table("demo", {"ftc": m, "smc": m}, 30.0, 12.0)
    assert "Table 1" not in other and "(paper)" not in other and "before and after the fault" in other


def _outcome(err, t, fault=30.0):
    return metrics(_run(err, t), fault)["outcome"]


def test_outcomes_say_plainly_what_happened():
    t = np.arange(0, 60, 0.01)
    err = np.full((len(t), 3), 0.1)
    assert _outcome(err, t).startswith("held through the fault (max |error| roll 0.10°")
    lost = err.copy()
    lost[t >= 30.61, 2] = 120.0  # yaw spins away …
    lost[t >= 43.2, :2] = 90.0  # … roll and pitch follow later
    text = _outcome(lost, t)
    assert "yaw lost at t = 30.61 s, 0.61 s after the fault" in text and "roll and pitch lost at t = 43.20 s" in text
    kept = err.copy()
    kept[t >= 30.61, 2] = 120.0
    assert "roll and pitch held (max |error| 0.10°, 0.10°)" in _outcome(kept, t)
    never = err.copy()
    never[:, 1] = 33.0
    assert _outcome(never, t).startswith("never held: pitch error reached 33.0° before the fault")
    assert _outcome(err[t < 20], t[t < 20]) == "no samples after the fault time: the run ended before it"


def test_pre_fault_window_follows_an_early_fault():
    t = np.arange(0, 20, 0.01)
    err = np.zeros((len(t), 3))
    err[(t >= 2.5) & (t < 5.0), 0] = 0.3
    m = metrics(_run(err, t), 5.0)
    assert m["windows_s"]["pre_fault"] == [2.5, 5.0] and m["pre_fault"]["samples"] == 250
    assert m["pre_fault"]["max_abs_deg"][0] == 0.3


def test_a_flight_is_judged_in_the_air_and_without_a_hold_verdict():
    """On the ground a flight's set-point means nothing (here a 40° error before take-off and after
    landing); in the air, a 6° manoeuvre is reported as tracking, not as 'never held'."""
    from gcs_tools.report import FlightTrace

    t = np.arange(0, 30, 0.01)
    height = np.clip(np.minimum(t - 5.0, 25.0 - t), 0.0, 5.0)  # up at 5 s, down at 25 s
    err = np.zeros((len(t), 3))
    err[height <= 0.0, 0] = 40.0
    err[(t > 12) & (t < 13), 1] = 6.0
    run = _run(err, t)
    run.flight = FlightTrace(t, np.column_stack([0 * t, 0 * t, -height]), 0 * t, [], [], True)
    m = metrics(run, None)
    assert m["pre_fault"]["max_abs_deg"] == [0.0, 6.0, 0.0]
    assert m["outcome"].startswith("in the air, the attitude followed the position loop's set-points within "
                                   "max |error| roll 0.0°, pitch 6.0°")
    run.eta_deg[(t > 14) & (t < 15), 0] = 70.0
    assert metrics(run, None)["outcome"] == "attitude lost in flight at t = 14.01 s (beyond ±60°)"


def test_the_logger_s_json_is_what_json_dumps_makes_of_every_message_of_the_dialect(tmp_path):
    """The logger makes each message class's JSON from its wire-order values (issue 12); it must say what
    json.dumps(to_dict()) says, in the same key order, for every message of the dialect, read by pymavlink or as a
    `fastlink.Frame`, and a NaN or infinity anywhere, in an array too, becomes null."""
    import json
    import random

    from autopilot import fastlink
    from gcs_tools.connection import mav
    from gcs_tools.log import TelemetryLogger
    from tests.autopilot.test_fastlink import _values

    logger = TelemetryLogger(tmp_path / "x.mcap")
    rng, checked, with_floats, as_frames = random.Random(5), 0, 0, 0
    for msg_id, cls in sorted(mav.mavlink_map.items()):
        layout = fastlink.Layout(cls)  # the client's dialect: every message pymavlink's "all" knows
        parser = mav.MAVLink(None, srcSystem=1, srcComponent=1)
        data = cls(*_values(layout, rng)).pack(parser)
        msg = parser.parse_buffer(data)[0]  # as the client's pymavlink parser reads it
        expected = json.loads(json.dumps(msg.to_dict()))
        said = json.loads(logger._json(msg))
        assert said == expected and list(said) == list(expected), cls.msgname
        checked += 1
        frames = fastlink.frames_of_datagram(data)  # as the client reads a datagram of the common dialect
        if frames is not None:
            for _ in range(2):  # the second time with its texts' decoding kept
                said = json.loads(logger._json(frames[0]))
                assert said == expected and list(said) == list(expected), cls.msgname
            as_frames += 1
        floats = [name for name, ftype in zip(cls.fieldnames, cls.fieldtypes) if ftype in ("float", "double")]
        if floats:
            name = rng.choice(floats)
            value = getattr(msg, name)
            setattr(msg, name, [math.nan] * len(value) if isinstance(value, list) else math.inf)
            decoded = json.loads(logger._json(msg))
            assert decoded[name] in (None, [None] * len(value) if isinstance(value, list) else None), cls.msgname
            with_floats += 1
    logger.close()
    assert checked > 300 and with_floats > 150 and as_frames > 200


def test_a_lockstep_logged_at_500_hz_loses_no_message(tmp_path):
    """A fast lockstep streams thousands of datagrams a second; the client's socket holds what arrives while the
    logger writes (pymavlink leaves the system's default of about 200 kB, which overflowed at 500 Hz: a tenth
    of the messages and some 40 gaps in 30 s were lost)."""
    import socket

    from gcs_tools.connection import RCVBUF_BYTES
    from gcs_tools.testing import Sitl

    sitl = Sitl(tmp_path, telemetry_hz=500.0).start()
    try:
        rmem_max = int(open("/proc/sys/net/core/rmem_max").read())
        assert sitl.client.conn.port.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF) >= min(RCVBUF_BYTES, rmem_max)
        sitl.arm()
        sitl.run_for(10.0)
    finally:
        sitl.stop()
    stamps = [m["time_boot_ms"] for m in read_mcap(sitl.mcap())["ATTITUDE"]]
    assert stamps[-1] - stamps[0] >= 9000
    steps = [b - a for a, b in zip(stamps, stamps[1:])]
    assert max(steps) <= 2, f"{sum(s > 2 for s in steps)} gaps, the longest {max(steps)} ms"


def test_a_report_of_a_runs_tlog_is_the_report_of_its_mcap(tmp_path):
    """`tri-gcs report` takes a `.tlog` too (a kept `tri_sitl` one, a killed run's): it writes its MCAP into the
    report's folder first, and the metrics are those of the MCAP the fixture writes."""
    import json
    import shutil

    from gcs_tools.testing import Sitl

    sitl = Sitl(tmp_path / "run").start()
    try:
        sitl.arm()
        sitl.run_for(12.0)
    finally:
        sitl.stop()
    tlog = tmp_path / "ftc.tlog"
    shutil.copy(sitl.tlog_path, tlog)
    reports = {}
    for kind, log in (("mcap", sitl.mcap()), ("tlog", tlog)):
        done = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "report", str(log), "--out",
                               str(tmp_path / kind)], capture_output=True, text=True, timeout=120)
        assert done.returncode == 0, done.stderr
        reports[kind] = json.loads((tmp_path / kind / "report.json").read_text())
    assert (tmp_path / "tlog" / "ftc.mcap").stat().st_size > 0
    pre = reports["tlog"]["runs"]["ftc"]["pre_fault"]
    assert reports["tlog"]["runs"] == reports["mcap"]["runs"] and max(pre["max_abs_deg"]) < 5.0, pre
