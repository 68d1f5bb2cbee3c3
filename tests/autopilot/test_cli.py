"""`tri-autopilot` refuses bad input at once: one line naming what is wrong, exit 2, no traceback."""
import subprocess

import pytest

from gcs_tools.scenario import _console_script


@pytest.mark.parametrize("args,message", [
    (["--param", "FTC_P=4"], "FTC_P=4 rejected"),
    (["--param", "FTC_NOPE=1"], "unknown parameter 'FTC_NOPE'"),
    (["--param", "FTC_P=abc"], "--param FTC_P: 'abc' is not a number"),
    (["--param", "FTC_P"], "--param 'FTC_P': expected NAME=VALUE"),
    (["--gcs", "udp:1"], "unknown host 'udp' in endpoint 'udpout:udp:1'"),
    (["--sim", "localhost:x"], "bad HOST:PORT 'localhost:x'"),
    (["--signing-key", "zz"], "--signing-key must be 64 hex digits"),
    (["--airframe", "nope"], "unknown airframe 'nope'"),
    (["--spin-us", "nan"], "--spin-us must be within"),
])
def test_bad_input_is_one_clear_line(args, message):
    done = subprocess.run([*_console_script("tri-autopilot"), "--quiet", *args], capture_output=True, text=True,
                          timeout=30)
    assert done.returncode == 2, done.stderr
    assert "Traceback" not in done.stderr
    assert done.stderr.startswith("tri-autopilot: error: ") and message in done.stderr, done.stderr


def test_the_airframe_names_its_controller():
    from autopilot.control.profiles import load_profile

    assert (load_profile("tri1").defaults.controller, load_profile("paper").defaults.controller) == ("ftc_relaxed", "ftc")
