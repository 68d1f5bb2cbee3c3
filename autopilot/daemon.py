"""What the two daemons (`tri-sim`, `tri-autopilot`) share on the command line: flags, log, signals."""
from __future__ import annotations

import argparse
import signal
import sys
from typing import Callable


def add_daemon_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--spin-us", type=float, default=0.0, metavar="US",
                   help="lockstep: busy-poll this many µs for the peer's packet before blocking (faster when "
                        "the machine has a core to spare for each process; default 0)")
    p.add_argument("--quiet", action="store_true", help="no log lines on stderr")


def stderr_log(prog: str, quiet: bool) -> Callable[[str], None]:
    if quiet:
        return lambda _text: None
    return lambda text: print(f"{prog}: {text}", file=sys.stderr, flush=True)


def stop_on_signals(stop: Callable[[], None]) -> None:
    """SIGINT and SIGTERM end the main loop cleanly (exit 0 within a loop iteration)."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop())
