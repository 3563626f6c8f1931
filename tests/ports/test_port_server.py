"""The port server against real station processes: one station per port, bounded stores, and
replies that wait for the hydraulics.

* A second station on a port another one serves refuses to start, with a clear message and a
  non-zero exit, over UDP as over TCP; the first keeps serving.
* Hostile traffic cannot grow the station without bound: trials that no query follows, a
  GenericTCP client sending thousands of 16 KB init-file lines (also logged escaped and cut),
  thousands of UDP source ports.  Each is measured on the station process (its resident set
  grows by a few MB at most, where the unbounded stores grew by tens of MB), and a
  legitimate client still gets exact answers afterwards.
* Under ``--clock realtime`` a client that connects during the HSM's turn-on time waits (log
  line) and its first steps equal the fast clock's.

Every process runs under the hybrid tests' watchdog (tests/hybrid/hybrid_helpers.py).
"""

from __future__ import annotations

import json
import re
import socket
import subprocess
from pathlib import Path

import pytest
from hybrid_helpers import (
    IDEAL,
    MODELS,
    PY,
    REPO,
    UNIAXIAL,
    WATCHDOG,
    ConsoleLink,
    GcClient,
    Station,
    UdpGc,
    connect,
    doubles,
    ids,
    kill,
    local_peer,
    matvec,
    model_args,
    recv_exact,
    vector,
    watchdog,  # noqa: F401  (the autouse watchdog fixture)
)

from vcontroller.ports.generictcp import INIT_LINE_BYTES, INIT_LINES_LOGGED
from vcontroller.ports.server import MAX_CONNECTIONS, MAX_NOTICES, MAX_UDP_PEERS

K = [[3.0, -1.5], [0.5, 2.0]]
# the unbounded stores grew by 30 (trials), 32 (init lines) and 20 MB (UDP peers) under the
# traffic below; a bounded station's resident set moves by allocator noise, a few MB
RSS_GROWTH_MB = 8.0


def rss_mb(st: Station) -> float:
    """The station process's resident set (VmRSS), in MB."""
    status = Path(f"/proc/{st.proc.pid}/status").read_text()
    m = re.search(r"^VmRSS:\s+(\d+) kB$", status, re.M)
    assert m, status
    return int(m.group(1)) / 1024


# ----------------------------------------------------------------------------- one station


