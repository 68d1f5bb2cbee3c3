"""tri-sim or tri-autopilot with its sim link timestamped, for `trace_lockstep.py`: `_trace_daemon.py NAME ARGS`.

Records `perf_counter_ns` when the sim link sends a datagram and when one arrives (as `UdpLink.recv_first` reads
it), and when the autopilot's compiled answer has done its whole step; writes them to $TRI_TRACE_DIR/NAME.npy
when the daemon exits. Nothing else changes.
"""
import atexit
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from autopilot import mavio  # noqa: E402

SIM_SENT, AP_RECEIVED, AP_SENT, SIM_RECEIVED, AP_DONE, SIM_SEND_RETURNED, AP_SEND_RETURNED = 1, 2, 3, 4, 5, 6, 7  # as
# trace_lockstep.py reads them
NAME = sys.argv.pop(1)
IS_SIM = NAME == "tri-sim"
STAMPS = np.zeros((1 << 20, 2), dtype=np.int64)
_count = 0
_clock = time.perf_counter_ns


def _stamp(kind: int) -> None:
    global _count
    if _count < len(STAMPS):
        STAMPS[_count] = (_clock(), kind)
        _count += 1


def _is_sim_link(link) -> bool:
    """The sim's only link; the autopilot's link to the sim (its udpout to --sim)."""
    return IS_SIM or (link.spec.mode == "udpout" and link.spec.port == SIM_PORT)


_send_bytes, _recv_first = mavio.UdpLink.send_bytes, mavio.UdpLink.recv_first


def send_bytes(self, data):
    if not _is_sim_link(self):
        return _send_bytes(self, data)
    _stamp(SIM_SENT if IS_SIM else AP_SENT)
    _send_bytes(self, data)
    _stamp(SIM_SEND_RETURNED if IS_SIM else AP_SEND_RETURNED)


def recv_first(self, buffer, take, hot=None, block=False):
    if not _is_sim_link(self):
        return _recv_first(self, buffer, take, hot, block)

    def stamped(size, addr):
        _stamp(SIM_RECEIVED if IS_SIM else AP_RECEIVED)
        return take(size, addr)

    return _recv_first(self, buffer, stamped, hot, block)


mavio.UdpLink.send_bytes, mavio.UdpLink.recv_first = send_bytes, recv_first
atexit.register(lambda: np.save(Path(os.environ["TRI_TRACE_DIR"]) / f"{NAME}.npy", STAMPS[:_count]))

if IS_SIM:
    SIM_PORT = None
    from sim.cli import main
else:
    SIM_PORT = int(sys.argv[sys.argv.index("--sim") + 1].rsplit(":", 1)[1])
    from autopilot import loop
    from autopilot.cli import main

    _answer = loop.Autopilot._answer_compiled

    def answer_compiled(self, size, addr):
        done = _answer(self, size, addr)
        _stamp(AP_DONE)
        return done

    loop.Autopilot._answer_compiled = answer_compiled

sys.exit(main())
