"""issue #4 §5: bad input never takes the station down.

The real station (stations/ideal.toml on the fast clock with a ``tcp:0`` console, served in
the test process by ``Station.serve``, docs/python-api.md) gets garbage, short and oversized
messages, wrong and negative sizes IDs, unknown command codes, non-finite trials, clients that
hang up mid-message or never send DIE, a client that stops reading its replies, and 100
simultaneous connections.  For each, the affected connection (only that one) is closed with a
log line naming the peer and the reason; the channels
hold their last command (read back through the console, or a CSI acquireFeedback(-1)); and a
well-behaved client connected the whole time keeps getting exact answers.  The ports bind
to 127.0.0.1 unless ``bind`` (``--bind``) says otherwise.
"""

from __future__ import annotations

import contextlib
import json
import math
import random
import re
import socket
from collections.abc import Iterator

import pytest
from hybrid_helpers import (
    IDEAL,
    ConsoleLink,
    GcClient,
    InProcessStation,
    UdpGc,
    connect,
    doubles,
    ids,
    local_peer,
    matvec,
    mtscs,
    other_addresses,
    ramp_to,
    recv_exact,
    vector,
    wait_closed,
)

from vcontroller.csi import CsiFactory
from vcontroller.ports.transport import MAX_PENDING_OUT

K = [[3.0, -1.5], [0.5, 2.0]]  # kN/mm, not symmetric
GOOD_ID = ids(2, 2, 2, 0, 1, 0, 0, 0, 2, 0, 256)
HOLD = "; channels hold their last command"


def msg(code: float, *slots: float) -> bytes:
    return vector((code, *slots), 256)


@pytest.fixture(scope="module")
def station() -> Iterator[InProcessStation]:
    st = InProcessStation(
        IDEAL,
        "--console",
        "tcp:0",
        sets=[f"specimen.stiffness={json.dumps(K)}"],
        wait_for=("listening", "console tcp"),
    )
    yield st
    st.stop()


@pytest.fixture
def console(station: InProcessStation) -> Iterator[ConsoleLink]:
    assert station.console_tcp is not None
    link = ConsoleLink.tcp(station.console_tcp)
    yield link
    link.close()


@pytest.fixture
def good(station: InProcessStation) -> Iterator[GcClient]:
    """The well-behaved client that stays connected through the whole test."""
    client = GcClient(station.port, 2)
    yield client
    client.die()
    peer = client.peer
    client.close()
    station.wait_log(rf"{re.escape(peer)} closed: peer closed the connection after DIE")
    assert station.alive()


def check_good(good: GcClient, d: list[float]) -> None:
    assert good.force(d) == matvec(K, d)
    assert good.stiffness() == K


def assert_holds(console: ConsoleLink, d: list[float]) -> None:
    """The channels hold ``d``: command and (ideal) displacement, and force = K·d."""
    got = console.read(
        "DOF 1 Command",
        "DOF 2 Command",
        "DOF 1 Displacement",
        "DOF 2 Displacement",
        "DOF 1 Force",
        "DOF 2 Force",
    )
    assert got == [*d, *d, *matvec(K, d)]


def closed_with(station: InProcessStation, peer: str, reason: str, since: int) -> str:
    """The log line closing ``peer``, with ``reason`` (a regex) and the hold notice."""
    pattern = rf"\): {re.escape(peer)} closed: .*{reason}.*{re.escape(HOLD)}$"
    return station.wait_log(pattern, since=since)[0]


def rng_bytes(seed: int, n: int) -> bytes:
    return random.Random(seed).randbytes(n)


