"""The pytest plugin as a user meets it: a test file outside the repository, plain `pytest`."""
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from gcs_tools.log import read_mcap

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "test_stuck_servo_user.py"


def _pytest(folder: Path, *args):
    return subprocess.run([sys.executable, "-m", "pytest", "-q", "-s", "-p", "no:cacheprovider", *args],
                          cwd=folder, capture_output=True, text=True, timeout=600)


@pytest.fixture
def outside(tmp_path):
    folder = tmp_path / "user_project"
    folder.mkdir()
    return folder


def test_user_test_file_passes_outside_the_repository(outside):
    shutil.copy(EXAMPLE, outside / "test_user.py")
    done = _pytest(outside)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-2000:]
    assert "2 passed" in done.stdout


def test_the_same_example_fails_with_a_controller_that_loses_the_vehicle(outside):
    shutil.copy(EXAMPLE, outside / "test_user.py")
    done = _pytest(outside, "--tri-controller", "smc", "-k", "servo_sticks")
    assert done.returncode == 1, done.stdout[-3000:]
    assert re.search(r"(roll|pitch|yaw) error [+-]\d+\.\d+° at sim t=\d+\.\d+s exceeds ±(1|2\.5)° .*controller smc",
                     done.stdout), done.stdout[-3000:]
    assert "1 failed" in done.stdout


def test_an_unarmed_vehicle_or_a_bound_too_tight_fails(outside):
    """The world moves on its own (ρ(t), noise): neither an unarmed vehicle nor 0.001° can pass."""
    (outside / "test_cannot_pass.py").write_text(
        "def test_unarmed(tri_sitl):\n"
        "    tri_sitl.assert_attitude_within((1.0, 1.0, 2.5), for_s=5.0)\n"
        "def test_too_tight(tri_sitl):\n"
        "    tri_sitl.arm()\n"
        "    tri_sitl.wait_attitude(0, 0, 0, tol_deg=0.5, within_s=5.0)\n"
        "    tri_sitl.assert_attitude_within(0.001, for_s=2.0)\n")
    done = _pytest(outside)
    assert done.returncode == 1 and "2 failed" in done.stdout, done.stdout[-3000:]
    assert "the vehicle is NOT armed: call arm() first" in done.stdout
    assert re.search(r"error [+-]\d+\.\d+° at sim t=\d+\.\d+s exceeds ±0\.001°", done.stdout), done.stdout[-3000:]


def test_failing_assertion_reports_worst_sample_and_keeps_logs(outside):
    (outside / "test_fails.py").write_text(
        "def test_too_tight(tri_sitl):\n"
        "    tri_sitl.arm()\n"
        "    tri_sitl.set_attitude_target(roll_deg=10.0)\n"
        "    tri_sitl.assert_attitude_within(0.01, for_s=2.0)\n")
    done = _pytest(outside)
    assert done.returncode == 1
    out = done.stdout
    assert re.search(r"roll error [+-]\d+\.\d+° at sim t=\d+\.\d+s exceeds ±0\.01°", out), out[-3000:]
    kept = re.findall(r"^\s+(/\S+\.(?:mcap|tlog|log))$", out, re.MULTILINE)
    assert {Path(p).suffix for p in kept} == {".mcap", ".tlog", ".log"}, out[-3000:]
    assert any(p.endswith("_autopilot.log") for p in kept), out[-3000:]
    for path in kept:
        assert Path(path).stat().st_size > 0
    # the MCAP, written from the .tlog at teardown, holds the run: the 2 s asserted at 100 Hz and what came before
    logged = read_mcap(next(p for p in kept if p.endswith(".mcap")))
    stamps = [m["time_boot_ms"] for m in logged["ATTITUDE"]]
    assert len(stamps) >= 200 and stamps[-1] - stamps[0] >= 2000 and "HIL_STATE_QUATERNION" in logged
    shutil.rmtree(Path(kept[0]).parent.parent, ignore_errors=True)


def test_a_session_with_sitl_tests_starts_the_daemon_forker_at_collection_and_one_without_does_not(outside):
    (outside / "test_sitl.py").write_text(
        "from gcs_tools import forker\n\n"
        "def test_before_any_sitl_test():\n"
        "    assert forker._forker is not None\n\n"
        "def test_sitl(tri_sitl):\n"
        "    tri_sitl.run_for(0.1)\n"
        "    assert all(isinstance(p, forker.ForkedDaemon) for p in tri_sitl.processes.procs)\n")
    (outside / "test_plain.py").write_text(
        "from gcs_tools import forker\n\n"
        "def test_no_forker():\n"
        "    assert forker._forker is None\n")
    done = _pytest(outside, "test_sitl.py")
    assert done.returncode == 0 and "2 passed" in done.stdout, done.stdout[-3000:] + done.stderr[-2000:]
    done = _pytest(outside, "test_plain.py")
    assert done.returncode == 0 and "1 passed" in done.stdout, done.stdout[-3000:] + done.stderr[-2000:]
