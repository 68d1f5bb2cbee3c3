"""Lockstep SITL speed: tri-sim and tri-autopilot as two processes over UDP, simulated s per wall s.

The GCS side is a pymavlink client that arms the vehicle (so that the controller runs every step), asks
for ATTITUDE at 10 Hz of sim time only (so that it costs little) and reads the sim clock from it; further
runs stream what `tri-gcs log` records at 100 and 500 Hz, to show the price of logging (printed as a fraction of
the unlogged speed): logged live to MCAP, and at the default spin as the `tri_sitl` fixture logs (`deferred`: the
.tlog while it runs, the MCAP written from it afterwards, its time counted in the speed); and once at 100 Hz to a
client that only empties its socket: the autopilot's part of it. Each with the default `--spin-us`, with 0 (always
block) and with 1000.
"""
import collections
import math
import os
import select
import socket
import time

from _common import emit

from autopilot.daemon import DEFAULT_SPIN_US
from gcs_tools.connection import mav
from gcs_tools.log import TelemetryLogger, TlogRecorder, mcap_from_tlog
from gcs_tools.scenario import LOG_STREAMS, SitlProcesses, prepare

WALL_S = 10.0
TICK_S = 1.0 / os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 0.01


def cpu_s(pid: int) -> float:
    """User + system CPU time of a process so far (Linux /proc/PID/stat), s; NaN where there is none."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) * TICK_S
    except (OSError, IndexError, ValueError):
        return math.nan


def cpu_us_per_step(sitl: SitlProcesses, before: tuple, sim_s: float) -> dict[str, float]:
    """Each process's CPU µs per 2 ms step since `before` (`cpu_marks`' tuple): where a step's time goes, the
    system calls and wake-ups included (and a spinning wait; on a VM, time other guests took from it too)."""
    steps = max(1.0, sim_s / 0.002)
    now = cpu_marks(sitl)
    return {name: (b - a) / steps * 1e6 for name, a, b in zip(("sim", "autopilot", "client"), before, now)}


def cpu_marks(sitl: SitlProcesses) -> tuple:
    return (*(cpu_s(p.pid) for p in sitl.procs), time.process_time())


def measure(controller: str, estimator: str, log_hz: float, tmp: str, spin_us: float = 0.0,
            cpu: dict | None = None, log: str = "live", parts: dict | None = None) -> float:
    """Lockstep speed ×; `cpu`, when given, gets each process's CPU µs a step (`cpu_us_per_step`). `log` (with a
    `log_hz`): "live" to MCAP; "deferred" to a .tlog, then its MCAP written after the run and counted in the speed
    (`parts`, when given, gets the run's own speed and the MCAP's wall seconds); "drain" to a client that only empties
    its socket (what the autopilot's streaming costs alone)."""
    drain = log == "drain"
    with SitlProcesses(airframe="paper", plant="ideal", controller=controller, estimator=estimator,
                       spin_us=spin_us, batched=True, client=True) as sitl:
        client = sitl.gcs_client
        sitl.wait_ready(client)  # a daemon that exits first is reported with its reason
        for msg_id in (mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, *LOG_STREAMS):
            client.set_message_rate(msg_id, 0)
        logger = None
        if log_hz:
            prepare(client, log_hz)
            if not drain:
                logger = (TlogRecorder(f"{tmp}/bench.tlog") if log == "deferred" else
                          TelemetryLogger(f"{tmp}/bench.mcap"))
                client.batch_listeners.append(logger.log_batch)
        else:
            client.set_message_rate(mav.MAVLINK_MSG_ID_ATTITUDE, 10)
        client.wait_type("ATTITUDE", 5)
        armed = client.arm_when_ready(20)  # armed, the controller runs every step (disarmed it would not)
        if not armed.accepted:
            raise RuntimeError(f"bench_sitl: arming refused: {armed.describe()}")
        t0_sim, marks = client.sim_time_s, cpu_marks(sitl)
        wall_s = follow(client, WALL_S, drain)
        sim_s = client.sim_time_s - t0_sim
        if cpu is not None:
            cpu.update(cpu_us_per_step(sitl, marks, sim_s))
        if logger is not None:
            logger.close()
    if log != "deferred":
        return sim_s / wall_s
    t_mcap = time.monotonic()  # the pair stopped, as the fixture's teardown writes it
    mcap_from_tlog(f"{tmp}/bench.tlog", f"{tmp}/bench.mcap")
    mcap_s = time.monotonic() - t_mcap
    if parts is not None:
        parts.update(run_speed_x=round(sim_s / wall_s, 2), mcap_s=round(mcap_s, 3))
    return sim_s / (wall_s + mcap_s)


def follow(client, wall_s: float, drain: bool = False) -> float:
    """The client pumped for `wall_s` (or, `drain`, its socket only emptied, its sim clock then read from the last
    datagrams); the wall seconds it took."""
    t0 = time.monotonic()
    recent = collections.deque(maxlen=16)  # drained: the last datagrams, some with the sim clock
    while time.monotonic() - t0 < wall_s:
        if drain:
            drained(client.conn.port, 0.05, recent)
        else:
            client.pump(0.05)
    taken = time.monotonic() - t0
    for datagram in recent:  # drained: the sim clock of the last (a heartbeat's datagram has none)
        client._take(client._messages(datagram), [])
    return taken


def drained(sock, timeout_s: float, recent: collections.deque) -> None:
    """Empty the socket (waiting up to timeout_s for the first datagram) into `recent`."""
    if select.select([sock], [], [], timeout_s)[0]:
        try:
            while True:
                recent.append(sock.recv(65535, socket.MSG_DONTWAIT))
        except BlockingIOError:
            pass


def measure_flight(spin_us: float = DEFAULT_SPIN_US) -> float:
    """tri1 on the free plant with every loop running (estimators, commander, trajectory, position,
    attitude), hovering at 5 m in Hold after a takeoff: the cost of flight against attitude-only."""
    import math

    with SitlProcesses(airframe="tri1", plant="free", controller="ftc_wls", estimator="mahony",
                       spin_us=spin_us, batched=True, client=True) as sitl:
        client = sitl.gcs_client
        sitl.wait_ready(client)
        for msg_id in (mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, *LOG_STREAMS):
            client.set_message_rate(msg_id, 0)
        client.set_message_rate(mav.MAVLINK_MSG_ID_ATTITUDE, 10)
        client.wait_armable(20)
        client.arm(True)
        client.command(mav.MAV_CMD_NAV_TAKEOFF, (math.nan,) * 6 + (5.0,))
        client.wait_sim_time(client.sim_time_s + 10.0, 60)
        t0_sim = client.sim_time_s
        wall_s = follow(client, WALL_S)
        return (client.sim_time_s - t0_sim) / wall_s


def tri_sitl_60s() -> tuple[float, float]:
    """What a test with the `tri_sitl` fixture costs: (start-up until the first heartbeat and the log's
    streams are set, s; start, arm and 60 s of sim time with the fixture's 100 Hz streams recorded, wall s)."""
    import tempfile
    from pathlib import Path

    from gcs_tools.testing import Sitl

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.monotonic()
        sitl = Sitl(Path(tmp)).start()
        started = time.monotonic() - t0
        try:
            sitl.arm()
            sitl.run_for(60.0)
        finally:
            sitl.stop()
        return started, time.monotonic() - t0


ECHO = r"""
import socket, sys
sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
sock.bind(("127.0.0.1", 0))
print(sock.getsockname()[1], flush=True)
reply = bytes(int(sys.argv[1]))
while True:
    data, addr = sock.recvfrom(65535)
    if not data:
        break
    sock.sendto(reply, addr)
"""


def udp_ceiling_x(wall_s: float = 3.0, sensor_bytes: int = 220, actuator_bytes: int = 85) -> float:
    """The lockstep ceiling on this machine: a bare Python UDP ping-pong between two processes with
    datagrams the size of a step's (HIL_SENSOR + HIL_STATE_QUATERNION out, HIL_ACTUATOR_CONTROLS back),
    as simulated seconds per wall second at 2 ms per round trip."""
    import socket
    import subprocess
    import sys

    echo = subprocess.Popen([sys.executable, "-c", ECHO, str(actuator_bytes)], stdout=subprocess.PIPE, text=True)
    try:
        port = int(echo.stdout.readline())
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        ping = bytes(sensor_bytes)
        trips, start = 0, time.monotonic()
        while time.monotonic() - start < wall_s:
            sock.sendto(ping, ("127.0.0.1", port))
            sock.recvfrom(65535)
            trips += 1
        sock.sendto(b"", ("127.0.0.1", port))
        return trips * 0.002 / (time.monotonic() - start)
    finally:
        echo.wait(timeout=5)


def emit_cpu(tag: str, cpu: dict) -> None:
    """The CPU a step took in each process of the run just measured, the sum and each (`cpu_us_per_step`)."""
    emit(f"sitl_cpu_us_per_step_{tag}", sum(cpu.values()), "us", **{k: round(v, 1) for k, v in cpu.items()})


def main() -> None:
    import tempfile

    ceilings = [udp_ceiling_x()]  # taken three times across the run, the best is the ceiling: the machine's
    start_s, sixty_s = tri_sitl_60s()  # load varies by a fifth from minute to minute (benchmarks/README.md)
    emit("tri_sitl_start_s", start_s, "s", note="a session's first test: the daemon forker's start (imports, "
         "kernels cached) and its tri-sim + tri-autopilot to the first heartbeat and the fixture's log streams set")
    emit("tri_sitl_60s_wall_s", sixty_s, "s", note="goal (issue 12): 3 s; a session's first test: start, arm and "
         "60 s of sim time with the tri_sitl fixture's 100 Hz streams recorded (.tlog)")
    start_s, sixty_s = tri_sitl_60s()
    emit("tri_sitl_start_s_warm", start_s, "s", note="every later test of the session: its pair forked at once")
    emit("tri_sitl_60s_wall_s_warm", sixty_s, "s", note="goal (issue 12): 3 s; the same test later in the session")
    flight = measure_flight()
    emit("sitl_lockstep_speed_x_free_flight_all_loops", flight, "x real time", wall_s=WALL_S,
         note="tri1, free plant, hovering in Hold: estimators + commander + trajectory + position + attitude")
    with tempfile.TemporaryDirectory() as tmp:
        attitude_only = measure("ftc", "mahony", 0.0, tmp)
    emit("sitl_free_flight_fraction_of_attitude_only", flight / attitude_only, "ratio",
         note="goal (issue 10): ≥ 0.75, i.e. flight within 25 % of the attitude-only lockstep speed")
    ceilings.append(udp_ceiling_x())
    default_spin = None
    with tempfile.TemporaryDirectory() as tmp:
        for spin_us in (DEFAULT_SPIN_US, 0.0, 1000.0):
            tag = "" if spin_us == DEFAULT_SPIN_US else f"_spin{spin_us:.0f}us"
            for controller, estimator in (("ftc", "mahony"), ("smc", "mahony"), ("ftc", "truth")):
                cpu = {}
                speed = measure(controller, estimator, 0.0, tmp, spin_us, cpu)
                emit(f"sitl_lockstep_speed_x_{controller}_{estimator}{tag}", speed, "x real time", wall_s=WALL_S)
                emit_cpu(f"{controller}_{estimator}{tag}", cpu)
                if (controller, estimator, spin_us) == ("ftc", "mahony", DEFAULT_SPIN_US):
                    default_spin = speed
                if (controller, estimator) == ("ftc", "truth"):
                    unlogged = speed
            for log_hz in (100.0, 500.0):
                cpu = {}
                logged = measure("ftc", "truth", log_hz, tmp, spin_us, cpu)
                emit(f"sitl_lockstep_speed_x_ftc_logging_{log_hz:.0f}hz{tag}", logged, "x real time", wall_s=WALL_S)
                emit_cpu(f"ftc_logging_{log_hz:.0f}hz{tag}", cpu)
                emit(f"sitl_logging_cost_{log_hz:.0f}hz{tag}", 1.0 - logged / unlogged, "fraction",
                     note=f"goal (issue 12): ≤ {0.2 if log_hz == 100.0 else 0.4:g} at the default spin; against "
                          "ftc + truth unlogged, the run before")
                if not tag:
                    cpu, parts = {}, {}
                    deferred = measure("ftc", "truth", log_hz, tmp, spin_us, cpu, log="deferred", parts=parts)
                    emit(f"sitl_lockstep_speed_x_ftc_logging_{log_hz:.0f}hz_deferred", deferred, "x real time",
                         wall_s=WALL_S, **parts, note="the .tlog while the pair runs (as the tri_sitl fixture), the "
                         "MCAP from it afterwards: sim s over the run's wall s plus the MCAP's")
                    emit_cpu(f"ftc_logging_{log_hz:.0f}hz_deferred", cpu)
                    emit(f"sitl_logging_cost_{log_hz:.0f}hz_deferred", 1.0 - deferred / unlogged, "fraction",
                         note="against the live logger's cost: the MCAP written after the run, its time counted")
                if log_hz == 100.0 and not tag:
                    cpu = {}
                    emit("sitl_lockstep_speed_x_ftc_streams_100hz_drained",
                         measure("ftc", "truth", log_hz, tmp, spin_us, cpu, log="drain"), "x real time", wall_s=WALL_S,
                         note="the log's streams to a client that only empties its socket: the autopilot's "
                              "streaming alone")
                    emit_cpu("ftc_streams_100hz_drained", cpu)
    ceilings.append(udp_ceiling_x())
    ceiling = max(ceilings)
    emit("udp_pingpong_ceiling_x", ceiling, "x real time", runs=[round(c, 1) for c in ceilings],
         note="bare Python UDP ping-pong between two processes, step-sized datagrams, 2 ms per round trip; the "
              "best of three runs (start, middle, end)")
    emit("lockstep_fraction_of_udp_ceiling", attitude_only / ceiling, "ratio",
         note="goal (issue 12): ≥ 0.5; attitude-only ftc + mahony, --spin-us 0, against the ping-pong of this run")
    emit("lockstep_fraction_of_udp_ceiling_free_flight", flight / ceiling, "ratio")
    emit("lockstep_fraction_of_udp_ceiling_default_spin", default_spin / ceiling, "ratio",
         note=f"the same at the daemons' default --spin-us {DEFAULT_SPIN_US:g}")


if __name__ == "__main__":
    main()
