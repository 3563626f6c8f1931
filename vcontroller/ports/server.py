"""Hybrid-simulation ports: sessions on sockets, events to the station, answers back.

Each accepted connection (or UDP peer) gets a protocol session (sans-IO) and an ordered queue
of its events.  A Trial ramps the mapped control channels to the trial displacements over the
port's ramp time; a Query that follows is answered only once that ramp is done, with the
measured displacements and forces converted to the client's units.  In the fast clock the
runner runs exactly the ticks a ramp needs, so simulated time advances only as clients demand;
in real time the ramp runs on the wall clock.

Trials and data queries wait until the station is ready: HSM at high pressure and no
interlock.  On the fast clock the hydraulics come up before any client is read, so this matters
in real time, where a client may connect during the HSM's turn-on time: its first trial waits
(with a log line) and starts when the HSM reaches high, as it would on the fast clock.  A client
also waits while the HSM is off or the station is interlocked, until the operator turns the
HSM back on.

Bad input never takes the station down: a session error closes that connection with a log
line naming the peer and the reason; the channels hold their last command and other clients go
on.  The station keeps serving after a client ends (DIE or disconnect).  Every store kept for a
client is bounded (unparsed input, queued events, pending output, logged notices; the number of
TCP connections and of UDP peers, which expire when idle) and released when the client goes.
A port's ``on_reply`` sees every data reply (the ``--client`` watchdog's history, in
vcontroller.hybrid.client); without one, replies pay nothing for it.
"""

from __future__ import annotations

import importlib
import selectors
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from math import isfinite
from operator import mul, truediv

from vcontroller.ports.base import (
    Commit,
    Die,
    Info,
    Measured,
    ProtocolError,
    Query,
    Send,
    Session,
    Setup,
    Trial,
)
from vcontroller.ports.transport import (
    Hub,
    InProcessConnection,
    TcpConnection,
    TcpListener,
    peer_text,
    udp_socket,
)
from vcontroller.station.config import DofCfg, PortCfg
from vcontroller.station.control import StationError

__all__ = [
    "MAX_BUFFERED_IN",
    "MAX_CONNECTIONS",
    "MAX_NOTICES",
    "MAX_QUEUED_EVENTS",
    "MAX_UDP_PEERS",
    "SESSIONS",
    "UDP_PEER_IDLE_S",
    "CsiPort",
    "HybridPort",
    "SessionKind",
    "make_session",
    "open_ports",
    "register_session",
]

MAX_BUFFERED_IN = 64 << 20  # bytes a session may hold unparsed before we call it a flood
# A client waits for each reply (genericClient, ShadowSite and GenericTCP all do), so a few
# events queue at most; thousands behind one ramp is a flood, not a client.
MAX_QUEUED_EVENTS = 10_000
MAX_NOTICES = 100  # Info log lines per client; the rest are counted, not logged
MAX_CONNECTIONS = 512  # TCP connections open at once on one port
MAX_UDP_PEERS = 256  # UDP peers remembered at once on one port (the least recently heard goes)
UDP_PEER_IDLE_S = 600.0  # a UDP peer silent this long (wall clock) is forgotten
MATRIX_KINDS = ("k_init", "k_tangent", "damp", "mass")
_EVENT_CLASSES = (Trial, Query, Commit, Send, Setup, Info, Die)  # what _Client.pump handles


@dataclass(frozen=True, slots=True)
class SessionKind:
    """Where a protocol's session classes live, as ``"module:Class"`` (imported on first use,
    so a station loads only the protocols its ports serve)."""

    tcp: str
    udp: str | None = None

    def load(self, udp: bool) -> type[Session]:
        path = self.udp if udp else self.tcp
        if path is None:
            raise ValueError("no UDP session")
        module, _, name = path.partition(":")
        return getattr(importlib.import_module(module), name)


# The protocols a hybrid port speaks, by the name station files use in ``[[ports]].protocol``.
SESSIONS: dict[str, SessionKind] = {}


def register_session(protocol: str, tcp: str, udp: str | None = None) -> None:
    """Make ``protocol`` available to hybrid ports (``tcp``/``udp``: ``"module:Class"``)."""
    SESSIONS[protocol] = SessionKind(tcp, udp)


