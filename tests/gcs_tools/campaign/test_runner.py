"""Campaign runs: local and Ray give the same table, a killed campaign resumes to it, crashes are rows."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from gcs_tools.campaign.plan import load_campaign
from gcs_tools.campaign.results import JOURNAL, TABLE, TIMING_COLUMNS, read_table, run_case
from gcs_tools.campaign.runner import CampaignRunError, run_campaign

ROOT = Path(__file__).resolve().parents[3]
SMALL = ROOT / "scenarios" / "campaign_small.toml"


def comparable(path: Path) -> list[dict]:
    """The table without the columns that say how fast a case ran."""
    return [{k: v for k, v in row.items() if k not in TIMING_COLUMNS} for row in read_table(path)]


@pytest.fixture(scope="module")
def local_table(tmp_path_factory):
    out = tmp_path_factory.mktemp("local")
    summary = run_campaign(load_campaign(SMALL), out, workers=2, log=lambda *_: None, progress=False)
    assert summary["done"] == 8 and not summary["interrupted"]
    return comparable(out / TABLE)


def test_small_campaign_judges_each_controller(local_table):
    rows = local_table
    assert [r["index"] for r in rows] == list(range(8)) and all(r["status"] == "ok" for r in rows)
    by = {(r["controller"], r["stuck_angle_deg"]): r for r in rows if r["group"] == "ideal"}
    # the paper's FTC holds both stuck angles on its own model; the SMC loses attitude (physics.md §4)
    assert by[("ftc", -10.0)]["survived"] and by[("ftc", 5.0)]["survived"]
    assert by[("ftc", -10.0)]["post_max_roll_deg"] < 1.0
    assert not by[("smc", -10.0)]["survived"] and by[("smc", -10.0)]["lost_at_s"] > 10.0
    stand = [r for r in rows if r["group"] == "stand"]
    near_trim = [r for r in stand if r["stuck_angle_deg"] == -2.5]
    assert all(r["survived"] and r["yaw_relaxed"] and r["spin_mean_rad_s"] > 5.0 for r in near_trim)
    assert all(r["post_max_roll_deg"] < 1.0 and r["post_max_yaw_deg"] is None for r in near_trim)
    assert all(not r["survived"] for r in stand if r["stuck_angle_deg"] == -25.0)


def test_ray_backend_gives_the_same_table(tmp_path, local_table):
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        run_campaign(load_campaign(SMALL), tmp_path, backend="ray", log=lambda *_: None, progress=False)
    finally:
        ray.shutdown()
    assert comparable(tmp_path / TABLE) == local_table


def cli(*args, **kwargs):
    return subprocess.Popen([sys.executable, "-m", "gcs_tools.cli", "campaign", *map(str, args)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
                            env={**os.environ, "CI": "1"}, **kwargs)


def wait_for_rows(journal: Path, count: int, proc, timeout_s: float = 120.0) -> int:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if journal.is_file() and journal.read_text().count("\n") >= count:
            return journal.read_text().count("\n")
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.02)
    raise AssertionError(f"fewer than {count} rows in {journal} after {timeout_s} s")


def test_resume_after_kill_9_gives_the_same_table(tmp_path, local_table):
    proc = cli("run", SMALL, "--out", tmp_path, "--workers", "2")
    wait_for_rows(tmp_path / JOURNAL, 2, proc)
    os.killpg(proc.pid, signal.SIGKILL)  # the driver and its workers, mid-campaign
    proc.wait()
    done = (tmp_path / JOURNAL).read_text().count("\n")
    assert 2 <= done < 8
    with open(tmp_path / JOURNAL, "a") as f:
        f.write('{"index": 7, "status": "ok", "surv')  # a line torn by the kill: dropped and flown again
    partial = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "campaign", "report", str(tmp_path)],
                             capture_output=True, text=True, timeout=120)  # the report of what the kill left
    assert partial.returncode == 0, partial.stderr
    assert f"{done} of 8 cases flown in-process (**{8 - done} not yet" in partial.stdout
    again = cli("run", SMALL, "--out", tmp_path, "--workers", "2")
    out, err = again.communicate(timeout=300)
    assert again.returncode == 0, err[-2000:]
    assert "already done" in err and f"{8 - done} to fly" in err
    assert comparable(tmp_path / TABLE) == local_table
    assert "8 of 8 cases flown" in out  # the report


def test_ctrl_c_keeps_what_is_done(tmp_path):
    proc = cli("run", SMALL, "--out", tmp_path, "--workers", "1")
    wait_for_rows(tmp_path / JOURNAL, 1, proc)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err[-2000:]
    assert "stopped:" in err and "run the same command again" in err
    rows = read_table(tmp_path / TABLE)
    assert 1 <= len(rows) < 8 and all(r["status"] == "ok" for r in rows)  # no case recorded as interrupted


def crashing_runner(case, timeout_s, success):
    """Case 2's worker dies; case 3 is a controller that does not exist (a real error inside run_case)."""
    if case.index == 2:
        os._exit(9)
    if case.index == 3:
        case.controller = "no_such_controller"
    return run_case(case, timeout_s, success)