# (name, bytes to send, what then: "wait" for the server to close | "hangup", log reason)
BAD_STREAMS: list[tuple[str, bytes, str, str]] = [
    ("garbage", rng_bytes(1, 5000), "wait", r"protocol error: genericClient: "),
    ("garbage-text", b"GET / HTTP/1.1\r\nHost: x\r\n\r\n" * 4, "wait", r"protocol error: "),
    ("short-id", GOOD_ID[:20], "hangup", r"peer closed the connection mid-message \(20 bytes"),
    ("negative-size", ids(2, 2, 2, 0, 1, 0, 0, 0, -2, 0, 256), "wait", r"negative size"),
    ("negative-datasize", ids(2, 2, 2, 0, 1, 0, 0, 0, 2, 0, -8), "wait", r"negative size"),
    (
        "wrong-ndof",
        ids(3, 3, 3, 0, 1, 0, 0, 0, 3, 0, 256),
        "wait",
        r"the client has 3 DOFs; this port maps 2",
    ),
    ("no-dofs", ids(0, 0, 0, 0, 1, 0, 0, 0, 0, 0, 256), "wait", r"announces no DOFs"),
    ("inconsistent", ids(2, 1, 2, 0, 1, 0, 0, 0, 2, 0, 256), "wait", r"inconsistent DOF counts"),
    (
        "datasize-too-small",
        ids(2, 2, 2, 0, 1, 0, 0, 0, 2, 0, 4),
        "wait",
        r"dataSize 4 is smaller than",
    ),
    ("datasize-huge", ids(2, 2, 2, 0, 1, 0, 0, 0, 2, 0, 1 << 30), "wait", r"absurdly large"),
    ("unknown-code", GOOD_ID + msg(42.0), "wait", r"unknown command code 42"),
    ("fractional-code", GOOD_ID + msg(4.1), "wait", r"command code 4\.1 is not an integer"),
    ("nan-code", GOOD_ID + msg(math.nan), "wait", r"command code nan is not an integer"),
    ("negative-code", GOOD_ID + msg(-3.0), "wait", r"command code -3\.0 is out of range"),
    (
        "short-message",
        GOOD_ID + msg(3.0, 1.0)[:1000],
        "hangup",
        r"peer closed the connection mid-message \(1000 bytes pending\)",
    ),
    # one double too many: the stream is off by 8 bytes, the next "code" is a trial value
    (
        "oversized-message",
        GOOD_ID + vector((5.0, *[0.0] * 255, 2.5), 257) + msg(3.0),
        "wait",
        r"command code 2\.5 is not an integer",
    ),
    ("bytes-after-die", GOOD_ID + msg(99.0) + b"\x00" * 16, "wait", r"16 bytes after DIE"),
    (
        "nan-trial",
        GOOD_ID + msg(3.0, math.nan, 1.0) + msg(10.0),
        "wait",
        r'trial refused: displacement nan for "DOF 1" is not a finite number',
    ),
    (
        "inf-trial",
        GOOD_ID + msg(3.0, 1.0, -math.inf) + msg(10.0),
        "wait",
        r'trial refused: displacement -inf for "DOF 2" is not a finite number',
    ),
    ("id-only-no-die", GOOD_ID, "hangup", r"peer closed the connection without DIE"),
    ("nothing", b"", "hangup", r"peer closed the connection without DIE"),
]


def test_bad_genericclient_streams_close_only_their_connection(
    station: InProcessStation, good: GcClient, console: ConsoleLink
) -> None:
    last = [1.25, -0.5]
    check_good(good, last)
    for i, (name, data, then, reason) in enumerate(BAD_STREAMS):
        mark = station.mark()
        bad = connect(station.port)
        peer = local_peer(bad)
        if data:
            bad.sendall(data)
        if then == "wait":
            got = wait_closed(bad)  # the station closes it
            assert not got or name == "bytes-after-die", (name, got[:64])
        bad.close()
        station.wait_log(rf"\): {re.escape(peer)} connected$", since=mark)
        closed_with(station, peer, reason, mark)
        assert station.alive(), name
        assert_holds(console, last)  # nothing the bad client sent moved the channels
        last = [0.5 * i - 3.0, 2.0 - 0.25 * i]
        check_good(good, last)  # the well-behaved client, connected all along, is exact


def test_disconnect_after_a_trial_holds_that_command(
    station: InProcessStation, good: GcClient, console: ConsoleLink
) -> None:
    check_good(good, [1.0, 1.0])
    mark = station.mark()
    bad = GcClient(station.port, 2)
    assert bad.force([-4.5, 6.25]) == matvec(K, [-4.5, 6.25])
    bad.trial([7.0, -8.0])  # and hang up mid-session, half a message pending
    bad.sock.sendall(bad.msg(10.0)[:333])
    peer = bad.peer
    bad.close()
    closed_with(
        station, peer, r"peer closed the connection mid-message \(333 bytes pending\)", mark
    )
    assert_holds(console, [7.0, -8.0])  # the last (complete) trial, reached and held
    check_good(good, [2.0, -2.0])


