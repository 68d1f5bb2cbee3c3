"""The lockstep wait: it polls for the answer while a core is free for it, and blocks when the cores are
taken, and a readable socket is reported either way."""
import select
import socket
import time

from autopilot import mavio
from autopilot.mavio import SpinWait, mav


def _pair():
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    return rx, tx


def _polls(waiter, rx, monkeypatch) -> int:
    """How many zero-timeout selects (polls) one wait with nothing to read makes."""
    calls = []
    real = select.select
    monkeypatch.setattr(mavio.select, "select", lambda r, w, x, t: calls.append(t) or real(r, w, x, t))
    assert waiter.wait([rx], 0.002) == []
    monkeypatch.setattr(mavio.select, "select", real)
    return sum(1 for t in calls if t == 0)


def _look(waiter, rx, looks=1):
    """Enough waits for `looks` looks at the machine."""
    for _ in range(looks * SpinWait.CHECK_EVERY):
        waiter.wait([rx], 0.0)


def test_it_polls_while_the_runnable_tasks_fit_on_the_cores_and_blocks_when_they_do_not(monkeypatch):
    rx, tx = _pair()
    waiter = SpinWait(0.001)
    runnable = [1]
    monkeypatch.setattr(SpinWait, "_runnable", lambda self: runnable[0])
    assert _polls(waiter, rx, monkeypatch) > 1  # 1 ms of polling before it blocks
    runnable[0] = waiter._cores + 2  # a logging GCS and the other daemon want the cores too
    _look(waiter, rx, 2)
    assert _polls(waiter, rx, monkeypatch) == 0  # straight to the blocking select
    runnable[0] = 1
    _look(waiter, rx, SpinWait.LOOKS - 2)
    assert _polls(waiter, rx, monkeypatch) == 0  # the busy looks are still among the last LOOKS
    _look(waiter, rx, 1)
    assert _polls(waiter, rx, monkeypatch) > 1  # one is left: it polls again
    tx.sendto(b"x", rx.getsockname())
    assert waiter.wait([rx], 1.0) == [rx]
    rx.close()
    tx.close()


def test_a_logger_busy_part_of_the_time_stops_the_polling_and_a_moments_load_does_not(monkeypatch):
    rx, tx = _pair()
    waiter = SpinWait(0.001)
    looks = []
    monkeypatch.setattr(SpinWait, "_runnable", lambda self: looks.pop(0))
    busy, free = waiter._cores + 1, 1
    looks[:] = [free, busy, free, free, free, free, free, free, free]  # one look at a moment's kernel thread
    _look(waiter, rx, len(looks))
    assert _polls(waiter, rx, monkeypatch) > 1
    looks[:] = [busy, free, free, busy, free, free, busy, free]  # a logger runnable a third of the time
    _look(waiter, rx, len(looks))
    assert _polls(waiter, rx, monkeypatch) == 0
    rx.close()
    tx.close()


def test_without_spin_it_is_a_plain_select_and_reads_the_machine_never(monkeypatch):
    rx, tx = _pair()
    waiter = SpinWait()
    monkeypatch.setattr(SpinWait, "_runnable", lambda self: (_ for _ in ()).throw(AssertionError("read")))
    for _ in range(2 * SpinWait.CHECK_EVERY):
        waiter.wait([rx], 0.0)
    assert _polls(waiter, rx, monkeypatch) == 0
    tx.sendto(b"x", rx.getsockname())
    assert waiter.wait([rx], 1.0) == [rx]
    rx.close()
    tx.close()


def test_the_runnable_count_is_read_from_proc_loadavg():
    waiter = SpinWait(0.001)
    if waiter._loadavg is None:  # not Linux: it polls as asked
        assert waiter._polling
        return
    assert waiter._runnable() >= 1  # this test itself is running


def test_a_udpin_link_on_a_port_in_use_is_an_error_and_its_own_port_is_shared_with_no_one():
    """Two listeners on one port would split its datagrams silently (SO_REUSEADDR on both): a sim started on a port
    a pymavlink GCS (which binds with SO_REUSEADDR) holds is refused at once, and a GCS binding the sim's port is."""
    import pytest

    from autopilot.mavio import EndpointError, EndpointSpec, UdpLink

    def reusing(port: int) -> socket.socket:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind(("127.0.0.1", port))
        return sock

    held = reusing(0)
    try:
        with pytest.raises(EndpointError, match="cannot listen on 127.0.0.1"):
            UdpLink(EndpointSpec("udpin", "127.0.0.1", held.getsockname()[1]), 1, 1)
    finally:
        held.close()
    link = UdpLink(EndpointSpec("udpin", "127.0.0.1", 0), 1, 1)
    try:
        with pytest.raises(OSError):
            reusing(link.sock.getsockname()[1]).close()
    finally:
        link.sock.close()


