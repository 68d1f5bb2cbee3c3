"""`tri-gcs` as a user runs it: exit codes and messages."""
import subprocess
import sys

import pytest

from autopilot import fastlink
from gcs_tools.connection import mav
from tests.conftest import free_udp_port


@pytest.fixture
def endpoint(spawn):
    sim_port, gcs_port = free_udp_port(), free_udp_port()
    spawn("tri-sim", "--bind", f"127.0.0.1:{sim_port}", "--quiet")
    spawn("tri-autopilot", "--sim", f"127.0.0.1:{sim_port}", "--gcs", f"udpout:127.0.0.1:{gcs_port}", "--quiet")
    return f"udpin:127.0.0.1:{gcs_port}"


def gcs(endpoint, *args):
    return subprocess.run([sys.executable, "-m", "gcs_tools.cli", "--connect", endpoint, *args],
                          capture_output=True, text=True, timeout=60)


def test_inject_is_denied_until_enabled_then_accepted(endpoint):
    denied = gcs(endpoint, "inject", "servo-stuck")
    assert denied.returncode == 1 and "DENIED" in denied.stderr and "SYS_FAILURE_EN" in denied.stderr
    assert gcs(endpoint, "params", "set", "SYS_FAILURE_EN", "1").returncode == 0
    accepted = gcs(endpoint, "inject", "servo-stuck", "--angle", "-2.5")
    assert accepted.returncode == 0 and "ACCEPTED" in accepted.stdout
    assert gcs(endpoint, "inject", "clear").returncode == 0
    bad = gcs(endpoint, "inject", "motor-loss", "--instance", "5", "--factor", "0")
    assert bad.returncode == 1 and "MAV_RESULT_DENIED: SIM: motor instance must be 1..3, got 5" in bad.stderr, bad.stderr


def test_inject_at_a_sim_time_is_accepted_ahead_and_leaves_sim_flt_at_s_at_zero(endpoint):
    assert gcs(endpoint, "params", "set", "SYS_FAILURE_EN", "1").returncode == 0
    ahead = gcs(endpoint, "inject", "servo-stuck", "--angle", "-2.5", "--at", "100000")
    assert ahead.returncode == 0 and "ACCEPTED" in ahead.stdout, ahead.stderr
    echoed = gcs(endpoint, "params", "get", "SIM_FLT_AT_S")
    assert echoed.returncode == 0 and echoed.stdout.split()[-1] in ("0", "0.0"), echoed.stdout
    before = gcs(endpoint, "inject", "clear", "--at", "-1")
    assert before.returncode == 1 and "SIM_FLT_AT_S: -1 outside 0..1e+06" in before.stderr, before.stderr


def test_sim_speedup_is_set_through_the_autopilot(endpoint):
    """The lockstep's pace cap is one of the sim's parameters, relayed like the others (pacing: tests/sim)."""
    assert gcs(endpoint, "params", "set", "SIM_SPEEDUP", "2").returncode == 0
    assert gcs(endpoint, "params", "get", "SIM_SPEEDUP").stdout.split()[-1] in ("2", "2.0")
    refused = gcs(endpoint, "params", "set", "SIM_SPEEDUP", "-1")
    assert refused.returncode == 1 and "outside 0..1000" in refused.stderr, refused.stderr


def test_refusals_are_shown_whole_with_the_vehicles_reason(endpoint):
    assert gcs(endpoint, "params", "set", "SYS_FAILURE_EN", "1").returncode == 0
    angle = gcs(endpoint, "inject", "servo-stuck", "--angle", "999")
    assert angle.returncode == 1 and "SIM_SRV_STK_DEG: 999 outside -30..30" in angle.stderr, angle.stderr
    instance = gcs(endpoint, "inject", "servo-stuck", "--instance", "3")
    assert instance.returncode == 1, instance.stderr
    assert "MAV_RESULT_DENIED: SIM: servo instance must be 1 (the tail tilt), got 3" in instance.stderr
    assert "is the instance valid?" not in instance.stderr  # the reason, not a guess


