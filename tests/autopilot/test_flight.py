"""Free flight over real UDP between real processes: refusals that keep what is stored, and the failsafes
(GCS link loss, low battery, GPS loss), each ending on the ground and disarmed. Waits are in sim time."""
import math

import pytest

from gcs_tools.connection import GcsClient, mav
from gcs_tools.scenario import SitlProcesses

ARMED = mav.MAV_MODE_FLAG_SAFETY_ARMED


@pytest.fixture
def flight(tmp_path):
    """A free-flying tri1 in lockstep; yields (client, processes)."""
    handles = []

    def start(params=None, scenario=None):
        sitl = SitlProcesses(airframe="tri1", plant="free", controller="ftc_wls", estimator="mahony", log_dir=tmp_path,
                             params=dict(params or {}), scenario_path=scenario).start()
        client = GcsClient(sitl.gcs_endpoint)
        handles.append((client, sitl))
        sitl.wait_ready(client)
        assert client.wait_armable(10.0), client.statustexts[-5:]
        return client, sitl

    yield start
    for client, sitl in handles:
        client.close()
        sitl.stop()


def _run_until(client, predicate, sim_s, what, each=None):
    """Pump telemetry until predicate() holds, at most sim_s seconds of sim time (`each`: call every pump)."""
    end = client.sim_time_s + sim_s
    while client.sim_time_s < end:
        client.pump(0.05)
        if each:
            each()
        if predicate():
            return client.sim_time_s
    raise AssertionError(f"{what} not seen within {sim_s:g} s of sim time; last texts {client.statustexts[-8:]}")


def _armed(client) -> bool:
    hb = client.latest.get("HEARTBEAT")
    return bool(hb and hb.base_mode & ARMED)


def _relative_alt_m(client) -> float:
    pos = client.latest.get("GLOBAL_POSITION_INT")
    return pos.relative_alt / 1000.0 if pos else 0.0


def _take_off(client, height_m=5.0, each=None):
    assert client.arm(True).accepted
    assert client.command(mav.MAV_CMD_NAV_TAKEOFF, (math.nan,) * 6 + (height_m,)).accepted
    _run_until(client, lambda: _relative_alt_m(client) > height_m - 0.5, 30, f"climb to {height_m} m", each)


def _landed_and_disarmed(client, sim_s=90):
    _run_until(client, lambda: not _armed(client), sim_s, "landed and disarmed")
    assert _relative_alt_m(client) < 0.5


def test_refusals_say_why_and_keep_the_stored_mission(flight):
    client, _ = flight()
    refused = client.command(mav.MAV_CMD_DO_SET_MODE, (1, 4, 4))  # Mission with no mission stored
    assert refused == mav.MAV_RESULT_DENIED and "mission" in refused.reason.lower(), refused.describe()
    auto = client.command(mav.MAV_CMD_DO_SET_MODE, (1, 3, 0))  # what pymavlink's set_mode('AUTO') sends
    assert auto.accepted and "mode: Position" in auto.reason, auto.describe()
    home = client.wait_type("HOME_POSITION", 5) or client.latest.get("HOME_POSITION")
    good = [(mav.MAV_CMD_NAV_WAYPOINT, home.latitude, home.longitude, 5.0)]
    for items, expected in ((good, mav.MAV_MISSION_ACCEPTED),
                            ([(mav.MAV_CMD_NAV_WAYPOINT, home.latitude, home.longitude, math.nan)],
                             mav.MAV_MISSION_INVALID_PARAM7),
                            ([(31337, home.latitude, home.longitude, 5.0)], mav.MAV_MISSION_UNSUPPORTED)):
        client.mav.mission_count_send(1, 1, len(items), 0)
        for seq, (command, lat, lon, alt) in enumerate(items):
            assert client.wait_type("MISSION_REQUEST_INT", 3, lambda m, s=seq: m.seq == s) is not None
            client.mav.mission_item_int_send(1, 1, seq, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command, 0, 1, 0, 0, 0,
                                             math.nan, lat, lon, alt, 0)
        ack = client.wait_type("MISSION_ACK", 3)
        assert ack.type == expected, (ack.type, client.statustexts[-3:])
    client.mav.mission_request_list_send(1, 1, 0)
    assert client.wait_type("MISSION_COUNT", 3, lambda m: m.mission_type == 0).count == 1  # the good one is kept


def test_gcs_link_loss_returns_and_lands_at_home(flight):
    client, _ = flight({"NAV_DLL_ACT": 2, "COM_DL_LOSS_T": 3, "RTL_RETURN_ALT": 6, "RTL_DESCEND_ALT": 3})
    beat = lambda: client.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)  # noqa: E731
    _take_off(client, each=beat)  # heartbeats as a ground station sends them, then silence
    start = client.sim_time_s
    _run_until(client, lambda: any("GCS connection lost" in t for t in client.statustexts), 20, "link-loss failsafe")
    assert client.sim_time_s - start >= 2.0  # not before the timeout
    _run_until(client, lambda: any("mode: Return" in t for t in client.statustexts), 2, "mode: Return")
    _landed_and_disarmed(client)
    pos = client.latest["GLOBAL_POSITION_INT"]
    home = client.latest.get("HOME_POSITION") or client.wait_type("HOME_POSITION", 5)
    north = (pos.lat - home.latitude) * 1e-7 * math.pi / 180 * 6378137
    east = (pos.lon - home.longitude) * 1e-7 * math.pi / 180 * 6378137 * math.cos(math.radians(home.latitude * 1e-7))
    assert math.hypot(north, east) < 1.5


