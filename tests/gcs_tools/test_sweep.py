"""A small sweep through the real SITL: each case gets its own report, the summary lists them all."""
import json
import subprocess
import sys


def test_sweep_over_stuck_angles(tmp_path):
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
    done = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "scenario", "run", str(scenario), "--out", str(out)],
                          capture_output=True, text=True, timeout=600)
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
    assert "| -5.0 | ftc | held |" in (out / "report.md").read_text()


def test_scenario_runner_leaves_no_orphans_when_interrupted(tmp_path):
    import os
    import signal
    import time

    scenario = tmp_path / "long.toml"
    scenario.write_text('name = "long"\nduration_s = 600.0\nestimator = "truth"\n')
    runner = subprocess.Popen([sys.executable, "-m", "gcs_tools.cli", "scenario", "run", str(scenario), "--out",
                               str(tmp_path / "out")], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 30
    children = []
    while time.monotonic() < deadline and len(children) < 2:
        time.sleep(0.5)
        children = [int(p) for p in subprocess.run(["pgrep", "-P", str(runner.pid)], capture_output=True,
                                                    text=True).stdout.split()]
    assert len(children) == 2, "tri-sim and tri-autopilot should be running"
    time.sleep(2.0)
    for sig in (signal.SIGINT,):
        runner.send_signal(sig)
    runner.wait(timeout=20)
    time.sleep(0.5)
    alive = [pid for pid in children if os.path.exists(f"/proc/{pid}") and
             "Z" not in open(f"/proc/{pid}/stat").read().split()[2]]
    assert alive == [], f"orphans left: {alive}"


def test_killed_runner_takes_its_processes_along(tmp_path):
    import os
    import signal
    import time

    scenario = tmp_path / "long.toml"
    scenario.write_text('name = "long"\nduration_s = 600.0\nestimator = "truth"\n')
    runner = subprocess.Popen([sys.executable, "-m", "gcs_tools.cli", "scenario", "run", str(scenario), "--out",
                               str(tmp_path / "out")], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 30
    children = []
    while time.monotonic() < deadline and len(children) < 2:
        time.sleep(0.5)
        children = [int(p) for p in subprocess.run(["pgrep", "-P", str(runner.pid)], capture_output=True,
                                                    text=True).stdout.split()]
    assert len(children) == 2
    runner.send_signal(signal.SIGKILL)
    runner.wait()
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and any(os.path.exists(f"/proc/{pid}") for pid in children):
        time.sleep(0.2)
    assert not any(os.path.exists(f"/proc/{pid}") for pid in children)
