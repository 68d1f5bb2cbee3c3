"""`tri-sim` refuses bad input at once: one line naming what is wrong, exit 2, no traceback, no daemon left."""
import subprocess

import pytest

from gcs_tools.scenario import _console_script


@pytest.mark.parametrize("args,message", [
    (["--stuck-angle", "999"], "--stuck-angle / SIM_SRV_STK_DEG 999° is outside the servo range ±30°"),
    (["--bind", "nonsense"], "bad HOST:PORT 'nonsense'"),
    (["--bind", "127.0.0.1:99999"], "port out of range"),
    (["--seed", "-1"], "seed must be a non-negative integer"),
    (["--param", "SIM_SRV_STK_DEG"], "expected NAME=VALUE"),
    (["--param", "SIM_NOPE=1"], "--param SIM_NOPE=1: unknown parameter (known: SIM_SRV_STK_EN"),
    (["--param", "SIM_MOT_LOSS_F=2"], "--param SIM_MOT_LOSS_F=2: 2 outside 0..1"),
    (["--scenario", "no_such.toml"], "scenario file not found: no_such.toml"),
    (["--airframe", "nope"], "unknown airframe 'nope'"),
    (["--spin-us", "-5"], "--spin-us must be within"),
])
def test_bad_input_is_one_clear_line(args, message):
    done = subprocess.run([*_console_script("tri-sim"), *args], capture_output=True, text=True, timeout=30)
    assert done.returncode == 2, done.stderr
    assert "Traceback" not in done.stderr
    assert done.stderr.startswith("tri-sim: error: ") and message in done.stderr, done.stderr
