#!/usr/bin/env python3
"""A minimal genericClient server for benchmarks and for checking the client test scripts.

It has no station and no physics: it answers 10 with K·d (d = the latest trial
displacement), 12/13 with K, 14/15 with zeros, and keeps the connection open after DIE
until the peer closes.  It is the baseline the real station's per-step overhead is
measured against, so the default path is plain struct code on a blocking socket.  It sets
TCP_NODELAY and re-arms TCP_QUICKACK after every recv; without that, the client's
Nagle-delayed back-to-back messages stall about 40 ms each (wire-protocols.md §5.1).
``--session`` routes the same bytes through vcontroller's GenericClientSession instead,
which checks the session against a real openseespy client.

    python tools/null_server.py --port 0 --k-json '[[100,-100],[-100,100]]'

It prints ``LISTENING <port>`` on stdout once it accepts connections (``--port 0`` lets the
OS pick), and a JSON line of message counts when the client has gone.
"""

from __future__ import annotations

import argparse
import json
import socket
import struct
import sys
import time
from collections import Counter
from collections.abc import Callable

TCP_QUICKACK = getattr(socket, "TCP_QUICKACK", None)  # Linux only
UDP_MAX_DATAGRAM = 9126


def _matvec(k: list[list[float]], d: tuple[float, ...]) -> list[float]:
    return [sum(row[j] * d[j] for j in range(len(d))) for row in k]


def _column_major(k: list[list[float]]) -> list[float]:
    n = len(k)
    return [k[i][j] for j in range(n) for i in range(n)]


class _Tcp:
    """Exact-size reads on one accepted TCP connection."""

    def __init__(self, conn: socket.socket) -> None:
        self.conn = conn
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._quickack()

    def _quickack(self) -> None:
        if TCP_QUICKACK is not None:
            self.conn.setsockopt(socket.IPPROTO_TCP, TCP_QUICKACK, 1)

    def recv_exact(self, buf: memoryview) -> bool:
        """Fill ``buf``; False if the peer closed first."""
        got, size = 0, len(buf)
        while got < size:
            n = self.conn.recv_into(buf[got:])
            self._quickack()  # Linux clears it after every ACK decision
            if n == 0:
                return False
            got += n
        return True

    def recv_some(self) -> bytes:
        data = self.conn.recv(65536)
        self._quickack()
        return data

    def send(self, data: bytes) -> None:
        self.conn.sendall(data)


class _Udp:
    """The same interface over UDP_Socket's datagram framing."""

    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        data, self.peer = sock.recvfrom(16)  # the 1-byte 'a' greeting
        if data != b"a":
            raise SystemExit(f"null_server: bad UDP greeting {data!r}")
        sock.sendto(b"b", self.peer)

    def recv_exact(self, buf: memoryview) -> bool:
        got, size = 0, len(buf)
        while got < size:
            chunk = min(UDP_MAX_DATAGRAM, size - got)
            n, _ = self.sock.recvfrom_into(buf[got : got + chunk], chunk)
            if n != chunk:
                raise SystemExit(f"null_server: datagram of {n} bytes, expected {chunk}")
            got += n
        return True

    def recv_some(self) -> bytes:
        return self.sock.recvfrom(65536)[0]

    def send(self, data: bytes) -> None:
        for i in range(0, len(data), UDP_MAX_DATAGRAM):
            self.sock.sendto(data[i : i + UDP_MAX_DATAGRAM], self.peer)


def serve_plain(link: _Tcp | _Udp, k: list[list[float]], counts: Counter[int]) -> None:
    """The benchmark loop: fixed-size reads, struct decode, canned replies."""
    id_buf = bytearray(44)
    if not link.recv_exact(memoryview(id_buf)):
        return
    sizes = struct.unpack("<11i", id_buf)
    n, ds = sizes[0], sizes[10]
    if len(k) != n:
        raise SystemExit(f"null_server: client has {n} DOFs, K is {len(k)}x{len(k)}")
    vec = struct.Struct(f"<{ds}d")
    head = struct.Struct(f"<{1 + n}d")
    k_reply = vec.pack(*_column_major(k), *([0.0] * (ds - n * n)))
    zeros = bytes(8 * ds)
    buf = bytearray(8 * ds)
    view = memoryview(buf)
    d: tuple[float, ...] = (0.0,) * n
    while link.recv_exact(view):
        values = head.unpack_from(buf)
        code = int(values[0])
        counts[code] += 1
        if code == 3:
            d = values[1:]
        elif code == 10:
            q = _matvec(k, d)
            link.send(vec.pack(*q, *([0.0] * (ds - n))))
        elif code in (12, 13):
            link.send(k_reply)
        elif code in (14, 15):
            link.send(zeros)
        elif code == 99:
            return


