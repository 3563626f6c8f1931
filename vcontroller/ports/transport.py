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
import select
import selectors
import socket
from collections.abc import Callable

from vcontroller.log import log_stderr

__all__ = [
    "MAX_PENDING_OUT",
    "Hub",
    "InProcessConnection",
    "PortInUseError",
    "TcpConnection",
    "TcpListener",
    "log_stderr",
    "peer_text",
    "quickack",
    "tcp_listener",
    "udp_socket",
]

RECV_BYTES = 1 << 16
MAX_PENDING_OUT = 16 << 20  # a client that stops reading its replies is dropped past this
_QUICKACK = getattr(socket, "TCP_QUICKACK", None)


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


class PortInUseError(OSError):
    """Another process (another station, most likely) already serves this port."""

    def __str__(self) -> str:
        return str(self.strerror)


def _bind(sock: socket.socket, bind: str, port: int, kind: str) -> None:
    try:
        sock.bind((bind, port))
    except OSError as exc:
        sock.close()
        if exc.errno == errno.EADDRINUSE:
            raise PortInUseError(
                exc.errno, f"{kind} port {port} on {bind} is already in use (is another station "
                "running on it?)") from None
        raise


def tcp_listener(bind: str, port: int, backlog: int = 128) -> socket.socket:
    """A listening socket.  SO_REUSEADDR only lets a restarted station bind past the old
    connections in TIME_WAIT: Linux still refuses a second listener on the port."""
    family = socket.AF_INET6 if ":" in bind else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    _bind(sock, bind, port, "tcp")
    sock.listen(backlog)
    sock.setblocking(False)
    return sock


def udp_socket(bind: str, port: int) -> socket.socket:
    """A UDP socket bound to the port, alone.  No SO_REUSEADDR here: on UDP it would let a
    second station bind the same port and take its traffic; UDP has no TIME_WAIT to step
    over, so a restarted station never needs it."""
    family = socket.AF_INET6 if ":" in bind else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_DGRAM)
    _bind(sock, bind, port, "udp")
    sock.setblocking(False)
    return sock


_EPOLLIN = getattr(select, "EPOLLIN", 1)
_EPOLLOUT = getattr(select, "EPOLLOUT", 4)


def _fileno(fileobj) -> int:
    return fileobj if isinstance(fileobj, int) else fileobj.fileno()


