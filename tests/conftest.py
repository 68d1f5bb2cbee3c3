import select
import subprocess
import time

import pytest

from autopilot.mavio import EndpointSpec, UdpLink
from gcs_tools.scenario import _console_script, free_udp_port


class Proc:
    """A console script run as a real process; always reaped."""

    def __init__(self, name, *args):
        self.cmd = [*_console_script(name), *map(str, args)]
        self.p = subprocess.Popen(self.cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                  text=True)

    def stop(self, timeout=5.0) -> int:
        if self.p.poll() is None:
            self.p.terminate()
        try:
            return self.p.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.p.kill()
            self.p.wait()
            raise AssertionError(f"{self.cmd[0]} did not exit within {timeout} s of SIGTERM")

    def output(self) -> str:
        return self.p.stdout.read() if self.p.poll() is not None else ""


def pytest_sessionstart(session):
    """Compile the Numba kernels here, once, before any test starts a daemon that would compile them itself
    (on a fresh checkout that takes about a minute; later sessions load them from the cache)."""
    import autopilot.estimator_kernels  # noqa: F401 (explicit signatures: compiled at import)
    import sim.physics  # noqa: F401
    from autopilot.control import warm_up
    from gcs_tools import flight_inprocess
    from sim import inprocess_kernels

    warm_up()
    inprocess_kernels.warm_up()
    flight_inprocess.warm_up()


@pytest.fixture(autouse=True)
def private_storage(tmp_path, monkeypatch):
    """Every test's daemons persist into their own folder: nothing leaks between tests or into ~."""
    monkeypatch.setenv("TRI_FTC_STORAGE", str(tmp_path / "tri_ftc_storage"))
    return tmp_path / "tri_ftc_storage"


@pytest.fixture
def spawn():
    procs = []

    def start(name, *args):
        proc = Proc(name, *args)
        procs.append(proc)
        return proc

    yield start
    for proc in procs:
        if proc.p.poll() is None:
            proc.p.kill()
            proc.p.wait()


def recv_until(link, predicate, timeout_s, hello=None):
    """The first message matching `predicate`; later ones of the same datagram stay queued.
    `hello` is re-sent every 0.3 s while nothing arrives (a peer that was not listening yet)."""
    backlog = link.__dict__.setdefault("_backlog", [])
    deadline = time.monotonic() + timeout_s
    next_hello = 0.0
    while True:
        while backlog:
            msg = backlog.pop(0)
            if predicate(msg):
                return msg
        if time.monotonic() >= deadline:
            return None
        if hello is not None and time.monotonic() >= next_hello:
            link.send(hello)
            next_hello = time.monotonic() + 0.3
        select.select([link.sock], [], [], 0.05)
        backlog.extend(link.recv())


@pytest.fixture
def fake_autopilot():
    """A raw MAVLink UDP peer of tri-sim on the sim side (what tri-autopilot would be)."""
    links = []

    def make(sim_port):
        link = UdpLink(EndpointSpec("udpout", "127.0.0.1", sim_port), 1, 1)
        links.append(link)
        return link

    yield make
    for link in links:
        link.close()


__all__ = ["free_udp_port", "recv_until"]