def serve_session(link: _Tcp | _Udp, k: list[list[float]], counts: Counter[int]) -> None:
    """The same replies, decoded and encoded by vcontroller's GenericClientSession."""
    from vcontroller.ports.base import Commit, Die, Info, Measured, Query, Send, Setup, Trial
    from vcontroller.ports.genericclient import GenericClientSession

    session = GenericClientSession()
    d: tuple[float, ...] = ()
    kinds = {"force": 10, "k_init": 12, "k_tangent": 13, "damp": 14, "mass": 15}
    while True:
        data = link.recv_some()
        if not data:
            return
        for event in session.feed(data):
            if isinstance(event, Setup):
                if event.sizes.ndof != len(k):
                    raise SystemExit("null_server: client DOFs do not match K")
                d = (0.0,) * len(k)
            elif isinstance(event, Trial):
                counts[3] += 1
                d = event.disp or d
            elif isinstance(event, Query):
                counts[kinds.get(event.kind, 0)] += 1
                if event.kind == "force":
                    reply = session.answer(event, measured=Measured(disp=d, force=_matvec(k, d)))
                elif event.kind in ("k_init", "k_tangent"):
                    reply = session.answer(event, matrix=k)
                else:
                    reply = session.answer(event, matrix=None)
                link.send(reply)
            elif isinstance(event, Commit):
                counts[5] += 1
            elif isinstance(event, Die):
                counts[99] += 1
                return
            elif isinstance(event, Send):
                link.send(event.data)
            elif isinstance(event, Info):
                pass


def _drain_until_closed(link: _Tcp | _Udp) -> None:
    """Keep the socket open after DIE until the client closes it (§5.8)."""
    if isinstance(link, _Tcp):
        while link.recv_some():
            pass


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--port", type=int, required=True, help="0 = let the OS choose")
    parser.add_argument("--host", default="127.0.0.1")
    parser.add_argument("--k-json", required=True, help="stiffness matrix, list of rows")
    parser.add_argument("--udp", action="store_true", help="speak UDP_Socket framing")
    parser.add_argument("--session", action="store_true", help="use GenericClientSession")
    parser.add_argument("--timeout", type=float, default=120.0, help="idle timeout, s")
    args = parser.parse_args(argv)
    k = [[float(v) for v in row] for row in json.loads(args.k_json)]
    if not k or any(len(row) != len(k) for row in k):
        parser.error("--k-json must be a square matrix")

    kind = socket.SOCK_DGRAM if args.udp else socket.SOCK_STREAM
    with socket.socket(socket.AF_INET, kind) as listener:
        listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        listener.bind((args.host, args.port))
        if not args.udp:
            listener.listen(1)
        listener.settimeout(args.timeout)
        print(f"LISTENING {listener.getsockname()[1]}", flush=True)
        counts: Counter[int] = Counter()
        serve: Callable[[_Tcp | _Udp, list[list[float]], Counter[int]], None]
        serve = serve_session if args.session else serve_plain
        start = time.perf_counter()
        if args.udp:
            link: _Tcp | _Udp = _Udp(listener)
            serve(link, k, counts)
        else:
            conn, _ = listener.accept()
            with conn:
                conn.settimeout(args.timeout)
                link = _Tcp(conn)
                serve(link, k, counts)
                _drain_until_closed(link)
        wall = time.perf_counter() - start
    result = {"counts": {str(c): counts[c] for c in sorted(counts)}, "wall_s": wall}
    print(json.dumps(result), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