register_session(
    "genericclient",
    "vcontroller.ports.genericclient:GenericClientSession",
    "vcontroller.ports.genericclient:GenericClientUdpSession",
)
register_session("shadowsite", "vcontroller.ports.shadowsite:ShadowSiteSession")
register_session("generictcp", "vcontroller.ports.generictcp:GenericTcpSession")


def make_session(protocol: str, udp: bool = False) -> Session:
    """A new session of ``protocol`` (over UDP when ``udp``); ValueError names the choices."""
    kind = SESSIONS.get(protocol)
    if kind is None:
        raise ValueError(f"no session for protocol {protocol!r}; hybrid ports speak "
                         + ", ".join(sorted(SESSIONS)))
    if udp and kind.udp is None:
        raise ValueError(f"{protocol} runs over TCP only; "
                         + ", ".join(sorted(p for p, k in SESSIONS.items() if k.udp))
                         + " can run over UDP")
    return kind.load(udp)()


class _Client:
    """One client (a TCP connection or a UDP peer) of a hybrid port."""

    def __init__(self, port: HybridPort, peer: str, session: Session,
                 send: Callable[[bytes], None], close: Callable[[str], None]):
        self.port = port
        self.peer = peer
        self.session = session
        self.send = send
        self.close = close
        self.queue: deque = deque()
        self.ramp: int | None = None  # the ramp this client's last trial started, until done
        # the station's per-trial calls and the port's ramp time, looked up once per client
        station = port.station
        self.station = station
        self.ramp_time = port.cfg.ramp_time
        self.ramp_done = getattr(station, "ramp_done", None)
        self.start_ramp = getattr(station, "ramp", None)
        self.program_state = getattr(station, "program_state", None)
        self.dofs: list[DofCfg] = []
        # per-DOF lookups fixed at setup, so the per-message path does no attribute walks
        self.channels: list[str] = []
        self.ndof = 0
        self.one: tuple[str, float] | None = None  # one DOF: its channel and length factor
        self.names: list[str] = []  # displacement signals, then force signals
        self.length_factors: list[float] = []
        self.force_factors: list[float] = []
        self.unit = True  # every factor is 1: values pass through unconverted
        self.zeros: tuple[float, ...] = ()
        self.read: Callable[[], list[float]] | None = None
        self.force_pack: Callable[..., bytes] | None = None
        self.matrices: dict[str, bytes] = {}  # the specimen's matrices do not change
        self.last_trial: Trial | None = None
        self.gen = None  # the predictor-corrector (vcontroller.ports.predictor), if the port's
        self.gen_last: tuple | None = None  # (time, displacements) of its last trial
        self.gen_values: list[float] | None = None  # what the station measured at the end
        # of the last step: every data reply until the next target sends it
        self.died = False
        self.closed = False
        self.messages = 0
        self.notices = 0  # Info lines logged for this client (at most MAX_NOTICES)
        self.heard = time.monotonic()  # last datagram (UDP peers expire when idle)

    def feed(self, data: bytes) -> None:
        self.received(None, data)

    def received(self, conn: object, data: bytes) -> None:
        """``feed`` as a connection's ``on_data`` (the connection is this client's own)."""
        session, queue = self.session, self.queue
        try:
            events = session.feed(data)
        except ProtocolError as exc:
            self.close(f"protocol error: {exc}")
            return
        except Exception as exc:  # a session bug must not take the station down
            self.close(f"internal error decoding the message: {exc!r}")
            return
        buffered = session.buffered
        if buffered > MAX_BUFFERED_IN:
            self.close(f"too much unparsed data ({buffered} bytes)")
            return
        queue.extend(events)
        self.messages += len(events)
        if len(queue) > MAX_QUEUED_EVENTS:
            self.close("too many requests waiting for the station")
            return
        self.pump()

    def pump(self) -> bool:
        """Handle queued events in order; returns True while a query waits for a ramp (the
        port's poll then pumps this client again after every cycle).

        Readiness is asked once per call, at the first trial or data query: nothing here
        ticks, and no event changes the HSM or the interlock, so it holds for the rest.  For
        the same reason a ramp started in this call is still running (a ramp takes at least
        one tick): its query waits without asking the station."""
        port = self.port
        queue = self.queue
        unchecked = port.gated  # readiness not asked yet in this call
        started = False  # a trial in this call started the ramp a query waits for
        while queue and not self.closed:
            ev = queue[0]
            kind = type(ev)  # the per-step events first, by their exact class
            if kind is not Trial and kind is not Query and kind is not Commit \
                    and kind not in _EVENT_CLASSES:  # a subclass: handled as its base class
                kind = next((c for c in _EVENT_CLASSES if isinstance(ev, c)), None)
            if kind is Trial:
                if unchecked:
                    if not port.ready(self):
                        port.waiting[self] = None
                        return True
                    unchecked = False
                started = self.trial(ev)
            elif kind is Query:
                if unchecked and ev.kind not in MATRIX_KINDS:
                    if not port.ready(self):
                        port.waiting[self] = None
                        return True
                    unchecked = False
                gen = self.gen
                if gen is not None and gen.busy:
                    if not gen.done(port.station.tick):
                        port.waiting[self] = None
                        return True
                    self.gen_values = self.read()  # type: ignore[misc]  # at the step's end
                ramp = self.ramp
                if ramp is not None:
                    if started or not self.ramp_done(ramp):  # type: ignore[misc]
                        port.waiting[self] = None
                        return True
                    self.ramp = None  # done (or superseded): later queries need not ask
                try:
                    out = self.answer(ev)
                except StationError as exc:
                    self.close(f"cannot answer {ev.kind}: {exc}")
                    return False
                self.send(out)
            elif kind is Commit:
                port.commits += 1
            elif kind is Send:
                self.send(ev.data)
            elif kind is Setup:
                if not self.setup(ev):
                    return False
            elif kind is Info:
                self.notice(ev.text)
            elif kind is Die:
                if not self.died:
                    port.log(f"{port.label}: {self.peer} ended the session (DIE)")
                self.died = True
                if self.gen is not None:
                    self.gen.stop()
                if port.cfg.udp:  # a UDP peer has no connection to close: forget it now
                    queue.popleft()
                    self.close("ended the session (DIE)")
                    return False
            if self.closed:  # the event closed the connection (and cleared the queue)
                return False
            queue.popleft()
        if port.waiting:
            port.waiting.pop(self, None)
        return False

    def notice(self, text: str) -> None:
        """Log an Info line; past MAX_NOTICES a client's notices are no longer logged."""
        self.notices += 1
        port = self.port
        if self.notices <= MAX_NOTICES:
            port.log(f"{port.label}: {self.peer}: {text}")
        elif self.notices == MAX_NOTICES + 1:
            port.log(f"{port.label}: {self.peer}: more than {MAX_NOTICES} notices; the rest "
                     "are not logged")

    def release(self) -> None:
        """The client is gone: its ramp, if still running, is swept when it ends."""
        self.closed = True
        self.queue.clear()
        if self.gen is not None:
            self.gen.stop()
            self.port.pc_clients.pop(self, None)
        if self.ramp is not None:
            self.port.orphans.append(self.ramp)
            self.ramp = None

    def setup(self, ev: Setup) -> bool:
        port = self.port
        n = ev.sizes.ndof
        limit = port.ndof_limit()
        if n < 1 or n > len(port.cfg.dofs) or (limit is not None and n != limit):
            want = limit if limit is not None else len(port.cfg.dofs)
            self.close(f"the client has {n} DOF{'s' if n != 1 else ''}; this port maps {want}")
            return False
        self.dofs = dofs = port.cfg.dofs[:n]
        self.channels = [d.channel for d in dofs]
        self.ndof = n
        self.one = (dofs[0].channel, dofs[0].length_factor) if n == 1 else None
        self.names = [d.displacement for d in dofs] + [d.force for d in dofs]
        self.length_factors = [d.length_factor for d in dofs]
        self.force_factors = [d.force_factor for d in dofs]
        self.unit = all(f == 1.0 for f in self.length_factors + self.force_factors)
        self.zeros = (0.0,) * n
        station = port.station
        read = station.reader(self.names) if hasattr(station, "reader") else (
            lambda: station.read(self.names))
        on_reply = port.on_reply
        if on_reply is not None:  # wrapped once here: without one, replies pay nothing
            inner = read

            def read() -> list[float]:
                values = inner()
                on_reply(self, values)
                return values
        self.read = read
        layout = getattr(self.session, "layout", None)
        if layout is not None and hasattr(layout, "quantity_packer"):
            self.force_pack = layout.quantity_packer("force")
        if port.substeps is not None:
            self.gen = port.generator(self)
        port.log(f"{port.label}: {self.peer}: {n} DOF{'s' if n != 1 else ''} -> "
                 + ", ".join(f'"{d.channel}"' for d in self.dofs)
                 + f" (dataSize {ev.data_size})")
        return True

    def trial(self, ev: Trial) -> bool:
        """Ramp to the trial; True when a ramp started (its query must wait for it)."""
        self.last_trial = ev
        disp = ev.disp
        if disp is None or not self.dofs:
            return False
        one = self.one
        if one is not None and disp:  # one DOF: no iterators for one value
            x = disp[0] * one[1]
            targets = {one[0]: x}
            finite = isfinite(x)
        else:
            if self.unit:
                targets = dict(zip(self.channels, disp, strict=False))
            else:  # map, not a comprehension: no function object per trial
                targets = dict(zip(self.channels, map(mul, disp, self.length_factors),
                                   strict=False))
            finite = all(map(isfinite, targets.values()))
        if not finite:
            # an infinite command is a valid double on the wire, but the ramp away from it
            # goes through inf - inf = NaN: INVALID feedback, interlock, every client stuck
            channel, target = next((c, v) for c, v in targets.items() if not isfinite(v))
            self.close(f'trial refused: displacement {target!r} for "{channel}" is not a '
                       "finite number")
            return False
        port = self.port
        station = self.station
        state = self.program_state()  # type: ignore[misc]
        if state != "run":
            if port.held_warning != state:
                port.held_warning = state
                port.log(f"{port.label}: {self.peer}: trial waits: the program is {state} "
                         "(reset and run to go on)")
        elif port.held_warning:
            port.held_warning = ""  # the next hold is logged again
        if self.gen is not None:  # every tick's command comes from the generator (poll)
            same = self.gen_last == (ev.time, disp)
            self.gen_last = (ev.time, disp)
            if same and not self.gen.busy:  # the same trial again (an eleResponse's re-read):
                return False  # the same step, answered with what was measured at its end
            try:
                for name, value in targets.items():  # within full scale
                    station.check_command(name, value, "trial")
            except StationError as exc:
                self.close(f"trial refused: {exc}")
                return False
            self.gen.target(list(targets.values()), station.tick)
            return False
        try:
            ramp = self.start_ramp(targets, self.ramp_time)  # type: ignore[misc]
        except StationError as exc:
            self.close(f"trial refused: {exc}")
            return False
        old, self.ramp = self.ramp, ramp
        if old is not None:  # a trial no query waited for: superseded now, forget it
            self.ramp_done(old)  # type: ignore[misc]
        return True

    def values(self) -> list[float]:
        """The displacements and forces a reply sends: read now, or, for a predictor-corrector
        client, as read at the end of its last step (any reply before the next target, e.g. an
        eleResponse's re-read): the command has moved on, predicting the next one."""
        if self.gen is None or self.gen_values is None:
            return self.read()  # type: ignore[misc]
        return self.gen_values

    def answer(self, q: Query) -> bytes:
        pack = self.force_pack
        if pack is not None and q.kind == "force":  # the per-step reply, first
            values = self.read() if self.gen is None else self.values()  # type: ignore[misc]
            if self.unit:
                return pack(*values[self.ndof:])
            return pack(*map(truediv, values[self.ndof:], self.force_factors))
        station = self.station
        if q.kind in MATRIX_KINDS:
            cached = self.matrices.get(q.kind)
            if cached is not None:
                return cached
            mats = station.matrix(q.kind, self.channels)
            if not self.unit:  # model force_i per model length_j = station value * lf_j / ff_i
                lf, ff = self.length_factors, self.force_factors
                mats = [[v * lf[j] / ff[i] for j, v in enumerate(row)]
                        for i, row in enumerate(mats)]
            out = self.matrices[q.kind] = self.session.answer(q, matrix=mats)
            return out
        values = self.read() if self.gen is None else self.values()  # type: ignore[misc]
        n = len(self.channels)
        if self.unit:
            disp, force = values[:n], values[n:]
        else:
            disp = [v / f for v, f in zip(values[:n], self.length_factors, strict=True)]
            force = [v / f for v, f in zip(values[n:], self.force_factors, strict=True)]
        t = self.last_trial
        vel = t.vel if t is not None and t.vel is not None else self.zeros
        acc = t.accel if t is not None and t.accel is not None else self.zeros
        return self.session.answer(q, measured=Measured(disp, force, vel, acc, station.time()))


