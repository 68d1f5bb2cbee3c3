"""Where a lockstep step's time goes between the two processes: each daemon timestamps its sim link.

`bench_sitl.py` says how fast the lockstep runs; this says why. tri-sim and tri-autopilot run as usual, each
under a wrapper (`_trace_daemon.py`) that records `perf_counter_ns` (one clock for both processes) when the sim
link's datagram arrives and when it sends one, and when the autopilot's compiled answer has done all of its
step. Per step that gives four segments that add up to the period: the sim's datagram to the autopilot (the
`sendto`, the wake-up, the read), the autopilot's answer, the answer to the sim, the sim's own step; and, per
step, the autopilot's work after its answer (the outer loops, the streams, the datagram's other frames), which
must fit in the sim's segments or the sim waits for it; and each daemon's `sendto` of its datagram alone (what the
kernel's loopback delivery costs the sender, the wake-up of a waiting receiver included). Armed, FTC + Mahony,
attitude only, as `bench_sitl.py`.

    python benchmarks/trace_lockstep.py [--wall-s S] [--spin-us US ...] [--streams-hz HZ [--client parse|drain|mcap]]

`--streams-hz` streams what `tri-gcs log` records at that rate to a client that parses every message (`parse`, as
the `tri_sitl` fixture's), only empties its socket (`drain`) or logs them live to MCAP (`mcap`, as
`bench_sitl.py`'s logged runs): where the price of logging goes in a step.
"""
import argparse
import os
import sys
import tempfile
from pathlib import Path

import numpy as np
from _common import emit

import gcs_tools.scenario as scenario
from autopilot.daemon import DEFAULT_SPIN_US
from gcs_tools.connection import mav
from gcs_tools.log import TelemetryLogger

WALL_S = 4.0
WRAPPER = Path(__file__).resolve().parent / "_trace_daemon.py"
SIM_SENT, AP_RECEIVED, AP_SENT, SIM_RECEIVED, AP_DONE, SIM_SEND_RETURNED, AP_SEND_RETURNED = 1, 2, 3, 4, 5, 6, 7  # the
# stamps' kinds (_trace_daemon.py)


def trace(spin_us: float, folder: str, wall_s: float = WALL_S, streams_hz: float = 0.0,
          client_kind: str = "parse") -> tuple[float, np.ndarray, np.ndarray]:
    """(lockstep speed ×, the sim's stamps, the autopilot's stamps) of one armed run. The daemons start fresh
    under the wrapper (not forked: a fork would not run it)."""
    from bench_sitl import follow
    os.environ["TRI_TRACE_DIR"] = folder
    console = scenario._console_script
    scenario._console_script = lambda name: [sys.executable, str(WRAPPER), name]
    try:
        with scenario.SitlProcesses(airframe="paper", plant="ideal", controller="ftc", estimator="mahony",
                                    spin_us=spin_us, batched=True, client=True, fork=False) as sitl:
            client = sitl.gcs_client
            sitl.wait_ready(client)
            for msg_id in (mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, *scenario.LOG_STREAMS):
                client.set_message_rate(msg_id, 0)
            logger = None
            if streams_hz:
                scenario.prepare(client, streams_hz)
                if client_kind == "mcap":
                    logger = TelemetryLogger(f"{folder}/trace.mcap")
                    client.batch_listeners.append(logger.log_batch)
            else:
                client.set_message_rate(mav.MAVLINK_MSG_ID_ATTITUDE, 10)
            client.wait_type("ATTITUDE", 5)
            if not client.arm_when_ready(20).accepted:
                raise RuntimeError("trace_lockstep: arming refused")
            t0_sim = client.sim_time_s
            wall = follow(client, wall_s, drain=bool(streams_hz) and client_kind == "drain")
            speed = (client.sim_time_s - t0_sim) / wall
            if logger is not None:
                logger.close()
    finally:
        scenario._console_script = console
        del os.environ["TRI_TRACE_DIR"]
    return speed, np.load(f"{folder}/tri-sim.npy"), np.load(f"{folder}/tri-autopilot.npy")


def segments(sim: np.ndarray, ap: np.ndarray) -> dict[str, np.ndarray]:
    """µs per step of each segment, over the armed second half of the run (steps with every stamp only)."""
    events = np.concatenate([sim, ap])
    events = events[np.argsort(events[:, 0], kind="stable")]
    kinds = events[:, 1]
    out = {k: [] for k in ("sim_to_autopilot", "autopilot_answer", "answer_to_sim", "sim_step", "period",
                           "autopilot_after_answer", "sim_sendto", "autopilot_sendto")}
    starts = np.flatnonzero(kinds == SIM_SENT)
    done = events[kinds == AP_DONE, 0]  # the autopilot's step ends, which may fall in the next step's window
    for a, b in zip(starts[len(starts) // 2:-1], starts[len(starts) // 2 + 1:]):
        step = dict(zip(kinds[b:a:-1].tolist(), events[b:a:-1, 0].tolist()))  # reversed: the first of a kind wins
        if not all(k in step for k in (AP_RECEIVED, AP_SENT, SIM_RECEIVED)):
            continue
        t = [events[a, 0], step[AP_RECEIVED], step[AP_SENT], step[SIM_RECEIVED], events[b, 0]]
        if not t[0] <= t[1] <= t[2] <= t[3] <= t[4]:
            continue
        for name, (i, j) in zip(("sim_to_autopilot", "autopilot_answer", "answer_to_sim", "sim_step", "period"),
                                ((0, 1), (1, 2), (2, 3), (3, 4), (0, 4))):
            out[name].append((t[j] - t[i]) / 1000.0)
        if SIM_SEND_RETURNED in step and AP_SEND_RETURNED in step:
            out["sim_sendto"].append((step[SIM_SEND_RETURNED] - t[0]) / 1000.0)
            out["autopilot_sendto"].append((step[AP_SEND_RETURNED] - t[2]) / 1000.0)
        end = np.searchsorted(done, t[2])
        if end < len(done):
            out["autopilot_after_answer"].append((done[end] - t[2]) / 1000.0)
    return {k: np.array(v) for k, v in out.items()}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--wall-s", type=float, default=WALL_S,
                        help="wall seconds each run is traced (default %(default)s)")
    parser.add_argument("--spin-us", type=float, nargs="+", default=[DEFAULT_SPIN_US, 0.0],
                        help="the daemons' --spin-us, one run each (default: theirs, then 0)")
    parser.add_argument("--streams-hz", type=float, default=0.0,
                        help="the log's streams at this rate (default: none)")
    parser.add_argument("--client", choices=("parse", "drain", "mcap"), default="parse",
                        help="what the client does with the streams (default %(default)s)")
    args = parser.parse_args(argv)
    for spin_us in args.spin_us:
        with tempfile.TemporaryDirectory() as folder:
            speed, sim, ap_stamps = trace(spin_us, folder, args.wall_s, args.streams_hz, args.client)
        tag = f"spin{spin_us:.0f}us" + (f"_streams{args.streams_hz:.0f}hz_{args.client}" if args.streams_hz else "")
        emit(f"trace_lockstep_speed_x_{tag}", speed, "x real time", note="traced: each stamp costs ~0.2 µs")
        for name, values in segments(sim, ap_stamps).items():
            emit(f"trace_{name}_us_{tag}", float(np.median(values)), "us",
                 p90=round(float(np.percentile(values, 90)), 1), mean=round(float(values.mean()), 1), steps=len(values))


if __name__ == "__main__":
    main()