def test_arm_and_disarm(endpoint):
    armed = gcs(endpoint, "arm")
    assert armed.returncode == 0 and armed.stdout.startswith("arm: MAV_RESULT_ACCEPTED: armed"), armed.stdout + armed.stderr
    client_view = gcs(endpoint, "params", "set", "CTL_MODE", "1")  # refused while armed, with the reason
    assert client_view.returncode == 1 and "disarm first" in client_view.stderr
    disarmed = gcs(endpoint, "disarm")
    assert disarmed.returncode == 0 and "ACCEPTED" in disarmed.stdout
    assert gcs(endpoint, "params", "set", "CTL_MODE", "1").returncode == 0


def test_params_errors_are_clear(endpoint):
    rejected = gcs(endpoint, "params", "set", "FTC_C2_P", "nan")
    assert rejected.returncode == 1 and "rejected" in rejected.stderr and "2.64" in rejected.stderr
    unknown = gcs(endpoint, "params", "get", "NO_SUCH")
    assert unknown.returncode == 1 and "unknown parameter" in unknown.stderr
    listing = gcs(endpoint, "params", "list")
    assert listing.returncode == 0 and "FTC_C2_P" in listing.stdout and "SIM_SRV_STK_DEG" in listing.stdout


def test_no_vehicle_is_a_clear_error():
    done = gcs(f"udpin:127.0.0.1:{free_udp_port()}", "--timeout", "1", "params", "list")
    assert done.returncode == 1 and "no heartbeat" in done.stderr


@pytest.mark.parametrize("args,message", [
    (["--connect", "garbage", "params", "list"], "expected udpin:HOST:PORT"),
    (["--connect", "udpin:0.0.0.0:99999", "params", "list"], "port out of range"),
    (["--timeout", "-1", "params", "list"], "must be positive"),
    (["inject", "servo-stuck", "--angle", "nan"], "must be a finite number"),
    (["report", "no_such.mcap", "--out", "x"], "log file not found: no_such.mcap"),
    (["log", "--from-tlog", "no_such.tlog", "--out", "x.mcap"], "no such .tlog: no_such.tlog"),
    (["scenario", "run", "no_such.toml", "--out", "x"], "scenario file not found: no_such.toml"),
    (["scenario", "run", "no_such", "--out", "x"], "no shipped scenario of that name (shipped: hold_wind, hover_stuck, mission_square"),
    (["envelope", "--out", "x", "--from", "5", "--to", "-5"], "need FROM ≤ TO"),
    (["envelope", "--out", "x", "--airframe", "no_such"], "no_such"),
])
def test_bad_input_is_one_clear_line(tmp_path, args, message):
    done = subprocess.run([sys.executable, "-m", "gcs_tools.cli", *args], capture_output=True, text=True,
                          timeout=30, cwd=tmp_path)
    assert done.returncode == 2, done.stderr
    assert "Traceback" not in done.stderr and message in done.stderr, done.stderr


def test_log_from_a_tlog_writes_its_mcap_without_a_vehicle(tmp_path):
    from gcs_tools.log import TlogRecorder, read_mcap

    packer = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    recorder = TlogRecorder(tmp_path / "run.tlog")
    for k in range(3):
        frames = [mav.MAVLink_attitude_message(10 * k, 0.1 * k, 0, 0, 0, 0, 0).pack(packer)]
        recorder.log_batch(fastlink.frames_of_datagram(b"".join(frames)), 1_000_000_000 * k)
    recorder.close()
    done = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "log", "--from-tlog", str(tmp_path / "run.tlog"),
                           "--out", str(tmp_path / "run.mcap")], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0 and "3 messages written to" in done.stdout, done.stderr
    assert [m["time_boot_ms"] for m in read_mcap(tmp_path / "run.mcap")["ATTITUDE"]] == [0, 10, 20]
    onto_itself = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "log", "--from-tlog",
                                  str(tmp_path / "run.tlog"), "--out", str(tmp_path / "run.tlog")],
                                 capture_output=True, text=True, timeout=60)
    assert onto_itself.returncode == 2 and "is the .tlog itself" in onto_itself.stderr
    (tmp_path / "not.tlog").write_bytes((tmp_path / "run.mcap").read_bytes())  # not a .tlog at all
    wrong = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "log", "--from-tlog", str(tmp_path / "not.tlog"),
                            "--out", str(tmp_path / "not.mcap")], capture_output=True, text=True, timeout=60)
    assert wrong.returncode == 1 and "0 messages" in wrong.stdout and "are not .tlog records" in wrong.stderr


