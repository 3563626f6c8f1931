"""The station as OpenFresco's SimFEAdapter: the client of an OpenSees ``adapter`` element.

With ``[specimen] type = "adapter"`` (docs/methods/fe-adapter.md) the specimen is a
finite-element model in another process.  Its ``adapter`` element is a TCP server
(wire-protocols.md §3): the station connects to it when its ports open, sends the sizes ID
``[n,0,0,0,0, n,0,0,n,0, 256]``, and at every model step -- each time the ramps a trial
started have ended -- sends ``[3, d(n)]`` and ``[10]`` and reads ``[daqDisp(n), daqForce(n)]``.
The forces are written into the specimen's force signals between ticks, where the
"Specimen" calculation would have written them, so they reach the load cells and the ports
like any specimen force.  A plant calculation that steps the specimen's stiffness ``ks``
itself (calcs/plant/actuator.calc) is loaded through its "Specimen Force" input, set to
``f - ks·x`` at each exchange: the piston feels the slave's force, and ``ks`` as the tangent
until the next exchange.

The link is a poller of the ports' hub, called before the ports' own, so a reply that waits
for a trial's ramp goes out with the force of that trial; where a port's force signal is
computed from it (a load cell chain), the replies wait the DAQ ticks that carry it there
(``daq_ticks``).  Each exchange is one blocking
request and reply (the adapter answers nothing else), bounded by ``specimen.timeout``: its
cost is the slave's analysis step plus a loopback round trip, paid once per model step.  A
slave that lags past the timeout, closes the connection or answers garbage (more bytes than
one reply, a value that is not finite) trips the station's interlock with the reason in one
log line; the forces become NaN (INVALID) and the ports, which answer no data query while the
station is interlocked, give the clients no force at all.
"""

from __future__ import annotations

import contextlib
import math
import select
import socket
import struct
import time
from collections.abc import Callable

from vcontroller.ports.transport import quickack

__all__ = ["DATA_SIZE", "AdapterError", "AdapterLink", "daq_ticks", "penalty_advice"]

DATA_SIZE = 256  # doubles per message, as ECSimFEAdapter sends (max(256, signals))
_SET_TRIAL, _GET_DAQ, _DIE = 3.0, 10.0, 99.0
_RETRY_S = 0.1  # between connection attempts while the slave reaches its adapter element
MAX_DAQ_TICKS = 8  # a longer chain from the forces to a port's force signal waits this long


