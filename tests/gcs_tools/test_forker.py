"""Daemons forked by the warm forker (`gcs_tools.forker`) behave as freshly started ones, and start at once."""
import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from gcs_tools import forker
from gcs_tools.connection import GcsClient
from gcs_tools.scenario import SitlProcesses, free_udp_port, prepare
from sim.scenario import load_scenario

from .processes import alive

STREAMED = ("ATTITUDE", "HIL_STATE_QUATERNION")


def _streams(fork: bool, until_s: float = 1.5) -> dict:
    """Every step's ATTITUDE (the autopilot's estimate) and relayed truth up to until_s of sim time, by kind and
    time: the paper's world (ρ(t), noise) disarmed, so that nothing but the two processes decides them."""
    sc = load_scenario("paper_table1")
    with SitlProcesses(sc.airframe, sc.plant, "ftc", sc.estimator, sc.path, seed=7, batched=True, fork=fork) as sitl:
        assert all(isinstance(p, forker.ForkedDaemon) == fork for p in sitl.procs)
        client = GcsClient(sitl.gcs_endpoint)
        rows = {}

        def keep(msg):
            kind = msg.get_type()
            if kind in STREAMED:
                fields = msg.to_dict()
                rows[kind, fields.get("time_usec", fields.get("time_boot_ms"))] = fields

        try:
            sitl.wait_ready(client)
            prepare(client, 500.0)
            client.listeners.append(keep)
            assert client.wait_sim_time(until_s, 30.0)
        finally:
            client.close()
    return rows


def test_a_forked_pair_computes_what_a_freshly_started_pair_does():
    forked, fresh = _streams(True), _streams(False)
    common = set(forked) & set(fresh)
    for kind in STREAMED:  # 500 Hz from when the streams were asked for: most of the second both saw
        assert sum(k == kind for k, _ in common) > 250, kind
    assert [k for k in sorted(common) if forked[k] != fresh[k]] == []


def test_the_forker_starts_a_pair_at_once_and_reports_its_exit(tmp_path):
    pool = forker.shared_forker()
    assert pool is not None
    with SitlProcesses(log_dir=tmp_path) as sitl:  # the forker is up: the pair is two forks
        client = GcsClient(sitl.gcs_endpoint)
        started = time.monotonic()
        sitl.wait_ready(client)
        assert time.monotonic() - started < 0.5  # a fresh pair takes ~1 s to import and load its kernels
        client.close()
        sim, autopilot = sitl.procs
        with pytest.raises(subprocess.TimeoutExpired):
            sim.wait(0.2)
        for proc, name in ((sim, "tri-sim"), (autopilot, "tri-autopilot")):  # as `ps`, `pgrep [-f]` see them
            with open(f"/proc/{proc.pid}/comm") as comm, open(f"/proc/{proc.pid}/cmdline", "rb") as cmdline:
                assert comm.read().strip() == name
                args = cmdline.read().replace(b"\0", b" ").decode().split()
                assert args[0] == name and "--lockstep" in args and "--spin-us" in args, args
    assert (sim.returncode, autopilot.returncode) == (0, 0)  # SIGTERM: a clean stop
    assert "tri-autopilot: stopped at sim t=" in sitl.log_paths[1].read_text()
    # and the autopilot answered the sim's first step while it asked for the sim's parameters: none sent twice
    assert " 0 re-sent" in sitl.log_paths[0].read_text()


def test_a_forked_daemon_killed_reports_the_signal(tmp_path):
    daemon = forker.shared_forker().start("tri-sim", ["--bind", f"127.0.0.1:{free_udp_port()}", "--lockstep"],
                                         tmp_path / "sim.log")
    assert daemon.poll() is None
    os.kill(daemon.pid, signal.SIGKILL)
    assert daemon.wait(5.0) == -signal.SIGKILL


def test_the_forker_and_its_daemons_die_with_the_process_that_started_them(tmp_path):
    script = textwrap.dedent(f"""
        import time
        from gcs_tools.forker import shared_forker
        from gcs_tools.scenario import free_udp_port
        pool = shared_forker()
        daemon = pool.start("tri-sim", ["--bind", f"127.0.0.1:{{free_udp_port()}}", "--lockstep"],
                            {str(tmp_path / 'sim.log')!r})
        print(pool.proc.pid, daemon.pid, flush=True)
        time.sleep(60)
    """)
    parent = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    pids = [int(p) for p in parent.stdout.readline().split()]
    parent.kill()
    parent.wait()
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline and alive(pids):
        time.sleep(0.05)
    assert alive(pids) == []


def test_turned_off_or_in_another_environment_a_pair_starts_fresh(monkeypatch, tmp_path):
    first = forker.shared_forker()
    monkeypatch.setenv("TRI_SITL_FORK", "0")
    assert forker.shared_forker() is None
    sitl = SitlProcesses(log_dir=tmp_path).start()
    try:
        assert all(isinstance(p, subprocess.Popen) for p in sitl.procs)
    finally:
        sitl.stop()
    monkeypatch.setenv("TRI_SITL_FORK", "1")  # another environment than the forker was started in: a new one
    second = forker.shared_forker()
    assert second is not first and second.env == dict(os.environ) and not first.alive()


def _ready(sitl: SitlProcesses) -> None:
    client = GcsClient(sitl.gcs_endpoint)
    sitl.wait_ready(client)
    client.close()


def test_a_pair_running_when_the_environment_changes_runs_on(monkeypatch, tmp_path):
    with SitlProcesses(log_dir=tmp_path / "a") as first:
        _ready(first)
        monkeypatch.setenv("TRI_SITL_TEST_MARK", "1")
        with SitlProcesses(log_dir=tmp_path / "b") as second:  # from a new forker, in the new environment
            _ready(second)
            assert first.procs[0].forker is not second.procs[0].forker
            assert first.alive() and second.alive()
    assert [p.returncode for p in (*first.procs, *second.procs)] == [0, 0, 0, 0]  # each stopped by its SIGTERM


def test_a_forker_that_fails_to_start_a_daemon_leaves_the_pair_to_start_fresh(monkeypatch, tmp_path):
    def broken(self, daemon, args, log_path):
        raise BrokenPipeError("the forker is gone")

    monkeypatch.setattr(forker.Forker, "start", broken)
    with SitlProcesses(log_dir=tmp_path) as sitl:
        assert all(isinstance(p, subprocess.Popen) for p in sitl.procs)
        _ready(sitl)
