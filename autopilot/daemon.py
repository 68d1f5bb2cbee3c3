"""What the two daemons (`tri-sim`, `tri-autopilot`) share on the command line: flags, log, signals."""
from __future__ import annotations

import argparse
import signal
import sys
from typing import Callable


DEFAULT_SPIN_US = 200.0  # measured best on 2 cores, with and without a logger (benchmarks/bench_sitl.py)


def add_daemon_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--spin-us", type=float, default=DEFAULT_SPIN_US, metavar="US",
                   help="lockstep: busy-poll this many µs for the peer's packet before blocking; the peer "
                        f"usually answers within ~150 µs, and a wake-up costs as much (default {DEFAULT_SPIN_US:g}; "
                        "0 = always block)")
    p.add_argument("--quiet", action="store_true", help="no log lines on stderr")


def parse_assignment(text: str) -> tuple[str, float]:
    """`--param NAME=VALUE`: a clear error for a missing '=' or a value that is not a number."""
    name, sep, value = text.partition("=")
    if not sep or not name.strip():
        raise ValueError(f"--param '{text}': expected NAME=VALUE")
    try:
        return name.strip(), float(value)
    except ValueError:
        raise ValueError(f"--param {name.strip()}: '{value}' is not a number") from None


def check_spin(spin_us: float) -> None:
    if not (spin_us >= 0.0 and spin_us < 1e6):
        raise ValueError(f"--spin-us must be within 0..1e6 µs, got {spin_us:g}")


def stderr_log(prog: str, quiet: bool) -> Callable[[str], None]:
    if quiet:
        return lambda _text: None
    return lambda text: print(f"{prog}: {text}", file=sys.stderr, flush=True)


def stop_on_signals(stop: Callable[[], None]) -> None:
    """SIGINT and SIGTERM end the main loop cleanly (exit 0 within a loop iteration)."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop())
