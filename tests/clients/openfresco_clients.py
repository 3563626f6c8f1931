#!/usr/bin/env python3
"""Python replays of OpenFresco's C++ clients, byte for byte, for servers we cannot test
against real OpenFresco (no OpenFresco build runs here; wire-protocols.md §4).

* ``shadow_site_client``: ShadowExpSite (``expSite ShadowSite``) talking to an ActorExpSite:
  4-byte endianness handshake, ``[1, siteTag, 2.8]`` open (waits for the reply and checks
  the echoed version like the C++ does), ``[2, dataSize]`` + ID(5) + ID(5) setup, then per
  step ``[3, …]`` trial, ``[6]`` DAQ query (reply read), ``[5, …, t]`` commit, and finally
  ``[99, siteTag]`` DIE, waiting for the ``[4, actorTag]`` reply.
* ``generic_tcp_client``: ECGenericTCP (``expControl GenericTCP``): the 11-int ID, one
  16385-byte message per init-file line (0x02, the text, a NUL, then stale bytes from
  earlier lines and uninitialised stack), the initial ``[3, 0…]`` + ``[6]`` measurement,
  then ``[3, …]`` + ``[6]`` per step and ``[99]``.

Both reuse one send buffer and overwrite only what the C++ overwrites, so stale slots (the
trial data inside a ``[6]``, the version left in slot 2 of the setup message, …) look as
they do on the real wire.  Usable as a library or from the command line:

    python tests/clients/openfresco_clients.py shadowsite --port P --steps 50 --ndof 1
    python tests/clients/openfresco_clients.py generictcp --port P --steps 50 --init-file f
"""

from __future__ import annotations

import argparse
import json
import math
import random
import socket
import struct
import sys
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

OF_NETWORK_DATA_SIZE = 256
OPF_VERSION = 2.8  # atof(OPF_VERSION) for "2.8.0 (Build 250501)"
INIT_LINE_BYTES = 16385
OPEN, SETUP, SET_TRIAL, COMMIT, GET_DAQ, DIE = 1.0, 2.0, 3.0, 5.0, 6.0, 99.0
BLOCKS = ("disp", "vel", "accel", "force", "time")


@dataclass
class Step:
    """One trial: block values in OpenFresco's response order; empty blocks are omitted."""

    disp: Sequence[float] = ()
    vel: Sequence[float] = ()
    accel: Sequence[float] = ()
    force: Sequence[float] = ()
    time: float = 0.0

    def block(self, kind: str) -> Sequence[float]:
        return (self.time,) if kind == "time" else getattr(self, kind)


@dataclass
class ShadowSiteResult:
    actor_tag: float
    version: float
    data_size: int
    daq: list[list[float]] = field(default_factory=list)  # sum(size_out) values per step
    die_reply: list[float] = field(default_factory=list)  # [4, actorTag]


@dataclass
class GenericTcpResult:
    initial_daq: list[float]
    daq: list[list[float]] = field(default_factory=list)  # sum(size_daq) values per step


class _Conn:
    """Blocking socket with exact-size reads and a timeout (the C++ clients have none)."""

    def __init__(self, host: str, port: int, timeout: float, no_delay: bool) -> None:
        self.sock = socket.create_connection((host, port), timeout=timeout)
        self.sock.settimeout(timeout)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1 if no_delay else 0)

    def send(self, data: bytes) -> None:
        self.sock.sendall(data)

    def recv_exact(self, size: int) -> bytes:
        buf = bytearray()
        while len(buf) < size:
            chunk = self.sock.recv(size - len(buf))
            if not chunk:
                raise ConnectionError(f"server closed after {len(buf)} of {size} bytes")
            buf += chunk
        return bytes(buf)

    def recv_vector(self, count: int) -> list[float]:
        return list(struct.unpack(f"<{count}d", self.recv_exact(8 * count)))

    def close(self) -> None:
        self.sock.close()


def _vec(values: Sequence[float]) -> bytes:
    return struct.pack(f"<{len(values)}d", *values)