def test_client_that_stops_reading_is_dropped(station: InProcessStation, good: GcClient) -> None:
    """A client that pipelines getForce and never reads: the station's output queue for it
    grows past MAX_PENDING_OUT (16 MiB) and the station drops it, with a log line."""
    check_good(good, [0.5, 0.25])
    mark = station.mark()
    bad = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    bad.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)  # before connect: a small window
    bad.settimeout(30.0)
    bad.connect(("127.0.0.1", station.port))
    peer = local_peer(bad)
    bad.sendall(GOOD_ID)
    burst = msg(10.0) * 256  # 512 KiB of getForce, each answered with 2 KiB that nobody reads
    # the station reads on while its replies pile up, so the flooder's sends go through until
    # the station drops it: then they fail (connection reset or broken pipe)
    with pytest.raises((ConnectionResetError, BrokenPipeError)):
        for _ in range(200):  # 100 MiB of queries, 100 MiB of replies: far past 16 MiB
            bad.sendall(burst)
    line = closed_with(station, peer, r"client is not reading its replies \(\d+ bytes queued\)",
                       mark)
    queued = int(re.search(r"\((\d+) bytes queued\)", line).group(1))  # type: ignore[union-attr]
    assert queued > MAX_PENDING_OUT
    bad.close()
    assert station.alive()
    check_good(good, [-0.5, 0.75])  # the station served everyone else meanwhile
    check_good(good, [0.25, -0.5])


def test_100_simultaneous_connections(
    station: InProcessStation, good: GcClient, console: ConsoleLink
) -> None:
    held = [2.5, -1.0]
    check_good(good, held)
    mark = station.mark()
    socks = [connect(station.port) for _ in range(100)]
    kinds = ["garbage", "query", "partial", "idle"] * 25
    station.wait_log(r"\(genericclient/tcp\): \S+ connected$", count=100, since=mark)
    for i, (sock, kind) in enumerate(zip(socks, kinds, strict=True)):
        if kind == "garbage":
            sock.sendall(ids(-1, *range(10)) + rng_bytes(100 + i, 300))
        elif kind == "query":  # no trial: reads the channels where the good client left them
            sock.sendall(GOOD_ID + msg(10.0))
        elif kind == "partial":
            sock.sendall(GOOD_ID + msg(3.0)[: 7 + i])
    for sock, kind in zip(socks, kinds, strict=True):
        if kind == "query":
            reply = doubles(recv_exact(sock, 2048))
            assert list(reply[:2]) == matvec(K, held) and not any(reply[2:])
        elif kind == "garbage":
            assert wait_closed(sock) == b""
    check_good(good, [0.75, 3.5])  # while 75 connections are still open
    held = [0.75, 3.5]
    peers = [local_peer(s) for s in socks]
    for sock in socks:
        sock.close()
    reasons = {
        "garbage": r"protocol error: genericClient: negative size",
        "query": r"peer closed the connection without DIE",
        "partial": r"peer closed the connection mid-message \(\d+ bytes pending\)",
        "idle": r"peer closed the connection without DIE",
    }
    station.wait_log(rf"closed: .*{re.escape(HOLD)}$", count=100, since=mark)
    log = "\n".join(station.log_lines()[mark:])
    for peer, kind in zip(peers, kinds, strict=True):
        assert re.search(rf"\): {re.escape(peer)} closed: {reasons[kind]}", log), (peer, kind)
    assert station.alive()
    assert_holds(console, held)
    check_good(good, [-6.0, 1.0])


def test_csi_bad_input_holds_the_command(tmp_path) -> None:
    """CSI: malformed lines close that connection; a CSI client still reads the held command."""
    cfg = mtscs(tmp_path / "dof1.mtscs", 1)
    with (
        InProcessStation(IDEAL, "--protocol", "csi", sets=["specimen.stiffness=[[250.0]]"]) as st,
        CsiFactory.newController(port=st.ports["csi"], timeout=30.0) as ctl,
    ):
        ctl.loadConfiguration(cfg)
        ctl.startHardware()
        ctl.startTest()
        assert ctl.acquireFeedback(ramp_to(ctl, [4.0])) == [4.0, 1000.0]
        bad_lines = [
            (b"this is not json\n", r"malformed JSON"),
            (b'{"id": 1, "op": "selfDestruct"}\n', r"unknown op 'selfDestruct'"),
            (b'{"id": 1, "op": "runRamp", "params": {"rampTime": "soon"}}\n', r"protocol error"),
            (b"[" * 100_000 + b"\n", r"malformed JSON"),
            (b"\xff\xfe\n", r"not UTF-8"),
            (b"x" * (2 << 20), r"line longer than"),
        ]
        for data, reason in bad_lines:
            sock = connect(st.ports["csi"])
            peer = local_peer(sock)
            with contextlib.suppress(OSError):  # it may close before it has read it all
                sock.sendall(data)
            with contextlib.suppress(OSError):
                wait_closed(sock)
            sock.close()
            st.wait_log(rf"\(csi/tcp\): {re.escape(peer)} closed: .*{reason}")
            assert ctl.acquireFeedback(-1) == [4.0, 1000.0]
        # another CSI client that ramps, then vanishes mid-ramp: the command stays with it
        other = CsiFactory.newController(port=st.ports["csi"], timeout=30.0)
        other.loadConfiguration(cfg)
        ctl.stopTest()  # one test at a time
        other.startHardware()
        other.startTest()
        ramp_to(other, [-2.0], ramp_time=0.5, wait=False)
        other.close()
        st.wait_log(r"\(csi/tcp\): \S+ closed: peer closed the connection")
        assert ctl.acquireFeedback(-1) == [-2.0, -500.0]  # its ramp ran on and holds
        ctl.startTest()
        assert ctl.acquireFeedback(ramp_to(ctl, [0.0], ramp_time=0.0)) == [0.0, 0.0]
        assert st.alive()