class HybridPort:
    """A genericClient, ShadowSite or GenericTCP port of the station (TCP, or UDP)."""

    def __init__(self, hub: Hub, station, cfg: PortCfg, log: Callable[[str], None], *,
                 listen: bool = True):
        """``listen=False``: no socket; clients come through ``connect_in_process``."""
        self.hub = hub
        self.station = station
        self.cfg = cfg
        self.log = log
        self.clients: dict[object, _Client] = {}
        self.waiting: dict[_Client, None] = {}  # clients with a query waiting for a ramp
        self.commits = 0
        self.connections = 0
        self.held_warning = ""
        self.orphans: list[int] = []  # ramps of clients that left before they ended
        self.unready = ""  # why the station is not ready, once a client has been told
        # called with (client, values) on every data reply, values as read (displacements,
        # then forces, in station units); set before clients connect (vcontroller.hybrid.client)
        self.on_reply: Callable[[_Client, list[float]], None] | None = None
        self._next_sweep = 0.0
        # predictor-corrector command generation (vcontroller.ports.predictor): its substeps
        # a model step, every client's generator (for the summary), the connected ones
        self.substeps: int | None = None
        self.generators: list | None = None
        self.pc_clients: dict[_Client, None] = {}
        if cfg.command == "predictor-corrector":
            from vcontroller.ports.predictor import MIN_SUBSTEPS

            rate = getattr(station, "system_rate", 1024)
            self.substeps = cfg.substeps or max(MIN_SUBSTEPS, round(cfg.ramp_time * rate))
            self.generators = []
        # readiness (HSM high, no interlock) from two station signals, read without lookups;
        # a station without hydraulics (a benchmark's stub) is always ready
        self.gated = hasattr(station, "hsm_state") and hasattr(station, "reader")
        self._hsm = station.reader(["HSM High", "Interlock"]) if self.gated else None
        kind = "udp" if cfg.udp else "tcp"
        make_session(cfg.protocol, cfg.udp)  # an unknown protocol or transport: ValueError
        if not listen:
            self.port = 0
            kind = "in-process"
        elif cfg.udp:
            self.sock = udp_socket(cfg.bind, cfg.port)
            self.port = self.sock.getsockname()[1]
            hub.register(self.sock, selectors.EVENT_READ, self._datagram)
            hub.closers.append(self.sock.close)
        else:
            self.listener = TcpListener(hub, cfg.bind, cfg.port, cfg.protocol, self._accept)
            self.port = self.listener.port
        self.label = (f"port {self.port} ({cfg.protocol}/{kind})" if listen
                      else f"in-process port ({cfg.protocol})")
        hub.pollers.append(self.poll)
        for d in cfg.dofs:  # the port commands these channels from now on, not their programs
            if hasattr(station, "take_command"):
                station.take_command(d.channel)
        where = f"listening on {cfg.bind}:{self.port}" if listen else "in process"
        log(f"{self.label}: {where}, {len(cfg.dofs)} DOF map: "
            + ", ".join(f'"{d.channel}"' for d in cfg.dofs))

    def ready(self, client: _Client) -> bool:
        """True when trials may move the actuators: HSM high and no interlock.  The first
        client that has to wait, and the moment the wait ends, each get a log line."""
        high, interlock = self._hsm()  # type: ignore[misc]
        if high >= 1.0 and not interlock:
            if self.unready:
                self.unready = ""
                self.log(f"{self.label}: station ready (HSM high, no interlock): trials go on")
            return True
        station = self.station
        if interlock:
            why = "the station is interlocked (" + "; ".join(station.interlocks()) + ")"
        else:
            why = f"the HSM is {station.hsm_state()}, not high"
        if why != self.unready:
            self.unready = why
            self.log(f"{self.label}: {client.peer}: trial waits: {why}; trials and replies go "
                     "on when the station is ready (HSM high, no interlock)")
        return False

    def generator(self, client: _Client):
        """A predictor-corrector for ``client``: 1-tick moves of its channels' commands."""
        from vcontroller.ports.predictor import PredictorCorrector

        station = self.station
        channels = client.channels
        step = 1.0 / station.system_rate
        last: list[int] = []

        def apply(value: list[float]) -> None:
            try:
                rid = station.ramp(dict(zip(channels, value, strict=True)), step)
            except StationError as exc:
                client.close(f"command refused: {exc}")
                return
            if last:
                station.ramp_done(last.pop())  # superseded: forget it
            last.append(rid)

        disp = [d.displacement for d in client.dofs]
        feedback = station.reader(disp) if hasattr(station, "reader") else (
            lambda: station.read(disp))
        command = ([sum(station.command_parts(c)) for c in channels]
                   if hasattr(station, "command_parts") else None)
        gen = PredictorCorrector(self.substeps, apply, feedback, command)  # type: ignore[arg-type]
        self.generators.append(gen)  # type: ignore[union-attr]
        self.pc_clients[client] = None
        return gen

    def ndof_limit(self) -> int | None:
        """DOFs a client must have: the specimen's, when the port maps its channels."""
        sp = self.station.cfg.specimen
        if sp.stiffness is None:
            return None
        chans = [d.channel for d in self.cfg.dofs]
        if chans[: sp.ndof] == sp.channels[: sp.ndof]:
            return sp.ndof
        return None

    # ----- TCP
    def _accept(self, sock, addr) -> None:
        if len(self.clients) >= MAX_CONNECTIONS:
            sock.close()
            self.log(f"{self.label}: {peer_text(addr)} refused: {MAX_CONNECTIONS} connections "
                     "are open already")
            return
        self._connect(lambda on_data, on_close: TcpConnection(
            self.hub, sock, addr, self.label, on_data, on_close))

    def connect_in_process(self, peer: str = "in-process") -> InProcessConnection:
        """A client in this process (a rehearsal's model): the same session as a TCP
        client's, on a null-modem connection (transport.InProcessConnection)."""
        return self._connect(lambda on_data, on_close: InProcessConnection(
            peer, on_data, on_close))

    def _connect(self, make: Callable) -> TcpConnection | InProcessConnection:
        self.connections += 1
        session = make_session(self.cfg.protocol)
        holder: dict[str, _Client] = {}

        def on_data(conn: TcpConnection, data: bytes) -> None:
            holder["c"].feed(data)

        def on_close(conn: TcpConnection, reason: str) -> None:
            client = holder["c"]
            client.release()
            self.clients.pop(conn, None)
            self.waiting.pop(client, None)
            pending = client.session.buffered
            if reason == "peer closed the connection":
                if pending:
                    reason = f"peer closed the connection mid-message ({pending} bytes pending)"
                elif not client.died:
                    reason = "peer closed the connection without DIE"
                else:
                    reason = "peer closed the connection after DIE"
            self.log(f"{self.label}: {conn.peer} closed: {reason}; channels hold their last "
                     "command")

        conn = make(on_data, on_close)
        client = _Client(self, conn.peer, session, conn.send, conn.close)
        holder["c"] = client
        conn.on_data = client.received  # the same call, one level less per message
        self.clients[conn] = client
        self.log(f"{self.label}: {conn.peer} connected")
        self.station.notify(f"{self.label}: {conn.peer} connected")
        return conn

    # ----- UDP
    def _datagram(self, mask: int) -> None:
        for _ in range(256):
            try:
                data, addr = self.sock.recvfrom(1 << 16)
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:
                self.log(f"{self.label}: receive failed: {exc.strerror or exc}")
                return
            client = self.clients.get(addr)
            if client is None or client.closed:
                client = self._udp_client(addr)
            client.heard = time.monotonic()
            client.feed(data)

    def _udp_client(self, addr) -> _Client:
        from vcontroller.ports.genericclient import split_datagrams

        peer = peer_text(addr)
        session = make_session(self.cfg.protocol, udp=True)

        def send(data: bytes) -> None:
            for part in split_datagrams(data):
                try:
                    self.sock.sendto(part, addr)
                except OSError as exc:
                    self.log(f"{self.label}: send to {peer} failed: {exc.strerror or exc}")
                    return

        def close(reason: str) -> None:
            c = self.clients.pop(addr, None)
            if c is not None:
                c.release()
                self.waiting.pop(c, None)
            self.log(f"{self.label}: {peer} dropped: {reason}; channels hold their last command")

        if len(self.clients) >= MAX_UDP_PEERS:  # forget the peer heard from least recently
            oldest = min(self.clients.values(), key=lambda c: c.heard)
            oldest.close(f"{MAX_UDP_PEERS} UDP peers are active and it was heard from least "
                         "recently")
        self.connections += 1
        client = _Client(self, peer, session, send, close)
        self.clients[addr] = client
        self.log(f"{self.label}: {peer} (udp) started")
        return client

    def poll(self) -> bool:
        """Answer queries whose ramps have finished. Waiting for ticks is the runner's job
        (it asks the station for pending_ticks), so this never reports busy."""
        if self.pc_clients:
            station = self.station
            tick = station.tick
            running = station.program_state() == "run"
            for client in list(self.pc_clients):
                client.gen.poll(tick, running)
        if self.waiting:
            for client in list(self.waiting):
                if client.closed:
                    self.waiting.pop(client, None)
                else:
                    client.pump()
        if self.held_warning and self.station.program_state() == "run":
            self.held_warning = ""  # the hold is over: the next one is logged again
        if self.orphans:
            ramp_done = self.station.ramp_done
            self.orphans = [r for r in self.orphans if not ramp_done(r)]
        if self.cfg.udp and self.clients:
            now = time.monotonic()
            if now >= self._next_sweep:
                self._next_sweep = now + 1.0
                for c in [c for c in self.clients.values()
                          if now - c.heard > UDP_PEER_IDLE_S and c not in self.waiting]:
                    c.close(f"no datagram for {UDP_PEER_IDLE_S:g} s")
        return False


