"""The paper's scenario end to end: tri-gcs starts sim + autopilot, injects over MAVLink, logs, reports."""
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def paper_report(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper_table1")
    done = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "scenario", "run",
                           str(ROOT / "scenarios" / "paper_table1.toml"), "--out", str(out)],
                          capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr[-3000:]
    return out, json.loads((out / "report.json").read_text())


def test_ftc_post_fault_within_the_papers_result(paper_report):
    _, report = paper_report
    ftc = report["runs"]["ftc"]
    assert not ftc["diverged"]
    assert ftc["attitude_source"].startswith("sim truth")
    roll, pitch, yaw = ftc["post_fault"]["max_abs_deg"]
    assert roll <= 1.0 and pitch <= 1.0 and yaw <= 2.5, ftc["post_fault"]
    assert ftc["post_fault"]["samples"] > 2500  # 100 Hz over 30 s, minus what UDP dropped


def test_ftc_beats_smc_on_pitch_and_yaw_rms(paper_report):
    _, report = paper_report
    ftc, smc = report["runs"]["ftc"], report["runs"]["smc"]
    for axis in (1, 2):
        assert ftc["post_fault"]["rms_deg"][axis] < smc["post_fault"]["rms_deg"][axis]


def test_fault_was_injected_over_mavlink_at_its_time(paper_report):
    _, report = paper_report
    for run in report["runs"].values():
        assert run["fault_angle_deg"] == pytest.approx(-2.5)
        assert run["fault_detected_at_s"] == pytest.approx(30.0, abs=1e-9)  # sent ahead: at its step


def test_report_files(paper_report):
    out, report = paper_report
    md = (out / "report.md").read_text()
    assert "ftc (paper)" in md and "smc (ours)" in md
    for name in ("attitude", "forces_n", "tilt", "lambda", "pwm"):
        png = out / f"{name}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (out / "ftc.mcap").stat().st_size > 0 and (out / "smc.tlog").stat().st_size > 0
    assert report["sim_speed_x"] > 1.0


def test_inprocess_run_agrees_with_the_sitl_run(paper_report, tmp_path):
    """The same scenario without processes or sockets: the SITL pipeline (MAVLink, UDP, lockstep,
    relayed injection) must not change the result beyond the injection's few-ms latency."""
    _, sitl = paper_report
    out = tmp_path / "inprocess"
    done = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "scenario", "run",
                           str(ROOT / "scenarios" / "paper_table1.toml"), "--out", str(out), "--inprocess"],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    local = json.loads((out / "report.json").read_text())
    for key in ("max_abs_deg", "rms_deg"):
        assert local["runs"]["ftc"]["post_fault"][key] == pytest.approx(sitl["runs"]["ftc"]["post_fault"][key],
                                                                        abs=0.02)
    # the SMC's loss, counted from the injection each run had (over MAVLink it lands a few sim-ms late,
    # more the faster the lockstep runs)
    after = {name: r["runs"]["smc"]["diverged_at_s"] - r["runs"]["smc"]["fault_detected_at_s"]
             for name, r in (("in-process", local), ("sitl", sitl))}
    assert after["in-process"] == pytest.approx(after["sitl"], abs=0.05), after


@pytest.mark.parametrize("kwargs,message", [
    ({"params": {"FTC_P": 4}}, r"tri-autopilot exited with status 2 at start-up: tri-autopilot: error: FTC_P=4 rejected"),
    ({"controller": "ftc_nope"}, r"tri-autopilot exited with status 2 at start-up: .*invalid choice: 'ftc_nope'"),
    ({"params": {"SIM_NOPE": 1}}, r"tri-sim exited with status 2 at start-up: tri-sim: error: --param SIM_NOPE=1"),
])
@pytest.mark.parametrize("fork", [True, False], ids=["forked", "fresh"])
def test_a_daemon_that_dies_at_start_up_is_reported_at_once_with_its_reason(kwargs, message, fork):
    import time

    from gcs_tools.connection import GcsClient, GcsError
    from gcs_tools.scenario import SitlProcesses

    with SitlProcesses(**kwargs, fork=fork) as sitl:
        client = GcsClient(sitl.gcs_endpoint)
        started = time.monotonic()
        with pytest.raises(GcsError, match=message):
            sitl.wait_ready(client, timeout_s=20.0)
        client.close()
        assert time.monotonic() - started < 8.0  # not the 20 s heartbeat timeout


def test_scenario_run_refuses_a_bad_parameter_before_starting_anything(tmp_path):
    scenario = tmp_path / "bad.toml"
    scenario.write_text('name = "bad"\n[params]\nFTC_NOPE = 1\n')
    done = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "scenario", "run", str(scenario), "--out",
                           str(tmp_path / "out")], capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and "[params] FTC_NOPE: unknown parameter 'FTC_NOPE'" in done.stderr, done.stderr
    assert "Traceback" not in done.stderr


def test_a_sim_port_taken_after_it_was_chosen_is_replaced(monkeypatch, tmp_path):
    """`free_udp_port` can only say a port was free: another socket may take it before tri-sim binds it."""
    import socket

    from gcs_tools import scenario
    from gcs_tools.connection import GcsClient

    taken = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    taken.bind(("127.0.0.1", 0))
    ports = [scenario.free_udp_port(), taken.getsockname()[1]]  # the GCS port, then the sim's: taken
    real = scenario.free_udp_port
    monkeypatch.setattr(scenario, "free_udp_port", lambda: ports.pop(0) if ports else real())
    try:
        with scenario.SitlProcesses(log_dir=tmp_path) as sitl:
            assert sitl.sim_port == taken.getsockname()[1]
            client = GcsClient(sitl.gcs_endpoint)
            sitl.wait_ready(client)
            client.close()
            assert sitl.sim_port != taken.getsockname()[1] and sitl.alive()
    finally:
        taken.close()


@pytest.mark.parametrize("own_client", [True, False])
def test_a_pairs_own_client_holds_the_gcs_port_before_the_daemons_start(monkeypatch, tmp_path, own_client):
    """With `client=True` (the fixture, the scenario runner) the GCS port is the client's socket's, bound before
    any daemon starts, so no process asking for a free port meanwhile (another pair, under pytest-xdist) is given
    it and hears this pair's telemetry; an endpoint for a client that binds it itself is a port free a moment ago."""
    import errno
    import socket

    from gcs_tools import scenario

    held = []
    launch = scenario.SitlProcesses._launch

    def probing_launch(self):
        probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as pymavlink's udpin binds: it may share a
        try:  # port whose holder set SO_REUSEADDR too
            probe.bind(("127.0.0.1", self.gcs_port))
            held.append(False)
        except OSError as exc:
            held.append(exc.errno == errno.EADDRINUSE)
        finally:
            probe.close()
        launch(self)

    monkeypatch.setattr(scenario.SitlProcesses, "_launch", probing_launch)
    with scenario.SitlProcesses(log_dir=tmp_path, client=own_client) as sitl:
        if own_client:
            assert sitl.gcs_client.endpoint == sitl.gcs_endpoint  # the picked port, as its errors name it
            assert sitl.wait_ready(sitl.gcs_client).get_srcSystem() == 1
        else:
            assert sitl.gcs_client is None
    assert held == [own_client]