def _assemble(buf: list[float], step: Step, sizes: Sequence[int], start: int = 1) -> None:
    """Vector::Assemble of the non-empty blocks, in order, from ``start``."""
    slot = start
    for kind, size in zip(BLOCKS, sizes, strict=True):
        if size:
            values = step.block(kind)
            if len(values) != size:
                raise ValueError(f"step {kind} has {len(values)} values, sizes say {size}")
            buf[slot : slot + size] = values
            slot += size


def shadow_site_client(
    host: str,
    port: int,
    steps: Iterable[Step],
    *,
    site_tag: int = 1,
    size_trial: Sequence[int] = (1, 0, 0, 0, 1),
    size_out: Sequence[int] = (1, 0, 0, 1, 1),
    data_size: int = OF_NETWORK_DATA_SIZE,
    version: float = OPF_VERSION,
    commit: bool = True,
    timeout: float = 10.0,
) -> ShadowSiteResult:
    """Replay ShadowExpSite (ShadowExpSite.cpp); returns the DAQ replies, one per step."""
    conn = _Conn(host, port, timeout, no_delay=False)  # -noDelay is off by default
    try:
        conn.send(struct.pack("<i", 1))  # TCP_Socket checkEndianness probe
        (peer,) = struct.unpack("<i", conn.recv_exact(4))
        if peer != 1:
            raise ConnectionError(f"endianness reply {peer}, expected 1")

        send = [0.0] * OF_NETWORK_DATA_SIZE  # sendV, reused for the whole session
        send[0], send[1], send[2] = OPEN, float(site_tag), version
        conn.send(_vec(send))
        reply = conn.recv_vector(OF_NETWORK_DATA_SIZE)
        if reply[2] != version:  # the C++ client exit()s here
            raise ConnectionError(f"version mismatch: ours {version}, actor's {reply[2]}")

        n_trial, n_out = sum(size_trial), sum(size_out)
        ds = max(data_size, 1 + n_trial, n_out)  # ShadowExpSite::setSize
        send[0], send[1] = SETUP, float(ds)  # slot 2 still holds the version
        conn.send(_vec(send) + struct.pack("<5i", *size_trial) + struct.pack("<5i", *size_out))
        send = [0.0] * ds  # resize: the next message zeroes it anyway

        result = ShadowSiteResult(actor_tag=reply[1], version=reply[2], data_size=ds)
        time_slot = 1 + sum(size_trial[:4])
        for step in steps:
            send = [0.0] * ds  # setTrialResponse: sendV.Zero(), Assemble, slot 0 = 3
            _assemble(send, step, size_trial)
            send[0] = SET_TRIAL
            conn.send(_vec(send))
            send[0] = GET_DAQ  # checkDaqResponse: trial data stays in the buffer
            conn.send(_vec(send))
            result.daq.append(conn.recv_vector(ds)[:n_out])
            if commit:
                if size_trial[4]:
                    send[time_slot] = step.time
                send[0] = COMMIT
                conn.send(_vec(send))
        send[0], send[1] = DIE, float(site_tag)  # destructor: send and wait for the reply
        conn.send(_vec(send))
        result.die_reply = conn.recv_vector(ds)[:2]
        return result
    finally:
        conn.close()


