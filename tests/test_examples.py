"""The shipped pymavlink example, run as a user would against a running vehicle."""
import subprocess
import sys
from pathlib import Path

from gcs_tools.connection import GcsClient, mav
from tests.conftest import free_udp_port

ROOT = Path(__file__).resolve().parents[1]


def test_fly_and_inject_reports_results_by_name_and_leaves_the_vehicle_disarmed(spawn):
    sim_port, gcs_port, watch_port = free_udp_port(), free_udp_port(), free_udp_port()
    spawn("tri-sim", "--bind", f"127.0.0.1:{sim_port}", "--quiet")
    spawn("tri-autopilot", "--sim", f"127.0.0.1:{sim_port}", "--gcs", f"udpout:127.0.0.1:{gcs_port}",
          "--gcs", f"udpout:127.0.0.1:{watch_port}", "--quiet")
    done = subprocess.run([sys.executable, str(ROOT / "examples" / "fly_and_inject.py"),
                           f"udpin:127.0.0.1:{gcs_port}"], capture_output=True, text=True, timeout=90)
    assert done.returncode == 0, done.stdout + done.stderr
    out = done.stdout
    for line in ("arm: MAV_RESULT_ACCEPTED", "inject servo stuck: MAV_RESULT_ACCEPTED", "disarm: MAV_RESULT_ACCEPTED"):
        assert line in out, out
    assert out.count("target (") == 5
    watch = GcsClient(f"udpin:127.0.0.1:{watch_port}")
    try:
        hb = watch.wait_heartbeat(5)
        assert not hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED
    finally:
        watch.close()


def test_mission_example_flies_a_square_and_ends_landed_and_disarmed(spawn):
    sim_port, gcs_port = free_udp_port(), free_udp_port()
    spawn("tri-sim", "--plant", "free", "--airframe", "tri1", "--bind", f"127.0.0.1:{sim_port}", "--quiet")
    spawn("tri-autopilot", "--airframe", "tri1", "--sim", f"127.0.0.1:{sim_port}", "--gcs",
          f"udpout:127.0.0.1:{gcs_port}", "--quiet")
    done = subprocess.run([sys.executable, str(ROOT / "examples" / "mission.py"), f"udpin:127.0.0.1:{gcs_port}"],
                          capture_output=True, text=True, timeout=300)
    out = done.stdout
    assert done.returncode == 0, out[-3000:] + done.stderr[-2000:]
    assert "upload: MAV_MISSION_ACCEPTED" in out and "mission start: MAV_RESULT_ACCEPTED" in out
    reached = [int(line.split()[2]) for line in out.splitlines() if line.startswith("reached item")]
    assert reached == list(range(7)), out
    assert out.rstrip().endswith("landed and disarmed")
