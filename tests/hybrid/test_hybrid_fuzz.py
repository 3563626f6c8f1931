"""issue #4 §5: fuzz every protocol against the live station.

For each port protocol (genericClient over TCP and UDP, ShadowSite, GenericTCP, CSI) a real
station (stations/ideal.toml on the fast clock, served in the test process by
``Station.serve``, docs/python-api.md) gets a few hundred seeded
random streams on many connections, ten at a time with their chunks interleaved: valid
sessions with random mutations (bit flips, inserted/deleted/replaced bytes, truncation,
whole slots replaced by odd doubles), random junk behind a plausible prefix, and valid
sessions with random values.  Afterwards the station must still be running, every TCP
connection must have been closed with a log line naming its peer, and a valid client must get
exact answers (displacement = target, force = K·d).
"""

from __future__ import annotations

import contextlib
import json
import math
import random
import re
import socket
import struct
from collections.abc import Callable
from pathlib import Path

from hybrid_helpers import (
    IDEAL,
    GcClient,
    InProcessStation,
    UdpGc,
    ids,
    local_peer,
    matvec,
    mtscs,
    ramp_to,
    vector,
)
from openfresco_clients import (
    INIT_LINE_BYTES,
    generic_tcp_client,
    shadow_site_client,
    sine_steps,
)

from vcontroller.csi import Configuration, CsiFactory

K = [[3.0, -1.5], [0.5, 2.0]]
CONNECTIONS = 200  # per protocol
BATCH = 10  # connections open at once
SPECIALS = [
    0.0,
    -0.0,
    1.0,
    -1.0,
    3.0,
    10.0,
    13.0,
    99.0,
    1e-300,
    1e300,
    math.nan,
    math.inf,
    -math.inf,
    2.5,
    4.1,
    65535.0,
    1 << 31,
    -(1 << 31),
]


def value(rng: random.Random) -> float:
    """A slot value: mostly ordinary displacements, sometimes something nasty."""
    r = rng.random()
    if r < 0.75:
        return rng.uniform(-50.0, 50.0)
    if r < 0.9:
        return rng.choice(SPECIALS)
    return struct.unpack("<d", rng.randbytes(8))[0]


