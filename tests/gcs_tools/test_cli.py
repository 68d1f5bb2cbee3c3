"""`tri-gcs` as a user runs it: exit codes and messages."""
import subprocess
import sys

import pytest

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
    assert bad.returncode == 1 and "DENIED" in bad.stderr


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
