"""The client's connection to a station's CSI port: one blocking TCP link, no threads.

``Link.call`` sends one request and returns its reply with the events that arrived before
it; every failure (refused connection, lost link, garbled line, timeout) is a CsiException.
The wire format is ``vcontroller.csi.protocol`` (docs/csi-protocol.md).
"""

from __future__ import annotations

import os
import select
import socket
import time
from collections import deque
from typing import Any

from vcontroller.csi import protocol
from vcontroller.csi.errors import CsiException
from vcontroller.csi.protocol import Event, LineBuffer, ProtocolError, Reply

__all__ = ["DEFAULT_HOST", "ENV_ADDRESS", "Link", "ReplyFields", "resolve_address"]

ENV_ADDRESS = "VCONTROLLER_CSI"
DEFAULT_HOST = "127.0.0.1"


class ReplyFields(dict[str, Any]):
    """Reply fields; a missing one is a CsiException naming it, not a KeyError."""

    def __init__(self, op: str, fields: Any) -> None:
        super().__init__(fields)
        self.op = op

    def __missing__(self, key: str) -> Any:
        raise CsiException(f"the station's {self.op} reply lacks {key!r}")


def resolve_address(host: str | None, port: int | None) -> tuple[str, int]:
    env = os.environ.get(ENV_ADDRESS, "").strip()
    env_host, env_port = "", None
    if env:
        h, sep, p = env.rpartition(":")
        if not sep or not p.isdigit() or not 0 < int(p) < 65536:
            raise CsiException(f"{ENV_ADDRESS}={env!r} is not host:port")
        env_host, env_port = h.strip("[]"), int(p)
    final_host = host or env_host or DEFAULT_HOST
    final_port = port if port is not None else (env_port or protocol.DEFAULT_PORT)
    if (
        isinstance(final_port, bool)
        or not isinstance(final_port, int)
        or not 0 < final_port < 65536
    ):
        raise CsiException(f"CSI port must be 1..65535 (got {final_port!r})")
    return final_host, final_port


class Link:
    """One TCP connection speaking the CSI line protocol (blocking, no threads)."""

    def __init__(self, host: str, port: int, timeout: float) -> None:
        self.where = f"{host}:{port}"
        try:
            self.sock = socket.create_connection((host, port), timeout=timeout)
        except OSError as exc:
            raise CsiException(f"cannot connect to the CSI port at {self.where}: {exc}") from None
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.lines = LineBuffer()
        self.inbox: deque[Reply | Event] = deque()
        self.next_id = 1

    def close(self) -> None:
        try:
            self.sock.close()
        except OSError:
            return

    def _receive(self, timeout: float) -> bool:
        """Read what arrives within ``timeout`` s; False when nothing did."""
        ready, _, _ = select.select([self.sock], [], [], max(timeout, 0.0))
        if not ready:
            return False
        try:
            self.sock.settimeout(None)
            data = self.sock.recv(65536)
        except OSError as exc:
            raise CsiException(f"connection to {self.where} failed: {exc}") from None
        if not data:
            raise CsiException(f"the station at {self.where} closed the CSI connection")
        try:
            for line in self.lines.feed(data):
                self.inbox.append(protocol.parse_message(protocol.decode_line(line)))
        except ProtocolError as exc:
            raise CsiException(f"garbled reply from {self.where}: {exc}") from None
        return True

    def request(self, op: str, params: dict[str, Any]) -> tuple[int, bytes]:
        """The next request's id and line; a CsiException, with nothing sent and the link
        intact, when the line would exceed the protocol's limit.
        """
        rid = self.next_id
        try:
            line = protocol.encode_request(rid, op, **params)
        except protocol.MessageTooLarge as exc:
            raise CsiException(
                f"{op}: the request would be {exc.size} bytes, more than the CSI protocol's "
                f"{protocol.MAX_LINE_BYTES}-byte line limit; nothing was sent"
            ) from None
        self.next_id += 1
        return rid, line

    def call(self, rid: int, line: bytes, op: str, timeout: float) -> tuple[Reply, list[Event]]:
        """Send request ``rid`` (its ``line`` from ``request``) and wait for its reply."""
        try:
            self.sock.sendall(line)
        except OSError as exc:
            raise CsiException(f"cannot send to {self.where}: {exc}") from None
        deadline = time.monotonic() + timeout
        events: list[Event] = []
        while True:
            while self.inbox:
                msg = self.inbox.popleft()
                if isinstance(msg, Event):
                    events.append(msg)
                    continue
                if msg.id != rid:
                    raise CsiException(f"reply {msg.id} from {self.where} while waiting for {rid}")
                return msg, events
            left = deadline - time.monotonic()
            if left <= 0.0 or not self._receive(left):
                raise CsiException(f"{op}: no reply from {self.where} within {timeout:g} s")

    def pending_events(self, timeout: float) -> list[Event]:
        """Events already received, or else those arriving within ``timeout`` s."""
        if not self.inbox and self._receive(timeout):
            while self._receive(0.0):
                continue
        events = [m for m in self.inbox if isinstance(m, Event)]
        if any(isinstance(m, Reply) for m in self.inbox):
            raise CsiException(f"unexpected reply from {self.where} with no request pending")
        self.inbox.clear()
        return events

