"""MAVProxy 1.8.75 (pinned, from PyPI) flies a mission it loads from a QGC WPL 110 file, driven through its
stdin exactly as a user types at the `MAV>` prompt; a second GCS link (our GcsClient) watches the vehicle.

MAVProxy decodes our GENERIC + TRICOPTER heartbeat with pymavlink's ArduCopter mode table, so `mode AUTO`
sends DO_SET_MODE p2 = 3, which is PX4's POSCTL: the vehicle answers "mode: Position" (docs/flight_modes.md,
"MAVProxy"). The mission is started with the mode-free `long MISSION_START`.
"""
import math
import os
import re
import select
import subprocess
import sys
import time
from pathlib import Path

from gcs_tools.connection import GcsClient, mav
from gcs_tools.scenario import SitlProcesses, free_udp_port

EARTH_RADIUS_M = 6378137.0
NORTH_M = 8.0
HEIGHT_M = 5.0


def mission_file(path: Path, lat: float, lon: float) -> Path:
    """Takeoff to 5 m, a waypoint 8 m north, land at home; relative-altitude frame (3). No ArduPilot home
    row: our seq 0 is the first item flown, as on PX4 (a home row would be flown as a waypoint at ground level)."""
    north = lat + math.degrees(NORTH_M / EARTH_RADIUS_M)
    rows = [(mav.MAV_CMD_NAV_TAKEOFF, lat, lon, HEIGHT_M),
            (mav.MAV_CMD_NAV_WAYPOINT, north, lon, HEIGHT_M),
            (mav.MAV_CMD_NAV_LAND, lat, lon, 0.0)]
    lines = ["QGC WPL 110"]
    for seq, (command, x, y, z) in enumerate(rows):
        # seq current frame command p1 p2 p3 p4 x y z autocontinue
        lines.append(f"{seq}\t0\t{mav.MAV_FRAME_GLOBAL_RELATIVE_ALT}\t{command}\t0\t0\t0\t0\t{x:.7f}\t{y:.7f}\t{z:g}\t1")
    path.write_text("\n".join(lines) + "\n")
    return path


class MavProxy:
    """mavproxy.py as a child process: commands written to its stdin (interactive mode; --daemon and
    --non-interactive stop reading stdin), output read without blocking (its prompt has no newline)."""

    def __init__(self, master: str, workdir: Path):
        mavproxy = Path(sys.executable).parent / "mavproxy.py"
        self.proc = subprocess.Popen([sys.executable, str(mavproxy), "--master", master, "--state-basedir", str(workdir)],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     cwd=workdir, env=dict(os.environ, PYTHONUNBUFFERED="1"))
        self.fd = self.proc.stdout.fileno()
        os.set_blocking(self.fd, False)
        self.lines: list[str] = []
        self._partial = b""

    def send(self, command: str) -> None:
        self.lines.append(f">>> {command}")
        self.proc.stdin.write(command.encode() + b"\n")
        self.proc.stdin.flush()

    def read(self) -> None:
        try:
            chunk = os.read(self.fd, 65536)
        except BlockingIOError:
            return
        *complete, self._partial = (self._partial + chunk).split(b"\n")
        self.lines.extend(line.decode(errors="replace").rstrip() for line in complete)

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        for stream in (self.proc.stdin, self.proc.stdout):
            try:
                stream.close()
            except OSError:  # stdin: MAVProxy gone, the pipe broken
                pass