def generic_tcp_client(
    host: str,
    port: int,
    steps: Iterable[Step],
    *,
    size_ctrl: Sequence[int] = (1, 0, 0, 0, 0),
    size_daq: Sequence[int] = (1, 0, 0, 1, 0),
    init_lines: Iterable[str] = (),
    seed: int = 1,
    timeout: float = 10.0,
) -> GenericTcpResult:
    """Replay ECGenericTCP (ECGenericTCP.cpp) after 'Enter'; returns the DAQ replies."""
    ds = OF_NETWORK_DATA_SIZE  # fixed in ECGenericTCP
    n_daq = sum(size_daq)
    conn = _Conn(host, port, timeout, no_delay=False)
    try:
        conn.send(struct.pack("<11i", *size_ctrl, *size_daq, ds))
        rng = random.Random(seed)
        line_buf = bytearray(rng.randbytes(INIT_LINE_BYTES))  # uninitialised stack array
        line_buf[0] = int(SETUP)
        for line in init_lines:
            raw = line.encode()
            if len(raw) >= INIT_LINE_BYTES - 1 or b"\n" in raw:
                raise ValueError("init-file lines must be single lines under 16384 bytes")
            line_buf[1 : 2 + len(raw)] = raw + b"\x00"  # getline: text and NUL, rest stale
            conn.send(bytes(line_buf))

        send = [0.0] * ds  # sData, zeroed in the constructor, reused throughout
        send[0] = SET_TRIAL  # the initial control() + acquire() after 'Enter'
        conn.send(_vec(send))
        send[0] = GET_DAQ
        conn.send(_vec(send))
        result = GenericTcpResult(initial_daq=conn.recv_vector(ds)[:n_daq])
        for step in steps:
            _assemble(send, step, size_ctrl)  # setTrialResponse copies into sData views
            send[0] = SET_TRIAL
            conn.send(_vec(send))
            send[0] = GET_DAQ  # getDaqResponse -> acquire()
            conn.send(_vec(send))
            result.daq.append(conn.recv_vector(ds)[:n_daq])
        send[0] = DIE  # destructor
        conn.send(_vec(send))
        return result
    finally:
        conn.close()


def sine_steps(count: int, sizes: Sequence[int], amplitude: float = 0.01) -> list[Step]:
    """A sine displacement history for the command line (vel/accel/force follow it)."""
    n = max(sizes[:4]) if any(sizes[:4]) else 0
    steps = []
    for i in range(1, count + 1):
        t = 0.01 * i
        phase = [2 * math.pi * t / 0.8 + 0.3 * j for j in range(n)]
        steps.append(
            Step(
                disp=[amplitude * math.sin(p) for p in phase][: sizes[0]],
                vel=[amplitude * math.cos(p) for p in phase][: sizes[1]],
                accel=[-amplitude * math.sin(p) for p in phase][: sizes[2]],
                force=[0.0] * sizes[3],
                time=t,
            )
        )
    return steps


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("protocol", choices=("shadowsite", "generictcp"))
    parser.add_argument("--port", type=int, required=True)
    parser.add_argument("--host", default="127.0.0.1")
    parser.add_argument("--steps", type=int, default=50)
    parser.add_argument("--ndof", type=int, default=1)
    parser.add_argument("--site-tag", type=int, default=1)
    parser.add_argument("--data-size", type=int, default=OF_NETWORK_DATA_SIZE)
    parser.add_argument("--init-file", type=Path, help="GenericTCP -initFile")
    parser.add_argument("--timeout", type=float, default=10.0)
    parser.add_argument("--out", type=Path, help="write the result JSON here, not stdout")
    args = parser.parse_args(argv)
    n = args.ndof
    if args.protocol == "shadowsite":
        size_trial, size_out = (n, n, n, 0, 1), (n, n, n, n, 1)  # an expElement's sizes
        site = shadow_site_client(
            args.host,
            args.port,
            sine_steps(args.steps, size_trial),
            site_tag=args.site_tag,
            size_trial=size_trial,
            size_out=size_out,
            data_size=args.data_size,
            timeout=args.timeout,
        )
        out: dict[str, object] = {
            "actor_tag": site.actor_tag,
            "version": site.version,
            "data_size": site.data_size,
            "daq": site.daq,
            "die_reply": site.die_reply,
        }
    else:
        size_ctrl, size_daq = (n, 0, 0, 0, 0), (n, 0, 0, n, 0)  # -ctrlModes 1 0 0 0 0 ...
        lines = args.init_file.read_text().splitlines() if args.init_file else []
        tcp = generic_tcp_client(
            args.host,
            args.port,
            sine_steps(args.steps, size_ctrl),
            size_ctrl=size_ctrl,
            size_daq=size_daq,
            init_lines=lines,
            timeout=args.timeout,
        )
        out = {"initial_daq": tcp.initial_daq, "daq": tcp.daq}
    text = json.dumps(out)
    if args.out:
        args.out.write_text(text)
    else:
        print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