def test_envelope_writes_the_predicted_relaxed_hover_table_and_figure(tmp_path):
    import json

    done = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "envelope", "--out", str(tmp_path), "--from", "-16",
                           "--to", "4", "--step", "2"], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    result = json.loads((tmp_path / "envelope.json").read_text())
    assert [row["stuck_deg"] for row in result["rows"]] == [float(a) for a in range(-16, 5, 2)]
    assert result["flyable_deg"] == [-14.0, 2.0] and "flyable from -14° to 2°" in done.stdout
    assert (tmp_path / "envelope.png").stat().st_size > 10_000


def test_takeoff_mode_and_land_from_the_command_line(spawn):
    from gcs_tools.connection import GcsClient

    sim_port, gcs_port, watch_port = free_udp_port(), free_udp_port(), free_udp_port()
    spawn("tri-sim", "--plant", "free", "--bind", f"127.0.0.1:{sim_port}", "--quiet")
    spawn("tri-autopilot", "--sim", f"127.0.0.1:{sim_port}", "--gcs", f"udpout:127.0.0.1:{gcs_port}",
          "--gcs", f"udpout:127.0.0.1:{watch_port}", "--quiet")
    endpoint = f"udpin:127.0.0.1:{gcs_port}"
    watch = GcsClient(f"udpin:127.0.0.1:{watch_port}")
    try:
        watch.wait_heartbeat(15)
        assert gcs(endpoint, "arm").returncode == 0
        took = gcs(endpoint, "takeoff", "--alt", "3")
        assert took.returncode == 0 and "MAV_RESULT_ACCEPTED" in took.stdout, took.stdout + took.stderr
        climbed = watch.wait(lambda m: m.get_type() == "GLOBAL_POSITION_INT" and m.relative_alt > 2500, 60)
        assert climbed is not None
        held = gcs(endpoint, "mode", "position")  # after the takeoff the vehicle holds in Hold
        assert held.returncode == 0 and "mode: Position" in held.stdout, held.stdout + held.stderr
        assert gcs(endpoint, "land").returncode == 0
        disarmed = watch.wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1
                              and not m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED, 90)
        assert disarmed is not None and any("disarmed: landed" in t for t in watch.statustexts)
    finally:
        watch.close()


def test_the_loggers_path_starts_without_the_flight_stack(tmp_path):
    """`tri-gcs log` (the client, the logger and the streams it asks for) imports neither Numba nor the
    autopilot's kernels: it is logging in a few tenths of a second, whatever the kernels' cache holds."""
    port = free_udp_port()
    probe = ("import sys, gcs_tools.cli as cli\n"
             f"code = cli.main(['--connect', 'udpin:127.0.0.1:{port}', '--timeout', '0.3', 'log', '--out', "
             f"{str(tmp_path / 'x.mcap')!r}])\n"
             "print(code, sorted(m for m in sys.modules if m.split('.')[0] in ('numba', 'sim', 'scipy')"
             " or m.startswith(('autopilot.control', 'gcs_tools.scenario'))))")
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=60)
    assert done.stdout.strip() == "1 []", done.stderr  # no vehicle: the heartbeat's error, after the imports
    assert "no heartbeat" in done.stderr