def mutate(rng: random.Random, data: bytes) -> bytes:
    buf = bytearray(data)
    for _ in range(rng.randint(1, 4)):
        if not buf:
            buf += rng.randbytes(rng.randint(1, 64))
            continue
        i = rng.randrange(len(buf))
        op = rng.choice(["flip", "set", "insert", "delete", "truncate", "slot", "splice"])
        if op == "flip":
            buf[i] ^= 1 << rng.randrange(8)
        elif op == "set":
            buf[i] = rng.randrange(256)
        elif op == "insert":
            buf[i:i] = rng.randbytes(rng.randint(1, 16))
        elif op == "delete":
            del buf[i : i + rng.randint(1, 16)]
        elif op == "truncate":
            del buf[i:]
        elif op == "slot" and len(buf) >= 8:
            j = min(i // 8 * 8, len(buf) - 8)
            struct.pack_into("<d", buf, j, rng.choice(SPECIALS))
        elif op == "splice":
            j = rng.randrange(len(buf))
            buf[i:i] = buf[j : j + rng.randint(1, 300)]
    return bytes(buf)


# ----------------------------------------------------------------------------- valid streams


def gc_stream(rng: random.Random) -> bytes:
    n = 2
    ds = rng.choice([256, 16, 9, 64])
    out = [ids(n, n, n, 0, 1, 0, 0, 0, n, 0, ds)]
    for _ in range(rng.randint(0, 12)):
        code = rng.choice([1, 2, 3, 3, 3, 4, 5, 6, 7, 8, 9, 10, 10, 11, 12, 13, 14, 15])
        out.append(vector((float(code), *(value(rng) for _ in range(3 * n + 1))), ds))
    if rng.random() < 0.5:
        out.append(vector((99.0,), ds))
    return b"".join(out)


def shadow_stream(rng: random.Random) -> bytes:
    n = 2
    size_trial = (n, rng.choice([0, n]), rng.choice([0, n]), 0, 1)
    size_out = (n, rng.choice([0, n]), 0, n, rng.choice([0, 1]))
    ds = max(1 + sum(size_trial), sum(size_out)) + rng.randint(0, 4)
    out = [struct.pack("<i", 1), vector((1.0, 3.0, 2.8)), vector((2.0, float(ds), 2.8))]
    out += [ids(*size_trial), ids(*size_out)]
    for _ in range(rng.randint(0, 10)):
        code = rng.choice([3, 3, 5, 6, 6])
        out.append(vector((float(code), *(value(rng) for _ in range(sum(size_trial)))), ds))
    if rng.random() < 0.5:
        out.append(vector((99.0, 3.0), ds))
    return b"".join(out)


def generic_tcp_stream(rng: random.Random) -> bytes:
    n = 2
    ctrl = (n, rng.choice([0, n]), 0, 0, rng.choice([0, 1]))
    daq = (n, 0, 0, n, 0)
    out = [ids(*ctrl, *daq, 256)]
    line = bytearray(rng.randbytes(INIT_LINE_BYTES))
    line[0] = 2
    for _ in range(rng.randint(0, 2)):
        text = bytes(rng.randrange(1, 256) for _ in range(rng.randint(0, 40)))
        line[1 : 2 + len(text)] = text + b"\0"
        out.append(bytes(line))
    for _ in range(rng.randint(0, 8)):
        code = rng.choice([3, 3, 5, 6, 6])
        out.append(vector((float(code), *(value(rng) for _ in range(sum(ctrl))))))
    if rng.random() < 0.5:
        out.append(vector((99.0,)))
    return b"".join(out)


def csi_stream(rng: random.Random, config: dict) -> bytes:
    ops: list[dict] = [{"op": "hello", "protocol": "vcontroller-csi", "version": 1}]
    pool = [
        {"op": "loadConfiguration", "configuration": config},
        {"op": "startHardware"},
        {"op": "startTest"},
        {"op": "stopTest"},
        {"op": "getState"},
        {"op": "getSignals"},
        {"op": "getControlChannels"},
        {"op": "resetTime"},
        {"op": "acquireFeedback", "rampId": -1},
        {"op": "rampStatus", "rampId": 1},
        {"op": "runRamp", "rampTime": 0.01, "values": [1.0], "wait": True},
        {"op": "runRamp", "rampTime": 0.0, "values": [2.0], "wait": False},
        {"op": "runProfile", "deltaT": 0.01, "points": [[1.0], [2.0]], "wait": True},
        {"op": "acquireFeedback", "rampId": 1},
    ]
    for _ in range(rng.randint(1, 10)):
        op = dict(rng.choice(pool))
        if "values" in op and rng.random() < 0.5:
            op["values"] = [rng.uniform(-50.0, 50.0) for _ in range(rng.randint(0, 2))]
        ops.append(op)
    lines = []
    for i, op in enumerate(ops):
        lines.append(json.dumps({"id": i, **op}).encode() + b"\n")
    return b"".join(lines)


def junk(rng: random.Random, prefixes: list[bytes]) -> bytes:
    return rng.choice(prefixes) + rng.randbytes(rng.randint(0, 3000))


def make_streams(seed: int, valid: Callable[[random.Random], bytes], prefixes: list[bytes]):
    """CONNECTIONS streams: 60 % mutated valid, 20 % valid (random values), 20 % junk."""
    rng = random.Random(seed)
    streams = []
    for _ in range(CONNECTIONS):
        r = rng.random()
        if r < 0.6:
            streams.append(mutate(rng, valid(rng)))
        elif r < 0.8:
            streams.append(valid(rng))
        else:
            streams.append(junk(rng, prefixes))
    return rng, streams


def chunks(rng: random.Random, data: bytes) -> list[bytes]:
    out, pos = [], 0
    while pos < len(data):
        size = rng.choice([1, 7, 44, 100, 2048, 5000, 1 << 16])
        out.append(data[pos : pos + size])
        pos += size
    return out


def fuzz_tcp(
    station: InProcessStation, port: int, rng: random.Random, streams: list[bytes]
) -> None:
    """Send every stream on its own connection, BATCH at a time, interleaved; half-close
    (or hang up); drain; then every peer must have a 'closed:' log line."""
    mark = station.mark()
    peers: list[str] = []
    for b in range(0, len(streams), BATCH):
        socks = [
            socket.create_connection(("127.0.0.1", port), timeout=30.0)
            for _ in streams[b : b + BATCH]
        ]
        peers += [local_peer(s) for s in socks]
        pending = [chunks(rng, data) for data in streams[b : b + BATCH]]
        while any(pending):
            for sock, parts in zip(socks, pending, strict=True):
                if parts:
                    with contextlib.suppress(ConnectionError):  # the station closed it
                        sock.sendall(parts.pop(0))
        for sock in socks:
            if rng.random() < 0.5:
                try:
                    sock.shutdown(socket.SHUT_WR)
                except OSError:  # ENOTCONN: the station has closed it already
                    pass
                else:
                    with contextlib.suppress(ConnectionError):
                        while sock.recv(1 << 16):  # replies until the station closes it
                            pass
            sock.close()
    assert station.alive(), station.describe()
    station.wait_log(r"closed: ", count=len(peers), since=mark, timeout=60.0)
    log = "\n".join(station.log_lines()[mark:])
    for peer in peers:
        assert re.search(rf"\): {re.escape(peer)} closed: \S", log), peer


def ideal(protocol: str, *args: str) -> InProcessStation:
    return InProcessStation(
        IDEAL, "--protocol", protocol, *args, sets=[f"specimen.stiffness={json.dumps(K)}"]
    )


def test_fuzz_genericclient_tcp() -> None:
    prefixes = [b"", ids(2, 2, 2, 0, 1, 0, 0, 0, 2, 0, 256)]
    rng, streams = make_streams(11, gc_stream, prefixes)
    with ideal("genericclient") as st:
        fuzz_tcp(st, st.port, rng, streams)
        good = GcClient(st.port, 2)
        for d in ([1.0, -2.0], [0.0, 0.0], [-33.25, 4.5]):
            assert good.force(d) == matvec(K, d)
            assert good.stiffness() == K
            assert list(good.query(14.0)[:4]) == [0.0] * 4  # C = 0
        good.die()
        good.close()
        st.wait_log(r"closed: peer closed the connection after DIE;")
        assert st.alive()


def test_fuzz_genericclient_udp() -> None:
    rng, streams = make_streams(12, gc_stream, [b"", b"a"])
    with ideal("genericclient", "--udp") as st:
        mark = st.mark()
        for b in range(0, len(streams), BATCH):
            socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(BATCH)]
            try:
                for sock, data in zip(socks, streams[b : b + BATCH], strict=True):
                    sock.connect(("127.0.0.1", st.port))
                    grams = [b"a"] if rng.random() < 0.8 else []
                    sizes = [44, 2048, 128, 72, 512, 7, 2000]
                    pos = 0
                    while pos < len(data):
                        size = rng.choice(sizes)
                        grams.append(data[pos : pos + size])
                        pos += size
                    for gram in grams:
                        sock.send(gram)
            finally:
                for sock in socks:
                    sock.close()
        assert st.alive(), st.describe()
        st.wait_log(r"\(udp\) started", since=mark)
        good = UdpGc(st.port)
        for d in ([1.0, -2.0], [0.0, 0.0], [-33.25, 4.5]):
            assert good.force(d) == matvec(K, d)
        assert st.alive()