class Session:
    """Reads MAVProxy and the watching GCS in one select() loop, so neither socket backs up."""

    def __init__(self, mavproxy: MavProxy, watcher: GcsClient):
        self.mp, self.watcher = mavproxy, watcher
        self.reached: list[int] = []
        self.armed: bool | None = None
        self.custom_mode: int | None = None

    def poll(self, timeout_s: float) -> None:
        select.select([self.mp.fd, self.watcher.conn.port.fileno()], [], [], timeout_s)
        self.mp.read()
        for msg in self.watcher.pump(0.0):
            kind = msg.get_type()
            if kind == "MISSION_ITEM_REACHED":
                self.reached.append(msg.seq)
            elif kind == "HEARTBEAT" and msg.get_srcComponent() == self.watcher.target_component:
                self.armed = bool(msg.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
                self.custom_mode = msg.custom_mode

    def until(self, predicate, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while True:
            if predicate():
                return True
            if time.monotonic() >= deadline or self.mp.proc.poll() is not None:
                return predicate()
            self.poll(min(0.05, max(0.0, deadline - time.monotonic())))

    def said(self, pattern: str, start: int = 0):
        """The first MAVProxy output line from index `start` matching the regex (its prompt may prefix it)."""
        return next((line for line in self.mp.lines[start:] if re.search(pattern, line)), None)

    def command(self, line: str, answer: str, timeout_s: float = 10.0, tries: int = 1) -> str:
        """Type a command, wait for MAVProxy to print the answer (regex); the matching line. `tries` > 1 types an
        idempotent command again after timeout_s / tries without its answer, as a user would when an answer
        was lost (MAVProxy's socket overflows while it is flooded)."""
        mark = len(self.mp.lines)
        for _ in range(tries):
            self.mp.send(line)
            if self.until(lambda: self.said(answer, mark), timeout_s / tries):
                return self.said(answer, mark)
        raise AssertionError(f"no '{answer}' within {timeout_s:g} s after '{line}' ({tries}x)\n{self.transcript()}")

    def transcript(self, n: int = 60) -> str:
        return ("MAVProxy:\n" + "\n".join(self.mp.lines[-n:]) + "\nvehicle STATUSTEXT: "
                + " | ".join(self.watcher.statustexts[-20:]) + f"\nreached {self.reached}")


def _main_sub(custom_mode: int | None) -> tuple[int, int] | None:
    return None if custom_mode is None else ((custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF)


def test_mavproxy_loads_a_waypoint_file_and_flies_it(tmp_path):
    watch_port = free_udp_port()
    # A link's defaults stream ~480 messages per second of sim time: at the lockstep's 10-20x more than MAVProxy
    # parses, so on a loaded machine its socket overflows and STATUSTEXTs are lost (a CI run lost "mission
    # finished"). As a user would, the lockstep is held to a pace MAVProxy follows (SIM_SPEEDUP) ...
    with SitlProcesses(airframe="tri1", plant="free", controller="ftc_wls", estimator="mahony", log_dir=tmp_path,
                       extra_gcs=[f"udpout:127.0.0.1:{watch_port}"], params={"SIM_SPEEDUP": 4}) as sitl:
        watcher = GcsClient(f"udpin:127.0.0.1:{watch_port}")
        try:
            sitl.wait_ready(watcher)
            home = watcher.wait_type("HOME_POSITION", 15.0)  # streamed at 0.5 Hz once home is set
            assert home is not None, "no HOME_POSITION from the vehicle"
            home_lat, home_lon = home.latitude * 1e-7, home.longitude * 1e-7
            mission_file(tmp_path / "mission.txt", home_lat, home_lon)

            mp = MavProxy(sitl.gcs_endpoint, tmp_path)
            try:
                s = Session(mp, watcher)
                assert s.until(lambda: s.said(r"Received \d+ parameters"), 30.0), s.transcript()
                # ... and MAVProxy asks for the 50 Hz streams at 10 Hz on its own link (again when an answer was
                # lost).
                for msg_id in (mav.MAVLINK_MSG_ID_ATTITUDE, mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
                               mav.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, mav.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT,
                               mav.MAVLINK_MSG_ID_DEBUG_VECT):
                    s.command(f"long SET_MESSAGE_INTERVAL {msg_id} 100000",
                              r"COMMAND_ACK: SET_MESSAGE_INTERVAL: ACCEPTED", timeout_s=20.0, tries=4)

                # upload: MAVProxy's own words, then read back
                s.command("wp load mission.txt", r"Sent all 3 waypoints")
                assert s.said(r"Loaded 3 waypoints from mission\.txt"), s.transcript()
                assert s.until(lambda: s.said(r"MISSION_ACK: TYPE_MISSION: ACCEPTED"), 5.0), s.transcript()
                mark = len(mp.lines)
                s.command("wp list", r"Saved 3 waypoints to")
                listed = [line for line in mp.lines[mark:] if re.match(r"^(\S+> )?(22|16|21) 3 ", line)]
                assert [line.split()[-11] for line in listed] == ["22", "16", "21"], s.transcript()

                # the ArduCopter-table trap: 'mode AUTO' is PX4 main mode 3 here, and the vehicle says so
                s.command("mode AUTO", r"COMMAND_ACK: DO_SET_MODE: ACCEPTED")
                assert s.until(lambda: s.said(r"AP: mode: Position"), 5.0), s.transcript()
                assert s.until(lambda: _main_sub(s.custom_mode) == (3, 0), 5.0), s.custom_mode

                armed_at = len(mp.lines)
                s.command("arm throttle", r"AP: armed")
                assert s.until(lambda: s.armed is True, 5.0), s.transcript()
                s.command("long MISSION_START", r"COMMAND_ACK: MISSION_START: ACCEPTED")
                assert s.until(lambda: s.said(r"AP: mode: Mission"), 5.0), s.transcript()
                assert s.until(lambda: _main_sub(s.custom_mode) == (4, 4), 5.0), s.custom_mode

                # the flight: every item reached, in order, then landed and disarmed by the vehicle itself
                assert s.until(lambda: 2 in s.reached and s.armed is False, 90.0), s.transcript()
                assert s.reached == [0, 1, 2], s.transcript()
                assert s.until(lambda: s.said(r"AP: mission finished", armed_at) and s.said(r"\bDISARMED$", armed_at),
                               5.0), s.transcript()
                # MAVProxy announces each new MISSION_CURRENT
                assert s.said(r"(^|> )waypoint 1$", armed_at) and s.said(r"(^|> )waypoint 2$", armed_at), s.transcript()
                assert s.until(lambda: watcher.latest.get("EXTENDED_SYS_STATE") is not None and
                               watcher.latest["EXTENDED_SYS_STATE"].landed_state == mav.MAV_LANDED_STATE_ON_GROUND,
                               5.0), s.transcript()
                position = watcher.latest["GLOBAL_POSITION_INT"]
                north_m = math.radians(position.lat * 1e-7 - home_lat) * EARTH_RADIUS_M
                east_m = math.radians(position.lon * 1e-7 - home_lon) * EARTH_RADIUS_M * math.cos(math.radians(home_lat))
                assert math.hypot(north_m, east_m) < 1.5, (north_m, east_m)
                assert abs(position.relative_alt) < 500, position.relative_alt  # mm above home
                assert mp.proc.poll() is None, "MAVProxy exited during the flight\n" + s.transcript()
            finally:
                mp.close()
        finally:
            watcher.close()