def test_a_crashing_case_is_recorded_and_the_rest_fly(tmp_path, local_table):
    summary = run_campaign(load_campaign(SMALL), tmp_path, workers=2, log=lambda *_: None, progress=False,
                           case_runner=crashing_runner)
    rows = {r["index"]: r for r in read_table(tmp_path / TABLE)}
    assert sorted(rows) == list(range(8)) and summary["statuses"] == {"ok": 6, "crashed": 1, "error": 1}
    assert rows[2]["status"] == "crashed" and "also when flown alone" in rows[2]["error"]
    assert rows[3]["status"] == "error" and "no_such_controller" in rows[3]["error"] and not rows[3]["survived"]
    assert rows[2]["controller"] == "ftc" and rows[2]["stuck_angle_deg"] == 5.0  # its inputs are kept
    expected = {r["index"]: r for r in local_table}
    for i in (0, 1, 4, 5, 6, 7):  # the cases in flight beside the crash were flown again, with the same result
        assert {k: v for k, v in rows[i].items() if k not in TIMING_COLUMNS} == expected[i]


def test_a_case_over_its_time_limit_is_recorded(tmp_path):
    campaign = load_campaign(SMALL)
    campaign.case_timeout_s = 0.05
    campaign.cases = [case for case in campaign.cases if case.group == "stand"][:2]
    for case in campaign.cases:  # an hour of sim time each: flown at any speed, longer than the limit
        case.data["duration_s"] = 3600.0
    run_campaign(campaign, tmp_path, workers=1, log=lambda *_: None, progress=False, report=False)
    rows = read_table(tmp_path / TABLE)
    assert [r["status"] for r in rows] == ["timeout", "timeout"]
    assert "timed out after 0.05 s" in rows[0]["error"]


def test_directory_of_another_campaign_is_refused(tmp_path):
    small = load_campaign(SMALL)
    small.cases = small.cases[:1]
    run_campaign(small, tmp_path, workers=1, log=lambda *_: None, progress=False, report=False)
    other = load_campaign(SMALL)
    other.digest = "another"
    with pytest.raises(CampaignRunError, match="holds another campaign .* --restart"):
        run_campaign(other, tmp_path, log=lambda *_: None)
    done = cli("run", tmp_path / "missing.toml", "--out", tmp_path / "x")
    out, err = done.communicate(timeout=60)
    assert done.returncode == 2 and "campaign file not found" in err


def test_equivalence_sample_over_udp(tmp_path):
    """One case re-flown by tri-sim + tri-autopilot over UDP: its metrics agree with the in-process run."""
    text = SMALL.read_text().split("[[groups]]")[0] + """
[[groups]]
name = "ideal"
scenario = "paper_table1"
controllers = ["ftc"]
[groups.grid]
duration_s = [16.0]
fault_time_s = [8.0]
stuck_angle_deg = [-5.0]
"""
    path = tmp_path / "one.toml"
    path.write_text(text.replace('seed = 3', 'seed = 4'))
    out = tmp_path / "out"
    run_campaign(load_campaign(path), out, workers=1, log=lambda *_: None, progress=False, equivalence=0.5)
    report = json.loads((out / "report.json").read_text())
    [eq] = report["equivalence"]
    assert eq["status"] == "ok" and eq["survived_inprocess"] and eq["survived_udp"]
    for metric in ("post_max_roll_deg", "post_max_pitch_deg"):
        assert eq["udp"][metric] is not None and eq["diff"][metric] < 0.2, eq
    assert (out / "equivalence" / "case_00000" / "ftc.mcap").is_file()
    assert "agreed in **1 of 1**" in (out / "report.md").read_text()


def test_a_directory_in_use_is_refused(tmp_path):
    from gcs_tools.campaign.runner import _lock, _unlock

    out = tmp_path / "busy"
    proc = cli("run", SMALL, "--out", out, "--workers", "1")
    try:
        wait_for_rows(out / JOURNAL, 1, proc)
        with pytest.raises(CampaignRunError, match="in use by another"):
            _lock(out)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    _lock(out)  # free again once its runner is gone
    _unlock(out)