@pytest.mark.parametrize("transport", ["tcp", "udp"])
def test_a_second_station_on_the_same_port_refuses_to_start(transport: str) -> None:
    udp = ["--udp"] if transport == "udp" else []
    sets = [f"specimen.stiffness={json.dumps(K)}"]
    with Station(IDEAL, *udp, sets=sets) as first:
        port = first.port
        cmd = [PY, "-m", "vcontroller", "run", str(IDEAL), "--clock", "fast", "-q",
               "--port", str(port), *udp]
        second = subprocess.Popen(cmd, cwd=REPO, stdin=subprocess.DEVNULL,
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        WATCHDOG.register(second)
        try:
            out, err = second.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            kill(second)
            out, err = second.communicate()
            pytest.fail(f"the second station started on {transport} port {port}:\n{out}\n{err}")
        assert second.returncode == 1, (out, err)
        assert (f"vcontroller run: cannot open the ports: {transport} port {port} on "
                f"127.0.0.1 is already in use (is another station running on it?)") in err
        assert "listening" not in out
        assert "Traceback" not in err
        # the first station still has the port and its traffic
        d = [1.5, -2.0]
        if transport == "udp":
            assert UdpGc(port).force(d) == matvec(K, d)
        else:
            client = GcClient(port, 2)
            assert client.force(d) == matvec(K, d)
            client.die()
            client.close()
        assert first.alive()


# ----------------------------------------------------------------------------- bounded stores


N1_ID = ids(1, 0, 0, 0, 0, 1, 0, 0, 1, 0, 2)  # 1 DOF, trial disp only: 16-byte messages


def test_trials_no_query_follows_are_released() -> None:
    """300 sessions of 600 trials each (ID, trials, DIE), no query at all."""
    with Station(IDEAL, sets=["specimen.stiffness=[[2.0]]"]) as st:
        good = GcClient(st.port, 1)
        assert good.force([1.0]) == [2.0]  # warm: the port's code paths have run once
        before = rss_mb(st)
        mark = st.mark()
        sessions, trials = 300, 600
        for s in range(sessions):
            stream = N1_ID + b"".join(
                vector((3.0, 0.001 * (s + i)), 2) for i in range(trials)) + vector((99.0,), 2)
            with connect(st.port) as sock:
                sock.sendall(stream)
        st.wait_log(r"ended the session \(DIE\)", count=sessions, since=mark, timeout=120)
        st.wait_log(r"closed: peer closed the connection after DIE", count=sessions, since=mark,
                    timeout=60)
        growth = rss_mb(st) - before
        assert growth < RSS_GROWTH_MB, f"{sessions * trials} trials grew the station {growth} MB"
        assert good.force([-3.25]) == [-6.5]  # the client connected all along
        assert good.query(13.0)[0] == 2.0
        assert st.alive()


def init_line(text: bytes) -> bytes:
    """One ECGenericTCP init-file line message: 0x02, the line, NUL, stale bytes."""
    body = b"\x02" + text + b"\x00"
    return body + b"\xa5" * (INIT_LINE_BYTES - len(body))


def test_generictcp_init_lines_are_bounded_and_logged_escaped() -> None:
    """2,000 lines of 16 KB with terminal escape codes on one connection left open."""
    with Station(IDEAL, "--protocol", "generictcp", sets=["specimen.stiffness=[[2.0]]"]) as st:
        sock = connect(st.port)
        peer = local_peer(sock)
        sock.sendall(ids(1, 0, 0, 0, 0, 1, 0, 0, 1, 0, 256))
        st.wait_log(rf"{re.escape(peer)}: 1 DOF")
        before = rss_mb(st)
        mark = st.mark()
        line = b"\x1b[2J\x1b[31mred " + b"x" * (INIT_LINE_BYTES - 20)
        for i in range(2000):
            sock.sendall(init_line(b"%04d " % i + line[: INIT_LINE_BYTES - 8]))
        sock.sendall(vector((3.0, 1.25)) + vector((6.0,)))  # the first vector ends the lines
        reply = doubles(recv_exact(sock, 2048))
        assert reply[:2] == (1.25, 2.5) and not any(reply[2:])
        growth = rss_mb(st) - before  # the connection, and its session, are still open
        assert growth < RSS_GROWTH_MB, f"2,000 init-file lines grew the station {growth} MB"
        lines = [ln for ln in st.log_lines()[mark:] if peer in ln]
        logged = [ln for ln in lines if re.search(r": \d{4} \\x1b\[2J\\x1b\[31mred x", ln)]
        assert len(logged) == INIT_LINES_LOGGED, lines[:3]
        assert all(ln.endswith(f"... ({INIT_LINE_BYTES - 3} characters)") for ln in logged)
        assert max(len(ln) for ln in lines) < 400
        assert any(f"more than {INIT_LINES_LOGGED} init-file lines; the rest are not logged"
                   in ln for ln in lines)
        assert "\x1b" not in st.log()
        sock.sendall(vector((3.0, -0.5)) + vector((6.0,)))
        assert doubles(recv_exact(sock, 2048))[:2] == (-0.5, -1.0)
        sock.sendall(vector((99.0,)))
        sock.close()
        st.wait_log(rf"{re.escape(peer)} closed: peer closed the connection after DIE")
        assert st.alive()


def test_udp_peers_are_bounded() -> None:
    """10,000 source ports, each greeting and sending a sizes ID, then never heard again."""
    with Station(IDEAL, "--udp", sets=["specimen.stiffness=[[2.0]]"]) as st:
        assert UdpGc(st.port, n=1).force([1.0]) == [2.0]  # warm
        before = rss_mb(st)
        mark = st.mark()
        peers = 10_000
        used: set[int] = set()  # the kernel may hand out a source port again: skip those
        while len(used) < peers:
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                s.bind(("127.0.0.1", 0))
                source = s.getsockname()[1]
                if source in used:
                    continue
                used.add(source)
                s.settimeout(10.0)
                s.connect(("127.0.0.1", st.port))
                s.send(b"a")
                assert s.recv(16) == b"b"
                s.send(ids(1, 1, 1, 0, 1, 0, 0, 0, 1, 0, 256))
        st.wait_log(r"\(udp\) started", count=peers, since=mark, timeout=60)
        growth = rss_mb(st) - before
        assert growth < RSS_GROWTH_MB, f"{peers} UDP peers grew the station {growth} MB"
        evicted = st.wait_log(rf"dropped: {MAX_UDP_PEERS} UDP peers are active and it was "
                              r"heard from least recently", count=peers - MAX_UDP_PEERS + 1,
                              since=mark, timeout=60)
        assert len(evicted) == peers - MAX_UDP_PEERS + 1  # the warm-up peer went first
        assert UdpGc(st.port, n=1).force([-2.5]) == [-5.0]  # a new client is served
        assert st.alive()


def test_notices_and_connections_are_bounded() -> None:
    """150 'open' messages (each a log notice) on one connection, then MAX_CONNECTIONS + 1
    connections at once: the log and the connection table stop growing, with a log line."""
    resource = pytest.importorskip("resource")  # POSIX: the descriptors for 513 sockets
    soft, _hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    assert soft >= MAX_CONNECTIONS + 64, soft
    with Station(IDEAL, sets=["specimen.stiffness=[[2.0]]"]) as st:
        client = GcClient(st.port, 1)
        peer = client.peer
        client.sock.sendall(client.msg(1.0) * 150)
        assert client.force([0.5]) == [1.0]
        opens = st.wait_log(rf"{re.escape(peer)}: genericClient: open \(1\) needs no reply",
                            count=MAX_NOTICES)
        st.wait_log(rf"{re.escape(peer)}: more than {MAX_NOTICES} notices; the rest are not "
                    r"logged$")
        assert len([ln for ln in st.log_lines() if "needs no reply" in ln]) == len(opens)
        mark = st.mark()
        socks = [connect(st.port) for _ in range(MAX_CONNECTIONS)]  # with ``client``: one over
        try:
            st.wait_log(rf"refused: {MAX_CONNECTIONS} connections are open already$",
                        since=mark)
            assert client.force([-1.5]) == [-3.0]  # the open ones are served
        finally:
            for sock in socks:
                sock.close()
        st.wait_log(r"closed: peer closed the connection without DIE", count=MAX_CONNECTIONS - 1,
                    since=mark)
        late = GcClient(st.port, 1)  # room again
        assert late.force([2.0]) == [4.0]
        assert st.alive()


# ----------------------------------------------------------------------------- real time


def run_waiting_model(st: Station, args: list[str], out: Path, release: str | None) -> dict:
    """The openseespy model in its own process; once the station logs that its trial waits,
    ``release`` (a console command) brings the hydraulics up.  Returns the model's result."""
    cmd = [PY, str(MODELS), "--port", str(st.port), *args, "--out", str(out)]
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    WATCHDOG.register(proc)
    try:
        if release is not None:
            st.wait_log(r"trial waits: the HSM is off", timeout=60)
            assert st.console_tcp is not None
            console = ConsoleLink.tcp(st.console_tcp)
            assert console.ok(release)[0].startswith("OK HSM high requested")
            console.close()
        _, err = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        kill(proc)
        _, err = proc.communicate()
        pytest.fail(f"the openseespy client hung\n{err[-2000:]}\n{st.describe()}")
    finally:
        kill(proc)
    assert proc.returncode == 0, err[-2000:]
    return json.loads(out.read_text())


@pytest.mark.parametrize("scenario", ["turn-on", "hsm-off"])
def test_realtime_client_waits_for_the_hydraulics(scenario: str, tmp_path: Path) -> None:
    """A static openseespy model whose first trial moves the actuator by 6.6 mm, against
    stations/uniaxial.toml on both clocks while the hydraulics are not up yet: during a 3 s
    turn-on per HSM stage at start-up (``turn-on``: high 6 s after the start, the client
    just waits), or with the HSM off until the console asks for high (``hsm-off``: the same
    on both clocks; without the wait the actuator cannot follow the first trial at all, the
    error detector (5 mm) holds the program and the client never gets its reply).

    Once the hydraulics are up the two clocks differ only in timing: on a shared machine a
    real-time reply can come late ticks after its ramp's end, while the actuator still closes
    its servo lag (about 13 ms at 6.6 mm / 0.25 s, i.e. 0.35 mm, 0.6 % of the 58 mm reached),
    and the sensors (5 µm, 50 N) draw other noise samples.  So the first ten steps must agree
    to 3 % of their peak.  The swivel friction is cut to 1 % (fc 25 N, fs 37.5 N): a LuGre
    swivel that sticks during a stall of the machine moves the measured force by up to 2·fs
    (7.5 kN, 6 mm of the next step), a timing effect with nothing to do with the hydraulics.
    """
    if scenario == "turn-on":
        sets, extra, release = ["hydraulics.turn_on_time=3.0"], [], None
    else:
        sets = ['hydraulics.startup="off"', "hydraulics.turn_on_time=0.5"]
        extra, release = ["--console", "tcp:0"], "hsm high"
    sets += ["ports[0].ramp_time=0.25", "calculated[3].params.fc=0.025",
             "calculated[3].params.fs=0.0375"]
    wait_for = ("listening", "console tcp") if release else ("listening",)
    args = model_args(1, "static-linear", 10, [[1.19]], "--scale", "100")
    results, logs = {}, {}
    for clock in ("fast", "realtime"):
        with Station(UNIAXIAL, "--duration", "60", *extra, clock=clock, sets=sets,
                     wait_for=wait_for) as st:
            results[clock] = run_waiting_model(st, args, tmp_path / f"{clock}.json", release)
            st.wait_log(r"ended the session \(DIE\)")
            logs[clock] = st.log()
    fast, real = results["fast"], results["realtime"]
    assert fast["status"] == real["status"] == 0 and fast["steps"] == real["steps"] == 10
    assert 6.0 < fast["disp"][0][0] < 7.5  # load / k: the first trial really moves 6.6 mm
    for key in ("disp", "force"):
        f = [row[0] for row in fast[key]]
        r = [row[0] for row in real[key]]
        peak = max(abs(v) for v in f)
        worst = max(abs(a - b) for a, b in zip(f, r, strict=True))
        assert worst <= 0.03 * peak, (key, worst / peak, f, r)
    for clock, log in logs.items():
        waits = re.findall(r"\): \S+: trial waits: the HSM is (off|low), not high; trials "
                           r"and replies go on when the station is ready \(HSM high, no "
                           r"interlock\)", log)
        ready = re.findall(r"station ready \(HSM high, no interlock\): trials go on", log)
        if clock == "fast" and scenario == "turn-on":  # up before it reads any client
            assert not waits and not ready, log
        else:
            assert waits and len(ready) == 1, log
            assert log.index("HSM high at tick") < log.index("station ready")
