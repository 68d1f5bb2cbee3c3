"""Warm daemon starts: one process that has imported tri-sim and tri-autopilot and loaded their kernels, and
forks each daemon `SitlProcesses` starts (issue 12).

A daemon started from scratch spends ~1 s importing NumPy, Numba and pymavlink and loading its compiled
kernels before it says a word, and a test suite or a scenario with several controllers pays that for every
pair it starts. The forker pays it once: each daemon is then a `fork` of it that runs the daemon's own
`main` with its own arguments — a separate process, with its own sockets, session and output file, as a
`subprocess.Popen` of the console script would be, only started in milliseconds.

    python -m gcs_tools.forker     (started by `Forker`, which talks to it over its stdin and stdout)

The protocol is one JSON object a line. In: {"daemon": "tri-sim", "args": [...], "log": path, "cwd": dir};
out: {"ready": true} once loaded, {"pid": N} for each start, and {"exit": N, "code": C} when a daemon ends
(C as `Popen.returncode`: negative for a signal). The forker ends when its stdin closes, its daemons with it
(PR_SET_PDEATHSIG), and it dies with the process that started it. `TRI_SITL_FORK=0` turns it off.
"""
from __future__ import annotations

import gc
import json
import os
import select
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import setproctitle

DAEMONS = {"tri-sim": "sim.cli", "tri-autopilot": "autopilot.cli"}  # console script -> the module of its main
READY_TIMEOUT_S = 120.0  # a first start after an edit compiles the kernels it loads
ENV_SWITCH = "TRI_SITL_FORK"


def _prctl(option: int, value) -> None:
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(option, value)
    except (OSError, AttributeError):
        pass


def die_with_parent(sig: int = signal.SIGTERM) -> None:
    """This process gets `sig` when its parent dies, even by SIGKILL (Linux prctl PR_SET_PDEATHSIG)."""
    _prctl(1, sig)


# --- the forker process --------------------------------------------------------------------------------
def _load() -> dict:
    """Import both daemons and load every kernel they call at start-up: what each fork then has already."""
    import importlib

    mains = {name: importlib.import_module(module).main for name, module in DAEMONS.items()}
    import autopilot.answer_kernels as answers
    import autopilot.control as control
    import autopilot.loop  # noqa: F401 (the autopilot's loop, imported by its main)
    import autopilot.stream_kernels  # noqa: F401
    import sim.hil_frames as frames
    import sim.link  # noqa: F401

    control.warm_up()
    answers.warm_up()
    frames.warm_up()
    return mains


def _child(main, daemon: str, args: list, log_path: str, cwd: str) -> None:
    """In the fork: a fresh session, the output to `log_path`, then the daemon's main; never returns."""
    code = 1
    try:
        os.setsid()
        die_with_parent()
        setproctitle.setproctitle(" ".join([daemon, *args]))  # `ps aux`, `pgrep -f` show its command line, not the
        _prctl(15, daemon.encode())  # forker's; PR_SET_NAME after it: `ps -o comm`, top and pgrep show the daemon
        for sig in (signal.SIGCHLD, signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, signal.SIG_DFL)
        out = os.open(log_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        null = os.open(os.devnull, os.O_RDONLY)
        os.dup2(null, 0)  # the forker's pipes are its stdin and stdout: replaced here
        os.dup2(out, 1)
        os.dup2(out, 2)
        os.close(out)
        os.close(null)
        os.chdir(cwd)
        import random

        import numpy as np

        random.seed()  # as a fresh process would draw them
        np.random.seed()
        sys.argv = [daemon, *args]
        code = main(args) or 0
    except SystemExit as stop:  # as the interpreter exits: None is 0, a number itself, anything else printed and 1
        if stop.code is None:
            code = 0
        elif isinstance(stop.code, int):
            code = stop.code
        else:
            print(stop.code, file=sys.stderr)
    except BaseException:  # noqa: BLE001 (reported in the daemon's own output, as an interpreter would)
        import traceback

        traceback.print_exc()
    finally:
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):
                pass
        os._exit(code)


def _say(obj: dict) -> None:
    """One line to the client, flushed: a fork inherits no buffered output."""
    sys.stdout.write(json.dumps(obj) + "\n")
    sys.stdout.flush()


def serve() -> None:
    die_with_parent()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # a Ctrl-C is its client's to handle: it ends when the client does
    mains = _load()
    gc.collect()
    gc.freeze()  # what the daemons inherit stays out of their collections: no page copied for a GC's sake
    wake_r, wake_w = os.pipe()  # SIGCHLD wakes the select: an exit is reported at once
    os.set_blocking(wake_w, False)
    signal.signal(signal.SIGCHLD, lambda *_: None)
    signal.set_wakeup_fd(wake_w)
    _say({"ready": True})
    pending = b""
    stdin = sys.stdin.buffer.raw
    while True:
        readable = select.select([stdin, wake_r], [], [])[0]
        if wake_r in readable:
            os.read(wake_r, 4096)
        while True:
            try:
                pid, status = os.waitpid(-1, os.WNOHANG)
            except ChildProcessError:
                break
            if pid == 0:
                break
            _say({"exit": pid, "code": os.waitstatus_to_exitcode(status)})
        if stdin not in readable:
            continue
        data = os.read(stdin.fileno(), 65536)
        if not data:
            return  # the client is gone: so are the daemons (their PR_SET_PDEATHSIG)
        pending += data
        while b"\n" in pending:
            line, pending = pending.split(b"\n", 1)
            request = json.loads(line)
            pid = os.fork()
            if pid == 0:
                signal.set_wakeup_fd(-1)
                os.close(wake_r)
                os.close(wake_w)
                _child(mains[request["daemon"]], request["daemon"], request["args"], request["log"], request["cwd"])
            _say({"pid": pid})