def test_fuzz_shadowsite() -> None:
    prefixes = [b"", struct.pack("<i", 1), struct.pack("<i", 1) + vector((1.0, 3.0, 2.8))]
    rng, streams = make_streams(13, shadow_stream, prefixes)
    with ideal("shadowsite") as st:
        fuzz_tcp(st, st.port, rng, streams)
        n = 2
        steps = sine_steps(20, (n, n, n, 0, 1), amplitude=5.0)
        site = shadow_site_client(
            "127.0.0.1",
            st.port,
            steps,
            size_trial=(n, n, n, 0, 1),
            size_out=(n, 0, 0, n, 0),
            timeout=30.0,
        )
        assert site.daq == [[*s.disp, *matvec(K, s.disp)] for s in steps]
        assert site.die_reply == [4.0, 1.0]
        assert st.alive()


def test_fuzz_generictcp() -> None:
    prefixes = [
        b"",
        ids(2, 0, 0, 0, 0, 2, 0, 0, 2, 0, 256),
        ids(2, 0, 0, 0, 0, 2, 0, 0, 2, 0, 256) + b"\x02",
    ]
    rng, streams = make_streams(14, generic_tcp_stream, prefixes)
    with ideal("generictcp") as st:
        fuzz_tcp(st, st.port, rng, streams)
        steps = sine_steps(20, (2, 0, 0, 0, 0), amplitude=5.0)
        res = generic_tcp_client(
            "127.0.0.1",
            st.port,
            steps,
            size_ctrl=(2, 0, 0, 0, 0),
            size_daq=(2, 0, 0, 2, 0),
            init_lines=["x"],
            timeout=30.0,
        )
        assert res.daq == [[*s.disp, *matvec(K, s.disp)] for s in steps]
        assert st.alive()


def test_fuzz_csi(tmp_path: Path) -> None:
    cfg_path = mtscs(tmp_path / "dof1.mtscs", 1)
    config = Configuration()
    config.load(cfg_path)
    rng, streams = make_streams(
        15, lambda r: csi_stream(r, config.toDict()), [b"", b"{", b'{"id": 1, "op": "hello"}\n']
    )
    with ideal("csi") as st:
        fuzz_tcp(st, st.port, rng, streams)
        with CsiFactory.newController(port=st.port, timeout=30.0) as ctl:
            ctl.loadConfiguration(cfg_path)
            ctl.startHardware()  # a fuzz client may have switched the hydraulics off
            ctl.startTest()
            for target in (1.0, -2.5, 17.125):
                assert ctl.acquireFeedback(ramp_to(ctl, [target])) == [target, 3.0 * target]
                assert ctl.acquireFeedback(-1) == [target, 3.0 * target]
            ctl.stopTest()
            ctl.stopHardware()
            ctl.reset()
        assert st.alive()