def test_a_connected_udpout_link_talks_to_its_peer_only_and_survives_a_peer_that_is_not_listening():
    """The autopilot's sim link is connected (a send without the address lookup): the sim's datagrams come in,
    a stranger's do not, and "port unreachable" while the sim is down is neither raised nor fatal."""
    from autopilot.mavio import EndpointSpec, UdpLink

    peer, stranger = _pair()
    peer.settimeout(1.0)
    link = UdpLink(EndpointSpec("udpout", "127.0.0.1", peer.getsockname()[1]), 1, 1, connected=True)
    hello = mav.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3)
    try:
        link.send(hello)
        data, addr = peer.recvfrom(1024)
        assert mav.MAVLink(None).parse_buffer(data)[0].get_type() == "HEARTBEAT"
        stranger.sendto(data, link.local_address)  # not the peer: the connected socket drops it
        peer.sendto(data, addr)
        assert SpinWait().wait([link.sock], 1.0) == [link.sock]
        msgs = list(link.recv())
        assert [m.get_type() for m in msgs] == ["HEARTBEAT"] and msgs[0]._addr == peer.getsockname()
        port = peer.getsockname()[1]
        peer.close()  # the sim is gone: ICMP port unreachable comes back to every send
        for _ in range(5):
            link.send(hello)
            SpinWait().wait([link.sock], 0.01)
            assert list(link.recv()) == []
        revived = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # the sim again, on its port
        revived.bind(("127.0.0.1", port))
        revived.settimeout(1.0)
        link.send(hello)
        try:
            assert mav.MAVLink(None).parse_buffer(revived.recv(1024))[0].get_type() == "HEARTBEAT"
        finally:
            revived.close()
    finally:
        link.close()
        stranger.close()


def test_a_blocking_first_read_waits_in_the_read_itself_and_gives_up_after_its_bound(monkeypatch):
    """The lockstep daemons wait for the other's datagram in the read (one wake-up, no select): it returns the
    datagram that arrives during the wait, None after BLOCKING_READ_S with nothing; every other read and send
    of the link still never blocks."""
    import threading

    import numpy as np

    from autopilot.mavio import EndpointSpec, UdpLink

    link = UdpLink(EndpointSpec("udpin", "127.0.0.1", 0), 1, 1)
    _, tx = _pair()
    buffer = np.zeros(2048, dtype=np.uint8)
    taken = []
    take = lambda size, addr: taken.append(buffer[:size].tobytes()) or True  # noqa: E731
    hello = mav.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(mav.MAVLink(None))
    monkeypatch.setattr(mavio.select, "select", lambda *a: (_ for _ in ()).throw(AssertionError("a select")))
    try:
        assert link.blocks  # Linux: MSG_DONTWAIT
        assert link.recv_first(buffer, take) is None and list(link.recv()) == []  # nothing there: no wait
        sender = threading.Timer(0.002, tx.sendto, (hello, link.local_address))
        sender.start()
        assert link.recv_first(buffer, take, block=True) == ()  # the datagram sent while it waited
        sender.join()
        assert taken == [hello]
        assert link.recv_first(buffer, take, block=True) is None  # nothing comes: it gives up
        tx.sendto(hello, link.local_address)
        assert [m.get_type() for m in link.recv()] == ["HEARTBEAT"]  # the reads that never block still read
        link.peer = link.local_address  # a send to itself, read back without a wait
        link.send(mav.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
        assert [m.get_type() for m in link.recv()] == ["HEARTBEAT"]
    finally:
        link.close()
        tx.close()


def test_a_held_batch_fills_from_the_next_ones_and_leaves_before_anything_else_in_sequence_order():
    """`send_batch(hold=True)`: the last datagram, not full, waits for the next batches (one datagram for several
    ticks), goes out when the next would not fit, when `flush_held` finds it old, before any other send, and at
    close; every frame once, their sequence numbers in order across the datagrams."""
    from autopilot.mavio import DATAGRAM_BYTES, EndpointSpec, UdpLink

    rx, _ = _pair()
    link = UdpLink(EndpointSpec("udpout", "127.0.0.1", rx.getsockname()[1]), 1, 1)
    tick = [mav.MAVLink_attitude_message(i, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6) for i in range(3)]

    def datagrams() -> list[bytes]:
        got = []
        rx.setblocking(False)
        try:
            while True:
                got.append(rx.recv(65535))
        except BlockingIOError:
            return got

    def parsed(data: bytes) -> list:
        return mav.MAVLink(None).parse_buffer(data)

    try:
        link.send_batch(tick, hold=True)
        link.send_batch(tick, hold=True)
        assert datagrams() == []  # held: two ticks in one datagram to be
        link.flush_held(time.monotonic(), older_than_s=60.0)
        assert datagrams() == []  # not old yet
        link.flush_held(time.monotonic() + 61.0, older_than_s=60.0)
        two = datagrams()
        assert [len(parsed(d)) for d in two] == [6]
        link.send_batch(tick, hold=True)
        link.send(mav.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))  # anything else: the held datagram first
        assert [[m.get_type() for m in parsed(d)] for d in datagrams()] == [["ATTITUDE"] * 3, ["HEARTBEAT"]]
        fit = DATAGRAM_BYTES // (len(two[0]) // 6)  # messages of this size a datagram holds
        ticks = fit // 3 + 1  # more than that
        for _ in range(ticks):
            link.send_batch(tick, hold=True)
        full = datagrams()
        assert [len(parsed(d)) for d in full] == [fit]
        link.close()  # the rest leaves at close
        rest = datagrams()
        assert [len(parsed(d)) for d in rest] == [3 * ticks - fit]
        seqs = [m.get_seq() for d in full + rest for m in parsed(d)]
        assert seqs == [(seqs[0] + i) % 256 for i in range(len(seqs))]
    finally:
        rx.close()