# --- the client side -----------------------------------------------------------------------------------
class ForkedDaemon:
    """The part of `subprocess.Popen` that `SitlProcesses` uses, for a daemon the forker started."""

    def __init__(self, forker: "Forker", pid: int, args: list):
        self.forker, self.pid, self.args = forker, pid, args
        self.returncode: int | None = None

    def poll(self) -> int | None:
        if self.returncode is None:
            self.forker.read_events(0.0)
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        deadline = None if timeout is None else time.monotonic() + timeout
        while self.poll() is None:
            left = None if deadline is None else deadline - time.monotonic()
            if left is not None and left <= 0:
                raise subprocess.TimeoutExpired(self.args, timeout)
            if not self.forker.read_events(0.1 if left is None else min(0.1, left)) and not self.forker.alive():
                self.returncode = -signal.SIGKILL  # the forker died: its daemons died with it
        return self.returncode

    def send_signal(self, sig: int) -> None:
        if self.returncode is None:
            try:
                os.kill(self.pid, sig)
            except ProcessLookupError:
                pass


class Forker:
    """The forker process and its daemons, seen from the process that starts them."""

    def __init__(self):
        """Started, not yet waited for: it loads while the caller goes on (`wait_ready`, the first `start`)."""
        self.env, self.owner_pid = dict(os.environ), os.getpid()
        self._lock = threading.RLock()  # one request and one read of its replies at a time
        self.proc = subprocess.Popen([sys.executable, "-m", "gcs_tools.forker"], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=None, preexec_fn=die_with_parent)
        self._pending = b""
        self._daemons: dict[int, ForkedDaemon] = {}
        self._started: list[int] = []  # pids the forker reported, not yet taken by `start`
        self.ready = False

    def wait_ready(self) -> None:
        deadline = time.monotonic() + READY_TIMEOUT_S
        while not self.ready:
            left = deadline - time.monotonic()
            if left <= 0 or (not self.read_events(min(left, 0.5)) and not self.alive()):
                self.close()
                raise RuntimeError("the daemon forker did not start")

    def alive(self) -> bool:
        return self.proc.poll() is None

    def has_daemons(self) -> bool:
        """Whether a daemon of its may still run (its exit not read yet)."""
        self.read_events(0.0)
        return bool(self._daemons) and self.alive()

    def read_events(self, timeout_s: float) -> bool:
        """Take what the forker said within timeout_s (exits go to their daemons); whether it said anything."""
        with self._lock:
            return self._read_events(timeout_s)

    def _read_events(self, timeout_s: float) -> bool:
        fd = self.proc.stdout.fileno()
        if not select.select([fd], [], [], max(0.0, timeout_s))[0]:
            return False
        data = os.read(fd, 65536)
        if not data:
            return False
        self._pending += data
        while b"\n" in self._pending:
            line, self._pending = self._pending.split(b"\n", 1)
            event = json.loads(line)
            if event.get("ready"):
                self.ready = True
            elif "exit" in event:
                daemon = self._daemons.pop(event["exit"], None)
                if daemon is not None:
                    daemon.returncode = event["code"]
            else:
                self._started.append(event["pid"])
        return True

    def start(self, daemon: str, args: list, log_path: Path) -> ForkedDaemon:
        with self._lock:
            return self._start(daemon, args, log_path)

    def _start(self, daemon: str, args: list, log_path: Path) -> ForkedDaemon:
        self.wait_ready()
        request = {"daemon": daemon, "args": [str(a) for a in args], "log": str(log_path), "cwd": os.getcwd()}
        self.proc.stdin.write((json.dumps(request) + "\n").encode())
        self.proc.stdin.flush()
        deadline = time.monotonic() + 10.0
        while True:
            if self._started:
                pid = self._started.pop(0)
                forked = self._daemons[pid] = ForkedDaemon(self, pid, [daemon, *args])
                return forked
            left = deadline - time.monotonic()
            if left <= 0 or (not self.read_events(min(left, 0.5)) and not self.alive()):
                raise RuntimeError(f"the daemon forker did not start {daemon}")

    def close(self) -> None:
        if self.proc.stdin:
            self.proc.stdin.close()
        try:
            self.proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


_forker: Forker | None = None
_retired: list[Forker] = []  # replaced while daemons of theirs ran
_failed = False


def prestart() -> None:
    """Start this process's forker now, without waiting for it (the pytest plugin, once it has collected a
    `tri_sitl` test: it loads while the tests before it run)."""
    shared_forker(wait=False)


def shared_forker(wait: bool = True) -> Forker | None:
    """This process's forker, started at its first use (again when it died or the environment changed);
    None when turned off (TRI_SITL_FORK=0) or when it could not start (the caller starts the console scripts)."""
    global _forker, _failed
    if os.environ.get(ENV_SWITCH, "1") == "0" or _failed or not sys.platform.startswith("linux"):
        return None  # (elsewhere a fork of a process that has loaded LLVM's JIT is not known to be safe)
    if _forker is not None and _forker.owner_pid != os.getpid():
        _forker = None  # a fork of the process that started it (a worker pool's): that one's, not ours to use
    if _forker is not None and (not _forker.alive() or _forker.env != os.environ):
        if _forker.has_daemons():
            _retired.append(_forker)  # its daemons run on (they die with it): it ends with this process
        else:
            _forker.close()
        _forker = None
    try:
        if _forker is None:
            _forker = Forker()
        if wait:
            _forker.wait_ready()
    except (OSError, RuntimeError):
        _failed, _forker = True, None
        return None
    return _forker


if __name__ == "__main__":
    serve()
