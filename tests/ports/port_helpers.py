"""Shared helpers for the port-session tests: byte builders, a fake specimen, and a threaded
TCP server that drives one sans-IO session (no openseespy in this process, so threads are
safe here; openseespy clients always run in subprocesses).

A plain module rather than conftest.py, so that ``from port_helpers import …`` cannot pick up
another directory's conftest."""

from __future__ import annotations

import socket
import struct
import threading
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from vcontroller.ports.base import (
    Commit,
    Die,
    Event,
    Info,
    Measured,
    Query,
    Send,
    Session,
    Setup,
    Trial,
)

REPO = Path(__file__).resolve().parents[2]
CLIENTS = REPO / "tests" / "clients"


def ids(*values: int) -> bytes:
    """An OpenSees ID: int32 LE."""
    return struct.pack(f"<{len(values)}i", *values)


def vector(values: Sequence[float], size: int = 256) -> bytes:
    """A Vector of ``size`` float64 LE, ``values`` from slot 0, zero-padded."""
    return struct.pack(f"<{len(values)}d", *values) + bytes(8 * (size - len(values)))


def doubles(data: bytes) -> tuple[float, ...]:
    return struct.unpack(f"<{len(data) // 8}d", data)


def feed_bytewise(session: Session, data: bytes) -> list[Event]:
    """Feed one byte per call, checking ``buffered`` grows, and drains as units complete."""
    events: list[Event] = []
    for i in range(len(data)):
        before = session.buffered
        got = session.feed(data[i : i + 1])
        if got:
            assert session.buffered == 0
        else:  # still filling a unit, or a unit without events (ShadowSite setup) just ended
            assert session.buffered in (0, before + 1)
        events.extend(got)
    return events


def feed_chunks(session: Session, data: bytes, sizes: Iterable[int]) -> list[Event]:
    events: list[Event] = []
    pos = 0
    for size in sizes:
        events.extend(session.feed(data[pos : pos + size]))
        pos += size
    events.extend(session.feed(data[pos:]))
    return events


def matvec(k: Sequence[Sequence[float]], d: Sequence[float]) -> list[float]:
    return [sum(row[j] * d[j] for j in range(len(d))) for row in k]


@dataclass
class Specimen:
    """A linear elastic specimen: measures what it was told, resists with K·d."""

    k: Sequence[Sequence[float]]
    last: Trial = field(default_factory=Trial)

    def measured(self) -> Measured:
        n = len(self.k)
        d = self.last.disp or (0.0,) * n
        return Measured(
            disp=d,
            force=matvec(self.k, d),
            vel=self.last.vel or (),
            accel=self.last.accel or (),
            time=self.last.time or 0.0,
        )


@dataclass
class SessionServer:
    """One-connection TCP server around a session, run in a thread for the replay clients."""

    session: Session
    specimen: Specimen
    events: list[Event] = field(default_factory=list)
    error: BaseException | None = None
    port: int = 0

    def __post_init__(self) -> None:
        self._listener = socket.create_server(("127.0.0.1", 0))
        self._listener.settimeout(10.0)
        self.port = self._listener.getsockname()[1]
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        try:
            conn, _ = self._listener.accept()
            with conn:
                conn.settimeout(10.0)
                while data := conn.recv(65536):
                    for event in self.session.feed(data):
                        self.events.append(event)
                        reply = self._handle(event)
                        if reply:
                            conn.sendall(reply)
        except BaseException as exc:  # reported by join()
            self.error = exc
        finally:
            self._listener.close()

    def _handle(self, event: Event) -> bytes:
        if isinstance(event, Send):
            return event.data
        if isinstance(event, Trial):
            self.specimen.last = event
        elif isinstance(event, Query):
            return self.session.answer(event, measured=self.specimen.measured())
        elif isinstance(event, Setup | Commit | Info | Die):
            pass
        return b""

    def join(self) -> list[Event]:
        self._thread.join(15.0)
        assert not self._thread.is_alive(), "session server did not finish"
        if self.error is not None:
            raise self.error
        return self.events


__all__ = [
    "CLIENTS",
    "REPO",
    "SessionServer",
    "Specimen",
    "doubles",
    "feed_bytewise",
    "feed_chunks",
    "ids",
    "matvec",
    "vector",
]
