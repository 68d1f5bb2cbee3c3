"""A small sweep through the real SITL: each case gets its own report, the summary lists them all."""
import json
import subprocess
import sys

import pytest

from .processes import alive


@pytest.mark.parametrize("mode", [[], ["--inprocess"]], ids=["sitl", "inprocess"])
def test_sweep_over_stuck_angles(tmp_path, mode):
    scenario = tmp_path / "mini_sweep.toml"
    scenario.write_text('''
name = "mini_sweep"
airframe = "paper"
plant = "ideal"
controllers = ["ftc", "smc"]
estimator = "truth"
duration_s = 6.0
fault_time_s = 3.0
[disturbance]
sines = [{amplitude = [0.2, 0.2, 0.1], freq_hz = 0.5}]
[[faults]]
t_s = 3.0
kind = "servo_stuck"
angle_deg = -2.5
[sweep]
stuck_angle_deg = [-5.0, 5.0]
''')
    out = tmp_path / "out"
    done = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "scenario", "run", str(scenario), "--out", str(out),
                           *mode], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    summary = json.loads((out / "report.json").read_text())
    rows = summary["sweep"]
    assert [(r["stuck_angle_deg"], r["controller"]) for r in rows] == [(-5.0, "ftc"), (-5.0, "smc"),
                                                                        (5.0, "ftc"), (5.0, "smc")]
    for case in ("case_00", "case_01"):
        case_report = json.loads((out / case / "report.json").read_text())
        assert {r["fault_angle_deg"] for r in case_report["runs"].values()} == {-5.0 if case == "case_00" else 5.0}
    ftc = [r for r in rows if r["controller"] == "ftc"]
    assert all(not r["diverged"] and max(r["post_fault"]["max_abs_deg"]) < 1.0 for r in ftc)
    assert all(r["diverged"] for r in rows if r["controller"] == "smc")
    assert "| -5.0 | ftc | held through the fault" in (out / "report.md").read_text()


def _start_long_run(tmp_path, **popen):
    """A 600 s scenario under tri-gcs; returns the runner and the pids of every process under it: its sim and
    autopilot (forked by the daemon forker, itself one of them; or started fresh)."""
    import time

    scenario = tmp_path / "long.toml"
    scenario.write_text('name = "long"\nduration_s = 600.0\nestimator = "truth"\n')
    runner = subprocess.Popen([sys.executable, "-m", "gcs_tools.cli", "scenario", "run", str(scenario), "--out",
                               str(tmp_path / "out")], **popen)
    deadline = time.monotonic() + 30
    under = []
    while time.monotonic() < deadline and sum(_name(pid).startswith("tri-") for pid in under) < 2:
        time.sleep(0.5)
        under = _descendants(runner.pid)
    assert sorted(_name(pid) for pid in under if _name(pid).startswith("tri-")) == ["tri-autopilot", "tri-sim"], \
        "tri-sim and tri-autopilot should be running"
    return runner, under


def _descendants(pid: int) -> list[int]:
    found = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True).stdout
    children = [int(p) for p in found.split()]
    return children + [d for child in children for d in _descendants(child)]


def _name(pid: int) -> str:
    """The process's name (`comm`): a daemon's console script, or the name its fork gave itself."""
    try:
        with open(f"/proc/{pid}/comm") as fh:
            return fh.read().strip()
    except FileNotFoundError:
        return ""


def test_scenario_runner_leaves_no_orphans_when_interrupted(tmp_path):
    import signal
    import time

    runner, children = _start_long_run(tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(2.0)
    runner.send_signal(signal.SIGINT)
    runner.wait(timeout=20)
    time.sleep(0.5)
    assert alive(children) == [], "orphans left after Ctrl-C"


def test_killed_runner_takes_its_processes_along(tmp_path):
    import signal
    import time

    runner, children = _start_long_run(tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    runner.send_signal(signal.SIGKILL)
    runner.wait()
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and alive(children):
        time.sleep(0.2)
    assert alive(children) == [], "orphans left after SIGKILL of the runner"


def test_ctrl_c_in_a_terminal_stops_everything_without_a_traceback(tmp_path):
    """A terminal's Ctrl-C reaches the runner's whole process group (the daemon forker too, not its daemons)."""
    import os
    import signal
    import time

    runner, under = _start_long_run(tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                    start_new_session=True)
    time.sleep(1.0)
    os.killpg(runner.pid, signal.SIGINT)
    _, err = runner.communicate(timeout=20)
    assert "interrupted" in err and "Traceback" not in err, err[-2000:]
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and alive(under):
        time.sleep(0.2)
    assert alive(under) == [], "orphans left after Ctrl-C"