class Hub:
    """One selector for every port; the runner's single service.

    Handlers get a ``selectors.EVENT_READ | EVENT_WRITE`` mask.  On Linux the hub drives an
    ``epoll`` object directly: every message costs one wake-up, and the ``selectors``
    wrapper's key objects and lists cost about 2 µs of each (measured with tools/bench_ports.py);
    elsewhere it uses ``selectors.DefaultSelector``.
    """

    def __init__(self, log: Callable[[str], None] | None = None):
        self.log = log or log_stderr
        self.pollers: list[Callable[[], bool]] = []  # called every cycle; True = work pending
        self.closers: list[Callable[[], None]] = []
        epoll = getattr(select, "epoll", None)
        self._epoll = epoll() if epoll is not None else None
        self.selector = None if self._epoll is not None else selectors.DefaultSelector()
        self._handlers: dict[int, tuple[int, Callable[[int], None]]] = {}  # fd -> (events, h)
        self._fd_of: dict[object, int] = {}  # file object -> fd (a closed socket has none)

    @staticmethod
    def _epoll_mask(events: int) -> int:
        return ((_EPOLLIN if events & selectors.EVENT_READ else 0)
                | (_EPOLLOUT if events & selectors.EVENT_WRITE else 0))

    def register(self, fileobj, events: int, handler: Callable[[int], None]) -> None:
        if self._epoll is None:
            self.selector.register(fileobj, events, handler)  # type: ignore[union-attr]
            return
        fd = _fileno(fileobj)
        self._epoll.register(fd, self._epoll_mask(events))
        self._handlers[fd] = (events, handler)
        self._fd_of[fileobj] = fd

    def modify(self, fileobj, events: int, handler: Callable[[int], None]) -> None:
        if self._epoll is None:
            self.selector.modify(fileobj, events, handler)  # type: ignore[union-attr]
            return
        fd = self._fd_of[fileobj]
        self._epoll.modify(fd, self._epoll_mask(events))
        self._handlers[fd] = (events, handler)

    def unregister(self, fileobj) -> None:
        if self._epoll is None:
            with contextlib.suppress(KeyError, ValueError):
                self.selector.unregister(fileobj)  # type: ignore[union-attr]
            return
        fd = self._fd_of.pop(fileobj, None)
        if fd is None:
            return
        self._handlers.pop(fd, None)
        with contextlib.suppress(OSError, ValueError):  # already gone with its last close
            self._epoll.unregister(fd)

    def service(self, timeout: float) -> None:
        """Answer what is ready; wait up to ``timeout`` s for network activity."""
        busy = False
        for poll in self.pollers:
            busy |= poll()
        if busy:
            timeout = 0.0
        if self._epoll is None:
            try:
                ready = self.selector.select(timeout)  # type: ignore[union-attr]
            except InterruptedError:
                ready = []
            for key, mask in ready:
                key.data(mask)
        else:
            try:
                ready = self._epoll.poll(timeout)
            except InterruptedError:
                ready = []
            handlers = self._handlers
            for fd, ev in ready:
                entry = handlers.get(fd)  # None: unregistered by an earlier handler
                if entry is None:
                    continue
                mask = 0  # as selectors.EpollSelector maps it (HUP/ERR wake both sides)
                if ev & ~_EPOLLIN:
                    mask |= selectors.EVENT_WRITE
                if ev & ~_EPOLLOUT:
                    mask |= selectors.EVENT_READ
                mask &= entry[0]
                if mask:
                    entry[1](mask)
        if ready:
            for poll in self.pollers:
                poll()

    def after_ticks(self) -> None:
        """Answer what the ticks just run have made ready (no wait on the network)."""
        for poll in self.pollers:
            poll()

    def close(self) -> None:
        for close in self.closers:
            with contextlib.suppress(OSError):
                close()
        if self._epoll is not None:
            self._epoll.close()
        else:
            self.selector.close()  # type: ignore[union-attr]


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
        self.quickack = _QUICKACK is not None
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
        if self.quickack:  # quickack() inlined, and no context manager: hot path
            try:
                self.sock.setsockopt(socket.IPPROTO_TCP, _QUICKACK, 1)
            except OSError:  # the kernel refuses it: stop asking on this connection
                self.quickack = False
        if not data:
            self.close("peer closed the connection")
            return
        self.on_data(self, data)

    def send(self, data: bytes) -> None:
        if self.closed or not data:
            return
        if not self.out:  # the usual case: straight to the socket, no copy into the buffer
            try:
                n = self.sock.send(data)
            except (BlockingIOError, InterruptedError):
                n = 0
            except OSError as exc:
                self._send_failed(exc)
                return
            if n == len(data):
                return
            data = memoryview(data)[n:]
        self.out += data
        if len(self.out) > MAX_PENDING_OUT:
            self.close(f"client is not reading its replies ({len(self.out)} bytes queued)")
            return
        self.flush()

    def _send_failed(self, exc: OSError) -> None:
        if exc.errno in (errno.EPIPE, errno.ECONNRESET):
            self.close("peer went away while we were sending")
        else:
            self.close(f"send failed: {exc.strerror or exc}")

    def flush(self) -> None:
        while self.out and not self.closed:
            try:
                n = self.sock.send(self.out)
            except (BlockingIOError, InterruptedError):
                n = 0
            except OSError as exc:
                self._send_failed(exc)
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


class InProcessConnection:
    """A null-modem connection: the client is code in this process (a rehearsal's model,
    docs/rehearsal.md), not a socket.

    It has ``TcpConnection``'s interface towards the port (``peer``, ``send``, ``close``,
    the ``on_data``/``on_close`` callbacks), so the port's session sees exactly the bytes a
    TCP client would send.  The client side writes with ``write`` (delivered at once, in
    this thread) and finds the port's replies in ``out``, which it empties itself.
    """

    def __init__(self, peer: str, on_data: Callable[[InProcessConnection, bytes], None],
                 on_close: Callable[[InProcessConnection, str], None]):
        self.peer = peer
        self.on_data = on_data
        self.on_close = on_close
        self.out = bytearray()  # replies not yet taken by the client
        self.closed = False
        self.reason = ""  # why the port closed the connection

    def write(self, data: bytes | bytearray) -> None:
        """The client sends ``data`` (the port handles it before this returns)."""
        if not self.closed:
            self.on_data(self, data)

    def send(self, data: bytes) -> None:
        """The port replies."""
        if not self.closed:
            self.out += data

    def close(self, reason: str) -> None:
        if self.closed:
            return
        self.closed = True
        self.reason = reason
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