def test_udp_bad_datagrams_drop_only_that_peer() -> None:
    with InProcessStation(IDEAL, "--udp", sets=[f"specimen.stiffness={json.dumps(K)}"]) as st:
        good = UdpGc(st.port)
        assert good.force([1.0, 2.0]) == matvec(K, [1.0, 2.0])
        cases: list[tuple[list[bytes], str]] = [
            ([b"hello"], r"expected the 1-byte 'a' greeting"),
            ([b"a", GOOD_ID[:30]], r"datagram of 30 bytes, expected 44"),
            ([b"a", GOOD_ID, msg(3.0)[:2000]], r"datagram of 2000 bytes, expected 2048"),
            ([b"a", GOOD_ID, msg(77.0)], r"unknown command code 77"),
            ([b"a", GOOD_ID, msg(3.0, math.inf)], r"trial refused: displacement inf"),
            ([b"a", ids(5, 5, 5, 0, 1, 0, 0, 0, 5, 0, 256)], r"the client has 5 DOFs"),
            # after DIE the peer is forgotten: its next datagram starts a new session
            ([b"a", GOOD_ID, msg(99.0), msg(3.0)], r"expected the 1-byte 'a' greeting"),
        ]
        for i, (grams, reason) in enumerate(cases):
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as bad:
                bad.connect(("127.0.0.1", st.port))
                peer = local_peer(bad)
                for gram in grams:
                    bad.send(gram)
                st.wait_log(rf"{re.escape(peer)} dropped: .*{reason}.*{re.escape(HOLD)}$")
            d = [float(i), -0.5 * i]
            assert good.force(d) == matvec(K, d)
        assert st.alive()


# ----------------------------------------------------------------------------- binding


def refused(host: str, port: int) -> bool:
    try:
        socket.create_connection((host, port), timeout=5.0).close()
    except ConnectionRefusedError:
        return True
    except OSError:
        return True  # unreachable counts as not served
    return False


@pytest.mark.parametrize("protocol", ["genericclient", "csi"])
def test_ports_bind_to_loopback_unless_told(protocol: str) -> None:
    others = ["127.0.0.2", *other_addresses()]  # 127.0.0.2 is always on lo, never bound
    with InProcessStation(
        IDEAL, "--protocol", protocol, "--console", "tcp:0", wait_for=("listening", "console tcp")
    ) as st:
        port, console = st.ports[protocol], st.console_tcp
        assert console is not None
        st.wait_log(rf"listening on 127\.0\.0\.1:{port}\b")
        st.wait_log(rf"console: listening on 127\.0\.0\.1:{console}$")
        assert not refused("127.0.0.1", port) and not refused("127.0.0.1", console)
        for host in others:
            assert refused(host, port), host
            assert refused(host, console), host
    with InProcessStation(
        IDEAL,
        "--protocol",
        protocol,
        "--console",
        "tcp:0",
        "--bind",
        "0.0.0.0",
        wait_for=("listening", "console tcp"),
    ) as st:  # the positive control
        port, console = st.ports[protocol], st.console_tcp
        assert console is not None
        st.wait_log(rf"listening on 0\.0\.0\.0:{port}\b")
        for host in others:
            assert not refused(host, port), host
            assert not refused(host, console), host