class AdapterError(OSError):
    """The adapter link cannot be set up, or an exchange failed; str() says why."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else "adapter link failed"


def penalty_advice(penalty: float | None, stiffness: float) -> str:
    """One line on the penalty stiffness against the specimen's (docs/methods/fe-adapter.md):
    the adapter's node reaches ``d·kb/(kb+ks)``, so the force is short by ``ks/(kb+ks)``;
    far above 1e8·ks, ``kb·(ctrl - db)`` loses digits to cancellation."""
    if penalty is None:
        return ("penalty not given (specimen.penalty): the displacement error ks/(kb+ks) "
                "cannot be checked")
    if stiffness <= 0:
        return f"penalty {penalty:g}; no specimen stiffness to compare it with"
    ratio = penalty / stiffness
    error = stiffness / (penalty + stiffness)
    text = (f"penalty {penalty:g} = {ratio:.3g} x the specimen stiffness {stiffness:g}: the "
            f"adapter falls short of each displacement by {error:.3g} (relative)")
    if ratio < 100:
        return text + "; WARNING: below 2 orders of magnitude, the forces are that much low"
    if ratio > 1e8:
        return (text + f"; WARNING: above 8 orders of magnitude, kb x (ctrl - db) keeps only "
                f"about {max(0.0, 16 - math.log10(ratio)):.0f} digits of the force")
    return text


def daq_ticks(program, limit: int = MAX_DAQ_TICKS) -> int:
    """Ticks a force written between ticks takes to reach every port force signal computed
    from it (docs/methods/fe-adapter.md, "The DAQ ticks"): the tick order run over, tick by
    tick, from the adapter's force signals.  A load cell calculation after which a sensor
    runs in the same tick is 1; a sensor that runs before its input's producer (a cycle
    through the plant, as with the swivel friction) adds one.  0 when no port force signal
    is computed from them (the ideal station's forces are the ports' own); at most
    ``limit``."""
    cfg = program.cfg
    units = {u.index: u for u in program.units}
    nodes: list[tuple[list[str], list[str]]] = []
    for kind, i in program.order:
        if kind == "sensor":
            nodes.append(([cfg.sensors[i].input], [cfg.sensors[i].signal]))
        elif i in units:
            nodes.append((list(units[i].reads), list(units[i].writes)))
    forces = set(cfg.specimen.forces)
    targets = {d.force for p in cfg.ports for d in p.dofs} - forces
    reached = set(forces)
    for _ in range(len(nodes) + 1):  # everything they reach at all: the targets that count
        before = len(reached)
        for reads, writes in nodes:
            if not reached.isdisjoint(reads):
                reached.update(writes)
        if len(reached) == before:
            break
    targets &= reached
    if not targets:
        return 0
    carried = set(forces)
    for tick in range(1, limit + 1):
        for reads, writes in nodes:
            if not carried.isdisjoint(reads):
                carried.update(writes)
        if targets <= carried:
            return tick
    return limit


class AdapterLink:
    """One connection to an adapter element; ``poll`` runs an exchange after each model step.

    Parameters
    ----------
    runtime : StationRuntime
        The station; its ``cfg.specimen`` says the address, DOFs, signals and timeouts.
    log : callable
        Called with each log line.
    """

    def __init__(self, runtime, log: Callable[[str], None]) -> None:
        self.runtime = runtime
        self.log = log
        sp = runtime.cfg.specimen
        self.spec = sp
        self.label = f"specimen adapter {sp.host}:{sp.port}"
        self.n = len(sp.dofs)
        self.read_disp = runtime.reader(sp.displacements)
        idents = {name: s.ident for name, s in runtime.program.signals.items()}
        self.force_ix = [runtime.ix[idents[name]] for name in sp.forces]
        # (DOF, S index of the plant's load input, ks, S index of the displacement it steps)
        self.loads = [(ld.dof, runtime.ix[idents[ld.offset]], ld.ks,
                       runtime.ix[idents[ld.displacement]]) for ld in sp.plant_loads]
        self.sock: socket.socket | None = None
        self.failed = ""  # why the link is down, once it is
        self.seen = runtime.ramps_started
        self.exchanges = 0
        self._pad = bytes(8 * (DATA_SIZE - 1 - self.n))
        self._trial = struct.Struct(f"<{1 + self.n}d")
        self._daq = bytes(struct.pack("<d", _GET_DAQ)) + bytes(8 * (DATA_SIZE - 1))
        self._reply = struct.Struct(f"<{2 * self.n}d")
        self.nbytes = 8 * DATA_SIZE
        self.daq = daq_ticks(runtime.program)

    # ----- set-up
    def connect(self) -> None:
        """Connect (retrying while the slave reaches its ``element adapter`` line), send the
        sizes ID and make a first exchange at the present displacements.  Raises
        AdapterError with the reason."""
        sp = self.spec
        end = time.monotonic() + sp.connect_timeout
        last = ""
        while True:
            try:
                sock = socket.create_connection((sp.host, sp.port), timeout=sp.timeout)
                break
            except OSError as exc:
                last = exc.strerror or str(exc)
                if time.monotonic() >= end:
                    raise AdapterError(
                        f"{self.label}: nothing listens there after {sp.connect_timeout:g} s "
                        f"({last}); start the slave model (its element adapter) first") from None
                time.sleep(_RETRY_S)
        with contextlib.suppress(OSError):
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        quickack(sock)
        self.sock = sock
        n = self.n
        sizes = struct.pack("<11i", n, 0, 0, 0, 0, n, 0, 0, n, 0, DATA_SIZE)
        try:
            self._send(sizes)
            forces = self.exchange(self.read_disp())
        except AdapterError as exc:
            self._close_socket()
            raise AdapterError(f"{exc} (at the first exchange)") from None
        self._write(forces)
        k = max((abs(sp.stiffness[d - 1][d - 1]) for d in sp.dofs), default=0.0) if (
            sp.stiffness) else 0.0
        self.log(f"{self.label}: connected, {n} DOF{'s' if n != 1 else ''} ("
                 + ", ".join(sp.forces) + f"); one exchange per model step, timeout "
                 f"{sp.timeout:g} s; " + penalty_advice(sp.penalty, k) + self._wiring())

    def _wiring(self) -> str:
        """What the start-up line adds on a station with a plant between the models."""
        sp = self.spec
        text = "".join(f'; "{ld.offset}" loads the plant with the adapter\'s force (tangent '
                       f"ks = {ld.ks:g} between exchanges)" for ld in sp.plant_loads)
        if self.daq:
            text += (f"; {self.daq} DAQ tick{'s' if self.daq != 1 else ''} after each "
                     "exchange before the replies (the load cell chain)")
        return text

    # ----- per model step
    def poll(self) -> bool:
        """A hub poller: after the ramps of a new trial have ended, one exchange."""
        rt = self.runtime
        started = rt.ramps_started
        if started != self.seen and not rt.ramping():
            self.seen = started
            self.step()
        return False

    def step(self) -> None:
        """Send the achieved displacements, hold the adapter's forces (or trip)."""
        if self.failed:
            if not self.runtime.interlocks():  # reset, but the slave is gone: trip again
                self.runtime.trip_interlock(f"{self.label}: the link is down ({self.failed})")
            return
        try:
            forces = self.exchange(self.read_disp())
        except AdapterError as exc:
            self.fail(str(exc))
            return
        except Exception as exc:  # a bug here must not take the station down
            self.fail(f"{self.label}: internal error in the exchange: {exc!r}")
            return
        self._write(forces)
        if self.daq:  # the DAQ ticks: the load cell chain carries the new force to the ports
            self.runtime.hold_replies(self.daq)

    def exchange(self, disp: list[float]) -> list[float]:
        """``[3, d]`` and ``[10]`` out in one write, one reply in; AdapterError on a timeout,
        a closed connection, more bytes than one reply or a value that is not finite."""
        self._send(self._trial.pack(_SET_TRIAL, *disp) + self._pad + self._daq)
        data = self._recv()
        values = self._reply.unpack_from(data)
        if not all(map(math.isfinite, values)):
            raise AdapterError(f"{self.label}: garbage reply: {values!r} is not all finite")
        self.exchanges += 1
        return list(values[self.n:])

    def _send(self, data: bytes) -> None:
        sock = self.sock
        if sock is None:
            raise AdapterError(f"{self.label}: not connected")
        sock.settimeout(self.spec.timeout)
        try:
            sock.sendall(data)
        except TimeoutError:
            raise AdapterError(f"{self.label}: the adapter takes no data for "
                               f"{self.spec.timeout:g} s (slave stalled?)") from None
        except OSError as exc:
            raise AdapterError(f"{self.label}: send failed: {exc.strerror or exc} (slave "
                               "died?)") from None

    def _recv(self) -> bytes:
        sock = self.sock
        assert sock is not None
        timeout = self.spec.timeout
        end = time.monotonic() + timeout
        buf = bytearray()
        while len(buf) < self.nbytes:
            left = end - time.monotonic()
            if left <= 0:
                raise AdapterError(f"{self.label}: no reply within {timeout:g} s (slave lags "
                                   f"or hangs; {len(buf)} of {self.nbytes} bytes came)")
            sock.settimeout(left)
            try:
                chunk = sock.recv(self.nbytes - len(buf))
            except TimeoutError:
                continue
            except OSError as exc:
                raise AdapterError(f"{self.label}: receive failed: {exc.strerror or exc} "
                                   "(slave died?)") from None
            quickack(sock)
            if not chunk:
                raise AdapterError(f"{self.label}: the adapter closed the connection "
                                   f"(slave died?) after {len(buf)} of {self.nbytes} bytes")
            buf += chunk
        ready, _, _ = select.select([sock], [], [], 0.0)
        extra = b""
        if ready:
            with contextlib.suppress(OSError):
                extra = sock.recv(1 << 16, socket.MSG_PEEK)
        if extra:
            raise AdapterError(f"{self.label}: garbage reply: {len(extra)} bytes more than "
                               f"one {self.nbytes}-byte reply")
        return bytes(buf)

    def _write(self, forces: list[float]) -> None:
        """The forces into their signals; each plant load to ``f - ks·x`` at the present
        displacement x, so the plant, which steps ``ks·x`` itself, feels ``f`` now and
        ``f + ks·(x' - x)`` as it moves on (docs/methods/fe-adapter.md).  A NaN force (the
        link is down) leaves the plant's load where it was: the specimen is still there."""
        S = self.runtime.S
        for i, f in zip(self.force_ix, forces, strict=True):
            S[i] = f
        for k, off, ks, x in self.loads:
            f = forces[k]
            if f == f:
                S[off] = f - ks * S[x]

    def fail(self, reason: str) -> None:
        """The link is down: forces INVALID, socket closed, interlock with the reason."""
        self.failed = reason
        self._write([math.nan] * self.n)
        self._close_socket()
        self.runtime.trip_interlock(f"{reason}; the command holds and no force goes to the "
                                    "clients")

    # ----- the end
    def close(self) -> None:
        """Send DIE (the adapter's process exits) and close; nothing if the link is down."""
        sock = self.sock
        if sock is not None and not self.failed:
            with contextlib.suppress(OSError):
                sock.setblocking(False)
                sock.send(struct.pack("<d", _DIE) + bytes(8 * (DATA_SIZE - 1)))
        self._close_socket()

    def _close_socket(self) -> None:
        if self.sock is not None:
            with contextlib.suppress(OSError):
                self.sock.close()
            self.sock = None
