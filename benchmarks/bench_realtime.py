"""The real-time 500 Hz loop: period p50/p99/max and missed 2 ms deadlines, idle and with a core busy.

tri-sim --realtime and tri-autopilot --realtime run for DURATION_S; the autopilot writes its loop
statistics (--stats-json) on exit.
"""
import json
import multiprocessing
import os
import sys
import tempfile
import time

from _common import emit

from gcs_tools.scenario import _console_script, free_udp_port

DURATION_S = float(os.environ.get("BENCH_REALTIME_S", "60"))


def _burn(stop_at: float) -> None:
    x = 0
    while time.monotonic() < stop_at:
        x += 1


def run(load: bool) -> dict:
    import subprocess

    sim_port, gcs_port = free_udp_port(), free_udp_port()
    with tempfile.TemporaryDirectory() as tmp:
        stats = os.path.join(tmp, "stats.json")
        sim = subprocess.Popen([*_console_script("tri-sim"), "--realtime", "--bind", f"127.0.0.1:{sim_port}",
                                "--quiet"])
        ap = subprocess.Popen([*_console_script("tri-autopilot"), "--realtime", "--sim", f"127.0.0.1:{sim_port}",
                               "--gcs", f"udpout:127.0.0.1:{gcs_port}", "--quiet", "--stats-json", stats])
        burner = None
        if load:
            burner = multiprocessing.Process(target=_burn, args=(time.monotonic() + DURATION_S + 5,))
            burner.start()
        time.sleep(DURATION_S + 2.5)  # + the autopilot's 2 s wait for the sim's parameter list
        ap.terminate()
        ap.wait()
        sim.terminate()
        sim.wait()
        if burner:
            burner.terminate()
            burner.join()
        with open(stats) as fh:
            return json.load(fh)


def main() -> None:
    for load in (False, True):
        s = run(load)
        tag = "busy_core" if load else "idle"
        emit(f"realtime_period_us_p50_{tag}", s["period_us_p50"], "us", ticks=s["ticks"])
        emit(f"realtime_period_us_p99_{tag}", s["period_us_p99"], "us")
        emit(f"realtime_period_us_max_{tag}", s["period_us_max"], "us")
        emit(f"realtime_jitter_us_p99_{tag}", s["jitter_us_p99"], "us")
        emit(f"realtime_missed_deadlines_{tag}", s["missed_deadlines"], "count", duration_s=DURATION_S)


if __name__ == "__main__":
    sys.exit(main())
