"""A thread-free select-loop CSI port for the tests: SimStation + CsiService on 127.0.0.1.

Run as a separate process (``python csi_server.py``).  It prints ``PORT <n>`` once
listening, advances simulated time by ``--dt`` every loop cycle and serves until stdin
closes.  Control lines on stdin (each answered with ``ok`` on stdout, so the test knows it
happened): ``trip <cause>``, ``clear``, ``temperature <deg C>``, ``calls`` (prints the
station calls as JSON), ``pause`` / ``resume`` (stop and restart simulated time, so a test
can hold a ramp mid-way without racing the wall clock), ``deferred`` (prints how many
connections wait for a deferred reply), ``quit``.  The real port server replaces this in
integration tests.  It imports the ``vcontroller`` of the tree it lives in, whatever the
environment has installed.
"""

from __future__ import annotations

import argparse
import json
import os
import select
import socket
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from csi_sim_station import SimStation

from vcontroller.ports.base import ProtocolError
from vcontroller.ports.csi import CsiService, CsiSession


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--dt", type=float, default=0.001, help="simulated s per loop cycle")
    ap.add_argument("--hsm-delay", type=float, default=0.005)
    args = ap.parse_args()

    station = SimStation(hsm_delay=args.hsm_delay)
    service = CsiService(station)
    listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    listener.bind(("127.0.0.1", 0))
    listener.listen(8)
    print(f"PORT {listener.getsockname()[1]}", flush=True)

    conns: dict[int, tuple[socket.socket, CsiSession]] = {}
    stdin_fd = sys.stdin.fileno()
    stdin_buf = b""
    paused = False

    def close(cid: int) -> None:
        sock, _ = conns.pop(cid)
        sock.close()
        service.drop(cid)

    def send(cid: int, data: bytes) -> None:
        if cid in conns:
            try:
                conns[cid][0].sendall(data)
            except OSError:
                close(cid)

    while True:
        socks = [listener, *(s for s, _ in conns.values())]
        readable, _, _ = select.select([*socks, stdin_fd], [], [], 0.0005)
        for r in readable:
            if r is listener:
                sock, _ = listener.accept()
                sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                conns[sock.fileno()] = (sock, CsiSession())
            elif r == stdin_fd:
                chunk = os.read(stdin_fd, 4096)
                if not chunk:
                    return 0
                stdin_buf += chunk
                while b"\n" in stdin_buf:
                    line, stdin_buf = stdin_buf.split(b"\n", 1)
                    cmd, _, arg = line.decode().strip().partition(" ")
                    if cmd == "quit":
                        print("ok", flush=True)
                        return 0
                    if cmd == "trip":
                        station.trip(arg or "E-stop")
                    elif cmd == "clear":
                        station.clear()
                    elif cmd == "temperature":
                        station.temperature_c = float(arg)
                    elif cmd == "calls":
                        print(json.dumps(station.calls), flush=True)
                    elif cmd in ("pause", "resume"):
                        paused = cmd == "pause"
                    elif cmd == "deferred":
                        print(service.deferred(), flush=True)
                    print("ok", flush=True)
            else:
                cid = r.fileno()
                sock, session = conns[cid]
                try:
                    data = sock.recv(65536)
                except OSError:
                    data = b""
                if not data:
                    close(cid)
                    continue
                try:
                    requests = session.feed(data)
                except ProtocolError as exc:
                    print(f"protocol error on {cid}: {exc}", file=sys.stderr, flush=True)
                    close(cid)
                    continue
                for req in requests:
                    out = service.handle(cid, req)
                    if out is not None:
                        send(cid, out)
        if not paused:
            station.tick(args.dt)
        for cid, out in service.poll():
            send(cid, out)


if __name__ == "__main__":
    sys.exit(main())
