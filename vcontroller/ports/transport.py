"""Non-blocking sockets for the station's ports, serviced between ticks by one selector.

The loop process is single-threaded: every socket here is non-blocking and is handled by the
``Hub``'s selector when the runner calls ``Hub.service(timeout)``.  TCP connections get
TCP_NODELAY and have TCP_QUICKACK re-armed after every receive: OpenSees clients send two small
messages back to back with Nagle on, and without an immediate ACK each step stalls 40 ms
(wire-protocols.md §5.1).  Ports bind to 127.0.0.1 unless told otherwise.
"""

from __future__ import annotations

import contextlib
import errno
import selectors
import socket
import sys
from collections.abc import Callable

RECV_BYTES = 1 << 16
MAX_PENDING_OUT = 16 << 20  # a client that stops reading its replies is dropped past this
_QUICKACK = getattr(socket, "TCP_QUICKACK", None)


def log_stderr(message: str) -> None:
    sys.stderr.write(f"vcontroller: {message}\n")


def peer_text(addr) -> str:
    if isinstance(addr, tuple) and len(addr) >= 2:
        host, port = addr[0], addr[1]
        return f"[{host}]:{port}" if ":" in str(host) else f"{host}:{port}"
    return str(addr)


def quickack(sock: socket.socket) -> None:
    """Re-arm TCP_QUICKACK (Linux clears it after each ACK it sends)."""
    if _QUICKACK is not None:
        with contextlib.suppress(OSError):
            sock.setsockopt(socket.IPPROTO_TCP, _QUICKACK, 1)


def tcp_listener(bind: str, port: int, backlog: int = 128) -> socket.socket:
    family = socket.AF_INET6 if ":" in bind else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.bind((bind, port))
    sock.listen(backlog)
    sock.setblocking(False)
    return sock


def udp_socket(bind: str, port: int) -> socket.socket:
    family = socket.AF_INET6 if ":" in bind else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.bind((bind, port))
    sock.setblocking(False)
    return sock


class Hub:
    """One selector for every port; the runner's single service."""

    def __init__(self, log: Callable[[str], None] | None = None):
        self.selector = selectors.DefaultSelector()
        self.log = log or log_stderr
        self.pollers: list[Callable[[], bool]] = []  # called every cycle; True = work pending
        self.closers: list[Callable[[], None]] = []

    def register(self, fileobj, events: int, handler: Callable[[int], None]) -> None:
        self.selector.register(fileobj, events, handler)

    def modify(self, fileobj, events: int, handler: Callable[[int], None]) -> None:
        self.selector.modify(fileobj, events, handler)

    def unregister(self, fileobj) -> None:
        with contextlib.suppress(KeyError, ValueError):
            self.selector.unregister(fileobj)

    def service(self, timeout: float) -> None:
        """Answer what is ready; wait up to ``timeout`` s for network activity."""
        busy = False
        for poll in self.pollers:
            busy |= poll()
        try:
            ready = self.selector.select(0.0 if busy else timeout)
        except InterruptedError:
            ready = []
        for key, mask in ready:
            key.data(mask)
        if ready:
            for poll in self.pollers:
                poll()

    def close(self) -> None:
        for close in self.closers:
            with contextlib.suppress(OSError):
                close()
        self.selector.close()


class TcpConnection:
    """A non-blocking TCP connection with an output buffer; the owner decides what bytes mean."""

    def __init__(self, hub: Hub, sock: socket.socket, addr, label: str,
                 on_data: Callable[[TcpConnection, bytes], None],
                 on_close: Callable[[TcpConnection, str], None]):
        self.hub = hub
        self.sock = sock
        self.peer = peer_text(addr)
        self.label = label
        self.on_data = on_data
        self.on_close = on_close
        self.out = bytearray()
        self.closed = False
        self.writing = False
        sock.setblocking(False)
        with contextlib.suppress(OSError):
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        quickack(sock)
        hub.register(sock, selectors.EVENT_READ, self._ready)

    def _ready(self, mask: int) -> None:
        if mask & selectors.EVENT_WRITE:
            self.flush()
        if mask & selectors.EVENT_READ and not self.closed:
            self._read()

    def _read(self) -> None:
        try:
            data = self.sock.recv(RECV_BYTES)
        except (BlockingIOError, InterruptedError):
            return
        except OSError as exc:
            self.close(f"receive failed: {exc.strerror or exc}")
            return
        quickack(self.sock)
        if not data:
            self.close("peer closed the connection")
            return
        self.on_data(self, data)

    def send(self, data: bytes) -> None:
        if self.closed or not data:
            return
        self.out += data
        if len(self.out) > MAX_PENDING_OUT:
            self.close(f"client is not reading its replies ({len(self.out)} bytes queued)")
            return
        self.flush()

    def flush(self) -> None:
        while self.out and not self.closed:
            try:
                n = self.sock.send(self.out)
            except (BlockingIOError, InterruptedError):
                n = 0
            except OSError as exc:
                if exc.errno in (errno.EPIPE, errno.ECONNRESET):
                    self.close("peer went away while we were sending")
                else:
                    self.close(f"send failed: {exc.strerror or exc}")
                return
            if n == 0:
                break
            del self.out[:n]
        want = bool(self.out)
        if want != self.writing and not self.closed:
            self.writing = want
            events = selectors.EVENT_READ | (selectors.EVENT_WRITE if want else 0)
            self.hub.modify(self.sock, events, self._ready)

    def close(self, reason: str) -> None:
        if self.closed:
            return
        self.closed = True
        self.hub.unregister(self.sock)
        with contextlib.suppress(OSError):
            self.sock.close()
        self.on_close(self, reason)


class TcpListener:
    """Accepts connections and hands each to ``on_accept``."""

    def __init__(self, hub: Hub, bind: str, port: int, label: str,
                 on_accept: Callable[[socket.socket, object], None]):
        self.hub = hub
        self.sock = tcp_listener(bind, port)
        self.port = self.sock.getsockname()[1]
        self.label = label
        self.on_accept = on_accept
        hub.register(self.sock, selectors.EVENT_READ, self._ready)
        hub.closers.append(self.close)

    def _ready(self, mask: int) -> None:
        for _ in range(64):  # accept what is waiting, a bounded amount per cycle
            try:
                sock, addr = self.sock.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:
                self.hub.log(f"{self.label}: accept failed: {exc.strerror or exc}")
                return
            self.on_accept(sock, addr)

    def close(self) -> None:
        self.hub.unregister(self.sock)
        self.sock.close()