class CsiPort:
    """The MTS CSI-style interface (JSON lines over TCP): vcontroller.ports.csi."""

    def __init__(self, hub: Hub, station, cfg: PortCfg, log: Callable[[str], None]):
        from vcontroller.ports.csi import CsiService

        self.hub = hub
        self.station = station
        self.cfg = cfg
        self.log = log
        self.service = CsiService(station, log=log)
        self.conns: dict[int, TcpConnection] = {}
        self.sessions: dict[int, object] = {}
        self._next = 0
        self.listener = TcpListener(hub, cfg.bind, cfg.port, "csi", self._accept)
        self.port = self.listener.port
        self.label = f"port {self.port} (csi/tcp)"
        hub.pollers.append(self.poll)
        log(f"{self.label}: listening on {cfg.bind}:{self.port}")

    def _accept(self, sock, addr) -> None:
        from vcontroller.ports.csi import CsiSession

        self._next += 1
        cid = self._next
        session = CsiSession()

        def on_data(conn: TcpConnection, data: bytes) -> None:
            try:
                for req in session.feed(data):
                    out = self.service.handle(cid, req)
                    if out:
                        conn.send(out)
            except ProtocolError as exc:
                conn.close(f"protocol error: {exc}")

        def on_close(conn: TcpConnection, reason: str) -> None:
            self.conns.pop(cid, None)
            self.sessions.pop(cid, None)
            self.service.drop(cid)
            self.log(f"{self.label}: {conn.peer} closed: {reason}; channels hold their last "
                     "command")

        conn = TcpConnection(self.hub, sock, addr, self.label, on_data, on_close)
        self.conns[cid] = conn
        self.sessions[cid] = session
        self.log(f"{self.label}: {conn.peer} connected")
        self.station.notify(f"{self.label}: {conn.peer} connected")

    def poll(self) -> bool:
        for cid, out in self.service.poll():
            conn = self.conns.get(cid)
            if conn is not None:
                conn.send(out)
        return False


def open_ports(hub: Hub, station, ports: Sequence[PortCfg], log: Callable[[str], None]) -> list:
    out = []
    for cfg in ports:
        if cfg.protocol == "csi":
            out.append(CsiPort(hub, station, cfg, log))
        else:
            out.append(HybridPort(hub, station, cfg, log))
    return out
