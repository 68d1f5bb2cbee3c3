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


MAVSDK_FLIGHT = r"""import json, math, sys, time
from mavsdk import Mavsdk, Configuration, ComponentType
from mavsdk.plugins.action import Action
from mavsdk.plugins.telemetry import Telemetry
from mavsdk.plugins.mission import Mission, MissionItem, MissionPlan
def wait(pred, timeout):
    end = time.time() + timeout
    while time.time() < end:
        if pred(): return True
        time.sleep(0.05)
    return False
out = {}
m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
m.add_any_connection(f"udpin://127.0.0.1:{sys.argv[1]}")
system = m.first_autopilot(15.0)
tel, action, mission = Telemetry(system), Action(system), Mission(system)
out["health_ok_before_arming"] = wait(lambda: tel.health_all_ok(), 20)
h = tel.health()
out["health"] = {k: getattr(h, k) for k in ("is_gyrometer_calibration_ok", "is_accelerometer_calibration_ok", "is_magnetometer_calibration_ok", "is_local_position_ok", "is_global_position_ok", "is_home_position_ok", "is_armable")}
home = tel.home(); out["home"] = [home.latitude_deg, home.longitude_deg, home.absolute_altitude_m]
out["mode_before"] = tel.flight_mode().name
action.set_takeoff_altitude(5.0)
out["arm"] = action.arm().name
out["takeoff"] = action.takeoff().name
out["in_air"] = wait(lambda: tel.in_air(), 20)
out["reached_5m"] = wait(lambda: tel.position().relative_altitude_m > 4.5, 30)
out["mode_takeoff"] = tel.flight_mode().name
lat = home.latitude_deg + math.degrees(10.0 / 6378137.0)
out["goto"] = action.goto_location(lat, home.longitude_deg, home.absolute_altitude_m + 5.0, float("nan")).name
out["goto_arrived"] = wait(lambda: abs(tel.position().latitude_deg - lat) * 111320 < 1.0, 40)
out["rtl"] = action.return_to_launch().name
out["mode_rtl"] = tel.flight_mode().name
out["landed_after_rtl"] = wait(lambda: tel.landed_state().name == "ON_GROUND" and not tel.armed(), 90)
p = tel.position(); out["rtl_land_error_m"] = math.hypot((p.latitude_deg - home.latitude_deg) * 111320, (p.longitude_deg - home.longitude_deg) * 111320 * math.cos(math.radians(home.latitude_deg)))
items = [MissionItem(latitude_deg=home.latitude_deg + math.degrees(d / 6378137.0), longitude_deg=home.longitude_deg, relative_altitude_m=5.0, speed_m_s=3.0, is_fly_through=False, acceptance_radius_m=1.0) for d in (8.0, 0.0)]
items[-1].vehicle_action = MissionItem.VehicleAction.LAND
out["upload"] = mission.upload_mission(MissionPlan(items)).name
out["arm2"] = action.arm().name
out["start"] = mission.start_mission().name
out["mode_mission"] = wait(lambda: tel.flight_mode().name == "MISSION", 5)
out["finished"] = wait(lambda: mission.is_mission_finished(), 120)
prog = mission.mission_progress(); out["progress"] = [prog.current, prog.total]
out["landed_after_mission"] = wait(lambda: not tel.armed(), 60)
out["download_count"] = len(mission.download_mission().mission_items)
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
    assert not [line for line in lines if "fence breach" in line.lower()], "\n".join(lines[-30:])


def test_mavsdk_flies_takeoff_goto_rtl_and_a_mission(tmp_path):
    """MAVSDK 4.1 unmodified: health all OK before arming, Action (arm, takeoff, goto_location, return to
    launch), Telemetry (position, in_air, landed_state, flight_mode), Mission (upload, start, progress to
    the end, download) — on the free plant in lockstep."""
    from gcs_tools.scenario import SitlProcesses

    with SitlProcesses(airframe="tri1", plant="free", controller="ftc_wls", estimator="mahony", log_dir=tmp_path,
                       params={"RTL_RETURN_ALT": 8}) as sitl:
        done = subprocess.run([sys.executable, "-c", MAVSDK_FLIGHT, str(sitl.gcs_port)], capture_output=True,
                              text=True, timeout=600)
    lines = [line for line in done.stdout.splitlines() if line.startswith("RESULT ")]
    assert lines, done.stdout[-3000:] + done.stderr[-3000:]
    r = json.loads(lines[0][7:])
    assert r["health_ok_before_arming"] and all(r["health"].values()), r["health"]
    assert (r["arm"], r["takeoff"], r["goto"], r["rtl"], r["upload"], r["start"]) == ("SUCCESS",) * 6, r
    assert r["mode_before"] == "STABILIZED" and r["mode_takeoff"] == "HOLD" and r["mode_rtl"] == "RETURN_TO_LAUNCH"
    assert r["in_air"] and r["reached_5m"] and r["goto_arrived"] and r["landed_after_rtl"]
    assert r["rtl_land_error_m"] < 1.5, r["rtl_land_error_m"]
    assert r["mode_mission"] and r["finished"] and r["progress"][0] == r["progress"][1] == 2
    assert r["landed_after_mission"] and r["download_count"] == 2