def test_low_battery_returns_to_launch(flight):
    client, _ = flight({"SIM_BAT_DRAIN": 40, "RTL_RETURN_ALT": 6, "RTL_DESCEND_ALT": 3})
    _take_off(client)
    _run_until(client, lambda: any("battery low" in t for t in client.statustexts), 60, "low-battery failsafe")
    _run_until(client, lambda: any("mode: Return" in t for t in client.statustexts), 2, "mode: Return")
    battery = client.wait_type("BATTERY_STATUS", 5)  # the next report, not the one before the failsafe
    assert 0 <= battery.battery_remaining < 15, battery.battery_remaining
    _landed_and_disarmed(client)


def test_gps_loss_lands(flight, tmp_path):
    scenario = tmp_path / "gps_loss.toml"
    scenario.write_text('name = "gps_loss"\nairframe = "tri1"\nplant = "free"\n'
                        '[[sim_faults]]\nkind = "gps_loss"\nstart_s = 40.0\n')
    client, _ = flight(scenario=scenario)  # the sim's clock runs on while the client connects and arms (at 25×
    # and more, a wall-clock second is half a minute of sim time): the fault comes late enough for the climb
    _take_off(client)
    assert client.sim_time_s < 40.0, "the climb must end before the GPS fault"
    _run_until(client, lambda: client.sim_time_s > 40.0, 40, "the GPS fault")
    _run_until(client, lambda: any("position lost" in t for t in client.statustexts), 30, "position-loss failsafe")
    _run_until(client, lambda: any("mode: Land" in t for t in client.statustexts), 2, "mode: Land")
    _landed_and_disarmed(client)


def _home(client):
    client.set_message_rate(mav.MAVLINK_MSG_ID_HOME_POSITION, 5.0)
    return client.wait_type("HOME_POSITION", 5)


def _metres_from(client, lat_e7, lon_e7) -> float:
    """Horizontal distance of the autopilot's position (GLOBAL_POSITION_INT) from a point, m."""
    pos = client.latest["GLOBAL_POSITION_INT"]
    north = (pos.lat - lat_e7) * 1e-7 * math.pi / 180 * 6378137
    east = (pos.lon - lon_e7) * 1e-7 * math.pi / 180 * 6378137 * math.cos(math.radians(lat_e7 * 1e-7))
    return math.hypot(north, east)


def test_set_home_moves_home_and_return_lands_there(flight):
    """DO_SET_HOME 4 m north of the start while disarmed: HOME_POSITION says so at once, the vehicle's
    position does not jump, and RTL lands at the new home, not where it took off. In flight it is refused."""
    client, _ = flight({"RTL_RETURN_ALT": 6, "RTL_DESCEND_ALT": 3})
    first = _home(client)
    lat_e7 = first.latitude + round(4.0 / 6378137 * 180 / math.pi * 1e7)
    before = client.wait_type("GLOBAL_POSITION_INT", 5)
    moved = client.command_int(mav.MAV_CMD_DO_SET_HOME, (0, 0, 0, 0), lat_e7, first.longitude, 0.0,
                               frame=mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
    assert moved.accepted, moved.describe()
    home = client.wait(lambda m: m.get_type() == "HOME_POSITION" and m.latitude == lat_e7, 2)
    assert home is not None and home.longitude == first.longitude and abs(home.altitude - first.altitude) < 2
    after = client.wait_type("GLOBAL_POSITION_INT", 5)
    assert abs(after.lat - before.lat) < 50 and after.relative_alt < 700  # < 0.6 m: the frame moved, not the vehicle
    _take_off(client)
    refused = client.command_int(mav.MAV_CMD_DO_SET_HOME, (1, 0, 0, 0), 0, 0, 0.0)
    assert refused == mav.MAV_RESULT_DENIED and "disarm first" in refused.describe()
    assert client.command(mav.MAV_CMD_NAV_RETURN_TO_LAUNCH).accepted
    _landed_and_disarmed(client)
    assert _metres_from(client, lat_e7, first.longitude) < 1.0
    assert _metres_from(client, first.latitude, first.longitude) > 3.0


def test_fence_breach_returns_and_lands_at_home(flight):
    """Fly 8 m north, then upload a 4 m inclusion circle about home: the vehicle is outside, GF_ACTION
    (RTL) brings it back, and it lands at home."""
    from autopilot.flight.mission import MissionItem
    from gcs_tools.flight import upload_mission

    client, _ = flight({"GF_ACTION": 2, "RTL_RETURN_ALT": 6, "RTL_DESCEND_ALT": 3})
    home = _home(client)
    _take_off(client)
    north_e7 = home.latitude + round(8.0 / 6378137 * 180 / math.pi * 1e7)
    assert client.command_int(mav.MAV_CMD_DO_REPOSITION, (-1, 0, 0, math.nan), north_e7, home.longitude, 5.0,
                              frame=mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT).accepted
    _run_until(client, lambda: _metres_from(client, home.latitude, home.longitude) > 7.0, 30, "8 m north")
    fence = [MissionItem(0, mav.MAV_FRAME_GLOBAL, mav.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, param1=4.0,
                         x=home.latitude, y=home.longitude)]
    upload_mission(client, fence, mission_type=mav.MAV_MISSION_TYPE_FENCE)
    _run_until(client, lambda: any("geofence breached" in t for t in client.statustexts), 5, "fence-breach failsafe")
    _run_until(client, lambda: any("mode: Return" in t for t in client.statustexts), 2, "mode: Return")
    _landed_and_disarmed(client)
    assert _metres_from(client, home.latitude, home.longitude) < 1.5
