"""Real ground-station software from PyPI (pinned in pyproject.toml) against tri-autopilot."""
import json
import select
import subprocess
import sys
import time
from pathlib import Path

import pytest

from gcs_tools.connection import GcsClient
from tests.conftest import free_udp_port

MAVSDK_CLIENT = r"""
import json, sys, time
from mavsdk import Mavsdk, Configuration, ComponentType
from mavsdk.plugins.action import Action, ActionResult
from mavsdk.plugins.telemetry import Telemetry
m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
m.add_any_connection(f"udpin://127.0.0.1:{sys.argv[1]}")
system = m.first_autopilot(15.0)
out = {"connected": bool(system and system.is_connected())}
tel = Telemetry(system)
samples = []
tel.subscribe_attitude_euler(lambda e, *a: samples.append((e.roll_deg, e.pitch_deg, e.yaw_deg, e.timestamp_us)))
time.sleep(2.0)
out["attitude_samples"] = len(samples)
out["last_attitude"] = samples[-1] if samples else None
out["arm_result"] = Action(system).arm().name
deadline = time.time() + 5.0
while not tel.armed() and time.time() < deadline:
    time.sleep(0.05)
out["armed"] = tel.armed()
print("RESULT " + json.dumps(out), flush=True)
m.destroy()
"""


@pytest.fixture
def realtime_vehicle(spawn):
    """The vehicle speaks to two GCS ports: one for the client under test, one for our reference."""
    sim_port, gcs_port, reference_port = free_udp_port(), free_udp_port(), free_udp_port()
    spawn("tri-sim", "--bind", f"127.0.0.1:{sim_port}", "--realtime", "--quiet")
    spawn("tri-autopilot", "--sim", f"127.0.0.1:{sim_port}", "--gcs", f"udpout:127.0.0.1:{gcs_port}",
          "--gcs", f"udpout:127.0.0.1:{reference_port}", "--realtime", "--quiet")
    return gcs_port, reference_port


def test_mavsdk_connects_reads_attitude_and_arms(realtime_vehicle):
    done = subprocess.run([sys.executable, "-c", MAVSDK_CLIENT, str(realtime_vehicle[0])], capture_output=True,
                          text=True, timeout=60)
    lines = [line for line in done.stdout.splitlines() if line.startswith("RESULT ")]
    assert lines, done.stdout[-2000:] + done.stderr[-2000:]
    result = json.loads(lines[0][7:])
    assert result["connected"]
    assert result["attitude_samples"] >= 20  # MAVSDK's default attitude rate over 2 s
    assert result["arm_result"] == "SUCCESS" and result["armed"] is True


def test_mavproxy_fetches_every_parameter(realtime_vehicle, tmp_path):
    mavproxy = Path(sys.executable).parent / "mavproxy.py"
    proc = subprocess.Popen([sys.executable, str(mavproxy), "--master", f"udpin:127.0.0.1:{realtime_vehicle[0]}",
                             "--daemon", "--non-interactive", "--state-basedir", str(tmp_path)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=tmp_path)
    lines = []
    try:
        deadline = time.monotonic() + 45
        while time.monotonic() < deadline:
            ready, _, _ = select.select([proc.stdout], [], [], 1.0)
            if ready:
                line = proc.stdout.readline()
                if not line:
                    break
                lines.append(line.strip())
                if "Received" in line and "parameters" in line:
                    break
    finally:
        proc.terminate()
        proc.wait(timeout=10)
    received = [line for line in lines if "Received" in line and "parameters" in line]
    assert received, "\n".join(lines[-30:])
    count = int(received[0].split("Received")[1].split()[0])
    reference = GcsClient(f"udpin:127.0.0.1:{realtime_vehicle[1]}")
    try:
        reference.wait_heartbeat(5)
        expected = reference.param_list()
    finally:
        reference.close()
    assert count == len(expected) and "SIM_SRV_STK_DEG" in expected
