"""What one lockstep step costs each daemon, without the cross-process wake-ups: tri-sim's SimServer and
tri-autopilot's Autopilot in one process, over real loopback sockets, taking turns as the lockstep does (the
sim sends its sensor datagram, the autopilot answers, the sim steps its world on the answer).

`bench_sitl.py` measures the two processes as they run; this splits its per-step time between them, and
`link_bound_speed_x` is what the lockstep would reach if the ping-pong cost nothing. The GCS side streams
ATTITUDE at 10 Hz as `bench_sitl.py`'s does, then what `tri-gcs log` records at 100 Hz.
"""
import socket
import statistics
import time

from _common import emit

from autopilot.control import load_profile
from autopilot.loop import Autopilot
from autopilot.mavio import SIM_COMPONENT_ID, EndpointSpec, UdpLink, mav
from gcs_tools.scenario import LOG_STREAMS
from sim.cli import DEFAULT_NOISE
from sim.link import SimServer
from sim.world import World, WorldConfig

STEPS = 3000
REPEATS = 3


def build(controller: str, estimator: str, stream_hz: dict[int, float]):
    """The paper's airframe on the ideal plant, as `bench_sitl.py` runs it; a GCS socket the streams go to."""
    profile = load_profile("paper")
    world = World(profile.airframe, WorldConfig(plant="ideal", seed=0, noise=DEFAULT_NOISE))
    sim_link = UdpLink(EndpointSpec("udpin", "127.0.0.1", 0), 1, SIM_COMPONENT_ID)
    sim = SimServer(world, sim_link, log=lambda _text: None)
    gcs_link = UdpLink(EndpointSpec("udpin", "127.0.0.1", 0), 1, 1)
    ap = Autopilot(profile, UdpLink(EndpointSpec("udpout", "127.0.0.1", sim_link.local_address[1]), 1, 1,
                                    connected=True),
                   [gcs_link], controller=controller, estimator=estimator, log=lambda _text: None)
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", 0))
    gcs.setblocking(False)
    gcs.sendto(mav.MAVLink_heartbeat_message(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)
               .pack(mav.MAVLink(None, 255, 190)), gcs_link.local_address)
    g = ap.server.links[0]
    g.interval_s = {mid: 1.0 / hz for mid, hz in stream_hz.items()}
    g.streams_changed()
    ap._hello_sim(mav.MAV_STATE_STANDBY)
    sim._poll(0.0)
    return sim, ap, gcs


def step(sim: SimServer, ap: Autopilot) -> tuple[float, float]:
    """One lockstep step, as the daemons' loops take it: (autopilot s, sim s)."""
    t0 = time.perf_counter()
    t_usec = sim._send_step(ahead=True)  # as run_lockstep: the datagram out (the last answer's call sent it)
    t1 = time.perf_counter()
    ap._service_sockets(0.0)
    t2 = time.perf_counter()
    sim._await_step(t_usec)  # the answer is there: one datagram read, the world stepped, the next datagram sent
    return t2 - t1, time.perf_counter() - t2 + t1 - t0


def drain(gcs: socket.socket) -> None:
    try:
        while True:
            gcs.recv(65535)
    except BlockingIOError:
        pass


def measure(controller: str, estimator: str, stream_hz: dict[int, float]) -> tuple[float, float]:
    """Mean µs per step of the autopilot and of the sim, armed, the best of REPEATS runs of STEPS."""
    sim, ap, gcs = build(controller, estimator, stream_hz)
    for _ in range(600):  # the attitude filter settles, then the commander lets it arm
        step(sim, ap)
        drain(gcs)
    result = ap.stack.commander.arm()
    if not ap.armed:
        raise RuntimeError(f"bench_link: arming refused: {result}")
    best = (float("inf"), float("inf"))
    for _ in range(REPEATS):
        ap_s, sim_s = [], []
        for i in range(STEPS):
            a, s = step(sim, ap)
            ap_s.append(a)
            sim_s.append(s)
            if i % 20 == 0:
                drain(gcs)
        best = min(best, (statistics.fmean(ap_s) * 1e6, statistics.fmean(sim_s) * 1e6))
    for link in (sim.link, ap.sim, *(g.link for g in ap.server.links)):
        link.close()
    gcs.close()
    return best


def main() -> None:
    quiet = {mav.MAVLINK_MSG_ID_ATTITUDE: 10.0}
    for controller, estimator in (("ftc", "mahony"), ("ftc", "truth")):
        ap_us, sim_us = measure(controller, estimator, quiet)
        tag = f"{controller}_{estimator}"
        emit(f"link_autopilot_step_us_{tag}", ap_us, "us", steps=STEPS,
             note="decode HIL_SENSOR + truth, flight stack, answer, streams; sockets included, no wake-up")
        emit(f"link_sim_step_us_{tag}", sim_us, "us", steps=STEPS, note="sensor datagram, read the answer, step")
        emit(f"link_bound_speed_x_{tag}", 2000.0 / (ap_us + sim_us), "x real time",
             note="the lockstep's speed if the ping-pong between the processes cost nothing")
    logged = {**quiet, **{mid: 100.0 for mid in LOG_STREAMS}}
    ap_us, _ = measure("ftc", "truth", logged)
    emit("link_autopilot_step_us_ftc_truth_streams_100hz", ap_us, "us", steps=STEPS,
         note="the same with tri-gcs log's streams at 100 Hz of sim time: what streaming costs the autopilot")


if __name__ == "__main__":
    main()
