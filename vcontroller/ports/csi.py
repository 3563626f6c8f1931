"""Station side of the CSI interface: a sans-IO session and the service that runs requests.

The wire format is ``vcontroller.csi.protocol`` (docs/csi-protocol.md).  Two pieces:

``CsiSession``
    One per TCP connection.  ``feed(data) -> list[Request]`` splits lines and checks the
    request schema.  Malformed JSON, an oversized line, an unknown op or a mistyped field
    raises ``CsiProtocolError`` (both ``ports.base.ProtocolError`` and the wire format's
    ``csi.protocol.ProtocolError``): close that connection (and call ``service.drop``).
    It is not a ``ports.base.Session``: CSI is request/reply, not trial/query events, so
    it has no ``answer()``; its replies come from the service.

``CsiService(station)``
    One per station, shared by all CSI connections.  Each connection is its own CSI
    controller (configuration + state machine Initial -> Ready -> HardwareReady ->
    TestRunning), as each ``ICsiController`` object is in MTS's API; hydraulics are shared.

How the port server wires it (all calls from the station loop's thread, between ticks)::

    session = CsiSession()                        # on accept
    for req in session.feed(data):                # on recv; ProtocolError -> close + drop
        out = service.handle(conn_id, req)        # bytes to send now, or None (deferred)
        if out: send(conn_id, out)
    for conn_id, out in service.poll():           # once per loop cycle
        send(conn_id, out)
    service.drop(conn_id)                         # when the connection closes

Contract:

* ``handle(conn_id, request) -> bytes | None`` answers at once, or returns None when the reply
  must wait: ``runRamp``/``runProfile`` with ``wait``, ``acquireFeedback`` of a ramp still
  running, ``startHardware`` while the HSM comes up.  Replies on one connection always go out
  in request order, so requests arriving behind a deferred one are queued (None as well).
  More than ``MAX_QUEUED`` queued requests, or queued requests of more than
  ``MAX_QUEUED_BYTES`` on the wire, raise ``ProtocolError``: close and drop, exactly
  as for ``feed()``.  Station refusals never raise; they become error replies.
* ``poll() -> list[(conn_id, bytes)]`` advances ramps and profiles, captures feedback when a
  ramp completes, releases deferred replies and queued requests, pushes events to connections
  that asked for them, and notices lost hydraulics (state falls back to Ready, waiting
  requests get an error).  Call it every cycle; it is cheap when nothing is pending.
* ``drop(conn_id)`` forgets the connection's controller.  Ramps it started keep their last
  command; hydraulics are left as they are (an actuator holds at its command).

Units: ramp targets are converted from the configured unit of the dimension of each DOF's
control-mode feedback signal to that signal's station unit; feedback goes the other way.
Ramp times are seconds.

StationControl methods used: ``name``, ``system_rate``, ``time``, ``signals``, ``read``,
``channels``, ``set_control_mode``, ``hsm_state``, ``request_hsm``, ``interlocks``, ``ramp``,
``ramp_done``.
"""

from __future__ import annotations

import math
from collections import OrderedDict, deque
from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass, field
from typing import Any

from vcontroller import __version__, units
from vcontroller.csi import protocol as wire
from vcontroller.csi.config import Configuration
from vcontroller.csi.errors import CsiException
from vcontroller.csi.protocol import LineBuffer, MessageTooLarge, Request
from vcontroller.log import Log, log_exception, log_stderr
from vcontroller.ports.base import ProtocolError
from vcontroller.station.control import SignalInfo, StationControl, StationError

__all__ = ["CsiProtocolError", "CsiService", "CsiSession", "ProtocolError"]

INITIAL, READY, HARDWARE_READY, TEST_RUNNING = wire.STATES
KEEP_FEEDBACK = 1000  # completed ramps whose feedback stays available per connection
MAX_QUEUED = 1000  # requests a client may pipeline behind one deferred reply
MAX_QUEUED_BYTES = 4 * wire.MAX_LINE_BYTES  # wire bytes those may add up to
MAX_ERROR_CHARS = 2000  # an error message longer than this is cut (it must fit in one line)
QUOTE_CHARS = 60  # characters of a client's string quoted back in an error message
MAX_RAMP_TICKS = 1 << 53  # ticks a double counts exactly: a longer ramp cannot be timed


class CsiProtocolError(ProtocolError, wire.ProtocolError):
    """A broken CSI connection: the port server's ProtocolError and the wire format's."""


class CsiSession:
    """Bytes from one connection -> schema-checked requests (sans-IO)."""

    protocol = "csi"

    def __init__(self, max_line: int = wire.MAX_LINE_BYTES) -> None:
        self._lines = LineBuffer(max_line)

    def feed(self, data: bytes) -> list[Request]:
        """Complete requests in ``data`` (partial lines are kept); ProtocolError when broken."""
        try:
            return [
                wire.parse_request(wire.decode_line(line), size=len(line) + 1)
                for line in self._lines.feed(data)
            ]
        except wire.ProtocolError as exc:
            raise CsiProtocolError(str(exc)) from None

    @property
    def buffered(self) -> int:
        """Bytes of an incomplete line held (already capped by the line limit)."""
        return self._lines.buffered


class _Refused(Exception):
    """A request the CSI refuses: becomes an error reply."""


@dataclass(slots=True)
class _Dof:
    name: str
    channel: str
    mode: str
    signal: str  # the control mode's feedback signal
    dimension: str
    unit: str  # configured (client) unit
    station_unit: str
    fullscale: tuple[float, float] = (-math.inf, math.inf)  # of the signal, station unit


@dataclass(slots=True)
class _Feedback:
    name: str
    signal: str
    dimension: str
    unit: str
    station_unit: str


@dataclass(slots=True)
class _Job:
    """A ramp (one segment) or a profile (one segment per point)."""

    csi_id: int
    kind: str  # "ramp" or "profile"
    segments: list[dict[str, float]]  # station-unit targets per channel
    segment_time: float
    notify: bool  # push an event on completion
    next_segment: int = 0
    station_id: int | None = None
    done: bool = False
    failed: str = ""
    values: list[float | None] = field(default_factory=list)
    time: float = 0.0

    @property
    def running(self) -> bool:
        return not self.done and not self.failed


@dataclass(slots=True)
class _Wait:
    """A deferred reply: what it waits for and the request it answers."""

    request: Request
    kind: str  # "job" (runRamp/runProfile with wait), "feedback", "hsm"
    job: _Job | None = None
    hsm_stage: str = ""
    deadline: float = 0.0


@dataclass(slots=True)
class _Controller:
    """One connection's CSI controller."""

    conn_id: Hashable
    station_name: str
    state: str = INITIAL
    events: bool = False
    crlf: bool = False  # end lines with CR LF (LabVIEW's TCP Read "CRLF" mode wants it)
    config: Configuration | None = None
    dofs: list[_Dof] = field(default_factory=list)
    feedback: list[_Feedback] = field(default_factory=list)
    time_origin: float = 0.0
    next_id: int = 1
    jobs: OrderedDict[int, _Job] = field(default_factory=OrderedDict)  # recent, by id
    active: list[_Job] = field(default_factory=list)  # the running ones (poll looks only here)
    wait: _Wait | None = None
    queue: deque[Request] = field(default_factory=deque)
    queued_bytes: int = 0  # wire bytes of the queued requests

    def running_jobs(self) -> list[_Job]:
        """The jobs still running; a finished one lets go of its targets (only its feedback
        is kept)."""
        still = []
        for job in self.active:
            if job.running:
                still.append(job)
            else:
                job.segments = []
        self.active = still
        return list(still)

    def forget_jobs(self) -> None:
        self.jobs.clear()
        self.active.clear()


def _line_end(ctl: _Controller, data: bytes) -> bytes:
    return data[:-1] + b"\r\n" if ctl.crlf else data


def _quote(text: str) -> str:
    """A client's string for an error message: quoted, and cut when it is long."""
    if len(text) <= QUOTE_CHARS:
        return repr(text)
    return f"{text[:QUOTE_CHARS]!r}... ({len(text)} characters)"


def _error(ctl: _Controller, rid: int, message: str, log: Log = log_stderr) -> bytes:
    """An error reply that always fits in one line (a long message is cut, with a log line)."""
    if len(message) > MAX_ERROR_CHARS:
        log(f"CSI connection {ctl.conn_id!r}: error message of {len(message)} characters cut "
            f"to {MAX_ERROR_CHARS}")
        message = f"{message[:MAX_ERROR_CHARS]}... (message cut, {len(message)} characters)"
    return wire.encode_error(rid, message, state=ctl.state)


def _reply(ctl: _Controller, req: Request, fields: dict[str, Any], log: Log = log_stderr) -> bytes:
    """A success reply, or an error reply when it would exceed the line limit."""
    try:
        return wire.encode_reply(req.id, state=ctl.state, **fields)
    except MessageTooLarge as exc:
        log(f"CSI connection {ctl.conn_id!r}: {req.op} reply of {exc.size} bytes exceeds the "
            f"{wire.MAX_LINE_BYTES}-byte line limit; sent an error reply instead")
        return _error(
            ctl, req.id, f"the {req.op} reply would be {exc.size} bytes, more than the "
            f"{wire.MAX_LINE_BYTES}-byte line limit (docs/csi-protocol.md)", log,
        )
    except (ValueError, TypeError) as exc:  # a station value JSON cannot carry (NaN, ...)
        log_exception(log, f"CSI connection {ctl.conn_id!r}: {req.op} reply cannot be encoded")
        return _error(ctl, req.id, f"internal error: the {req.op} reply cannot be encoded: {exc}",
                      log)


def _finite_or_none(value: float) -> float | None:
    """JSON has no NaN: an invalid signal travels as null."""
    return value if math.isfinite(value) else None


def _check_unit(dimension: str, unit: str, what: str) -> str:
    """The canonical dimension, or a refusal saying which entry has which unit problem."""
    try:
        dim = units.canonical_dimension(dimension)
        units.to_system(0.0, dim, unit)
    except units.UnitError as exc:
        raise _Refused(f"{what}: {exc}") from None
    return dim


class CsiService:
    """Executes CSI requests against a running station (see the module docstring)."""

    def __init__(self, station: StationControl, hsm_timeout: float = 30.0,
                 log: Log | None = None) -> None:
        self.station = station
        self.hsm_timeout = hsm_timeout
        self.log = log or log_stderr
        self._ctl: dict[Hashable, _Controller] = {}
        self._ops: dict[str, Callable[[_Controller, Request], dict[str, Any] | None]] = {
            "hello": self._hello,
            "getStations": self._get_stations,
            "getStationName": self._get_station_name,
            "setStationName": self._set_station_name,
            "getControlChannels": self._get_control_channels,
            "getSignals": self._get_signals,
            "getDimensions": self._get_dimensions,
            "loadConfiguration": self._load_configuration,
            "getConfiguration": self._get_configuration,
            "getState": self._get_state,
            "reset": self._reset,
            "startHardware": self._start_hardware,
            "startTest": self._start_test,
            "stopTest": self._stop_test,
            "stopHardware": self._stop_hardware,
            "resetTime": self._reset_time,
            "runRamp": self._run_ramp,
            "runProfile": self._run_profile,
            "rampStatus": self._ramp_status,
            "acquireFeedback": self._acquire_feedback,
        }
        missing = set(wire.OPS) - set(self._ops)
        assert not missing, missing

    # ------------------------------------------------------------ public API

    def handle(self, conn_id: Hashable, request: Request) -> bytes | None:
        """Run ``request``; its reply bytes, or None when the reply comes from poll()."""
        ctl = self._controller(conn_id)
        if ctl.wait is not None or ctl.queue:
            if len(ctl.queue) >= MAX_QUEUED:
                raise CsiProtocolError(
                    f"more than {MAX_QUEUED} requests queued behind a deferred reply"
                )
            if ctl.queued_bytes + request.size > MAX_QUEUED_BYTES:
                raise CsiProtocolError(
                    f"requests queued behind a deferred reply exceed {MAX_QUEUED_BYTES} bytes"
                )
            ctl.queue.append(request)
            ctl.queued_bytes += request.size
            return None
        reply = self._dispatch(ctl, request)
        return _line_end(ctl, reply) if reply is not None else None

    def poll(self) -> list[tuple[Hashable, bytes]]:
        """Advance ramps, release deferred replies and events; call once per loop cycle."""
        out: list[tuple[Hashable, bytes]] = []
        if not self._ctl:
            return out
        try:
            self._check_hydraulics(out)
        except Exception:  # a station bug must not take the port down
            log_exception(self.log, "CSI hydraulics check failed")
        for ctl in list(self._ctl.values()):
            try:
                self._advance_jobs(ctl, out)
                self._release(ctl, out)
            except Exception:  # a station bug must not take the port down
                log_exception(self.log, f"CSI poll failed for connection {ctl.conn_id!r}")
        return [(cid, _line_end(self._ctl[cid], data)) for cid, data in out if cid in self._ctl]

    def drop(self, conn_id: Hashable) -> None:
        """Forget a closed connection; its ramps keep their last command."""
        self._ctl.pop(conn_id, None)

    def deferred(self) -> int:
        """How many connections wait for a deferred reply (a status line can show it)."""
        return sum(1 for ctl in self._ctl.values() if ctl.wait is not None)

    def state_of(self, conn_id: Hashable) -> str:
        """The CSI state of a connection ("Initial" for one never seen)."""
        ctl = self._ctl.get(conn_id)
        return ctl.state if ctl else INITIAL

    # ------------------------------------------------------------ dispatch

    def _controller(self, conn_id: Hashable) -> _Controller:
        ctl = self._ctl.get(conn_id)
        if ctl is None:
            ctl = _Controller(conn_id, self.station.name, time_origin=self.station.time())
            self._ctl[conn_id] = ctl
        return ctl

    def _dispatch(self, ctl: _Controller, req: Request) -> bytes | None:
        try:
            fields = self._ops[req.op](ctl, req)
        except (_Refused, StationError, CsiException, units.UnitError) as exc:
            return _error(ctl, req.id, str(exc), log=self.log)
        except Exception as exc:  # keep serving; the message says what broke
            log_exception(self.log, f"CSI {req.op} failed")
            return _error(ctl, req.id, f"internal error: {type(exc).__name__}: {exc}",
                          log=self.log)
        if fields is None:
            return None
        return _reply(ctl, req, fields, log=self.log)

    def _release(self, ctl: _Controller, out: list[tuple[Hashable, bytes]]) -> None:
        """Answer the deferred request when it is satisfied, then the queued ones."""
        while True:
            if ctl.wait is not None:
                reply = self._try_wait(ctl, ctl.wait)
                if reply is None:
                    return
                ctl.wait = None
                out.append((ctl.conn_id, reply))
            if not ctl.queue:
                return
            request = ctl.queue.popleft()
            ctl.queued_bytes -= request.size
            reply = self._dispatch(ctl, request)
            if reply is not None:
                out.append((ctl.conn_id, reply))

    def _try_wait(self, ctl: _Controller, wait: _Wait) -> bytes | None:
        rid = wait.request.id
        if wait.kind == "hsm":
            try:
                done = self._hsm_step(wait)
            except (_Refused, StationError) as exc:
                return _error(ctl, rid, str(exc), log=self.log)
            if not done:
                return None
            ctl.state = HARDWARE_READY
            return _reply(ctl, wait.request, {}, log=self.log)
        job = wait.job
        assert job is not None
        if job.running:
            return None
        if job.failed:
            return _error(ctl, rid, job.failed, log=self.log)
        if wait.kind == "feedback":
            fields = {"rampId": job.csi_id, "values": job.values, "time": job.time}
        else:
            fields = self._job_fields(job)
        return _reply(ctl, wait.request, fields, log=self.log)

    # ------------------------------------------------------------ helpers

    def _require(self, ctl: _Controller, *states: str, action: str) -> None:
        if ctl.state not in states:
            need = " or ".join(states)
            raise _Refused(f"{action} needs state {need} (state is {ctl.state})")

    def _signal_map(self) -> dict[str, SignalInfo]:
        return {s.name: s for s in self.station.signals()}

    def _capture(self, ctl: _Controller) -> tuple[list[float | None], float]:
        raw = self.station.read([f.signal for f in ctl.feedback])
        values = [
            _finite_or_none(units.convert(v, f.dimension, f.station_unit, f.unit))
            for v, f in zip(raw, ctl.feedback, strict=True)
        ]
        return values, self.station.time() - ctl.time_origin

    @staticmethod
    def _job_fields(job: _Job) -> dict[str, Any]:
        key = "rampId" if job.kind == "ramp" else "profileId"
        return {key: job.csi_id, "done": True, "values": job.values, "time": job.time}

    def _new_job(self, ctl: _Controller, job: _Job) -> None:
        """Start ``job``; a still-running older job of this client is superseded by it."""
        self._start_segment(ctl, job)  # StationError leaves everything as it was
        for old in ctl.running_jobs():
            old.failed = f"{old.kind} {old.csi_id} was superseded by {job.kind} {job.csi_id}"
        ctl.jobs[job.csi_id] = job
        ctl.active.append(job)
        ctl.next_id += 1
        while len(ctl.jobs) > KEEP_FEEDBACK:
            ctl.jobs.popitem(last=False)

    def _start_segment(self, ctl: _Controller, job: _Job) -> None:
        self._ensure_modes(ctl)
        targets = job.segments[job.next_segment]
        job.station_id = self.station.ramp(targets, job.segment_time)
        job.next_segment += 1

    def _ensure_modes(self, ctl: _Controller) -> None:
        active = {c.name: c.active_mode for c in self.station.channels()}
        for dof in ctl.dofs:
            if active.get(dof.channel) != dof.mode:
                self.station.set_control_mode(dof.channel, dof.mode)

    def _targets(self, ctl: _Controller, values: Sequence[float], what: str) -> dict[str, float]:
        if len(values) != len(ctl.dofs):
            raise _Refused(
                f"{what} has {len(values)} channels but the configuration has "
                f"{len(ctl.dofs)} degrees of freedom"
            )
        targets: dict[str, float] = {}
        for i, (v, d) in enumerate(zip(values, ctl.dofs, strict=True)):
            target = units.convert(v, d.dimension, d.unit, d.station_unit)
            low, high = d.fullscale
            if not (math.isfinite(target) and low <= target <= high):  # inf: overflowed
                raise _Refused(
                    f"{what}: value {i} ({v!r} {d.unit}, DOF {_quote(d.name)}) is beyond the "
                    f"full scale of {d.signal!r} ({low:g} to {high:g} {d.station_unit})"
                )
            targets[d.channel] = target
        return targets

    def _check_time(self, seconds: float, what: str) -> None:
        """Refuse a segment time the station cannot count in ticks."""
        if seconds * self.station.system_rate > MAX_RAMP_TICKS:
            raise _Refused(
                f"{what} of {seconds!r} s is too long (at most 2**53 ticks of the "
                f"{self.station.system_rate:g} Hz system rate)"
            )

    # ------------------------------------------------------------ poll work

    def _check_hydraulics(self, out: list[tuple[Hashable, bytes]]) -> None:
        live = [c for c in self._ctl.values() if c.state in (HARDWARE_READY, TEST_RUNNING)]
        if not live or self.station.hsm_state() == "high":
            return
        causes = self.station.interlocks()
        reason = "hydraulic power lost" + (f" ({'; '.join(causes)})" if causes else "")
        for ctl in live:
            ctl.state = READY
            for job in ctl.running_jobs():
                job.failed = f"{job.kind} {job.csi_id} did not complete: {reason}"
            if ctl.events:
                out.append((ctl.conn_id, wire.encode_event("error", message=reason, state=READY)))

    def _advance_jobs(self, ctl: _Controller, out: list[tuple[Hashable, bytes]]) -> None:
        for job in ctl.running_jobs():
            assert job.station_id is not None
            if not self.station.ramp_done(job.station_id):
                continue
            if job.next_segment < len(job.segments):
                try:
                    self._start_segment(ctl, job)
                except Exception as exc:  # StationError or a station bug: stop, do not spin
                    job.failed = f"profile {job.csi_id} stopped at point {job.next_segment}: {exc}"
                continue
            job.values, job.time = self._capture(ctl)
            job.done = True
            if job.notify and ctl.events:
                name = "rampComplete" if job.kind == "ramp" else "profileComplete"
                out.append(
                    (
                        ctl.conn_id,
                        wire.encode_event(name, state=ctl.state, **self._job_fields(job)),
                    )
                )

    def _hsm_step(self, wait: _Wait) -> bool:
        """Move the HSM off -> low -> high; True once it is high."""
        hsm = self.station.hsm_state()
        if hsm == "high":
            return True
        if wait.hsm_stage == "low" and hsm == "low":
            self.station.request_hsm("high")
            wait.hsm_stage = "high"
            return False
        if hsm == "off":
            causes = self.station.interlocks()
            if causes:
                raise _Refused(f"hydraulics did not start: {'; '.join(causes)}")
        if self.station.time() > wait.deadline:
            raise _Refused(f"HSM did not reach high within {self.hsm_timeout:g} s (it is {hsm})")
        return False

    # ------------------------------------------------------------ ops

    def _hello(self, ctl: _Controller, req: Request) -> dict[str, Any]:
        p = req.params
        if p.get("protocol", wire.PROTOCOL) != wire.PROTOCOL:
            raise _Refused(f"this server speaks {wire.PROTOCOL!r}, not {_quote(p['protocol'])}")
        if p.get("version", wire.VERSION) != wire.VERSION:
            raise _Refused(
                f"protocol version {p['version']} is not supported (server has {wire.VERSION})"
            )
        ctl.events = bool(p.get("events", False))
        ctl.crlf = bool(p.get("crlf", False))
        return {
            "protocol": wire.PROTOCOL,
            "version": wire.VERSION,
            "server": f"vcontroller {__version__}",
            "station": self.station.name,
            "systemRate": self.station.system_rate,
            "events": ctl.events,
            "crlf": ctl.crlf,
        }

    def _get_stations(self, ctl: _Controller, req: Request) -> dict[str, Any]:
        return {"stations": [self.station.name]}

    def _get_station_name(self, ctl: _Controller, req: Request) -> dict[str, Any]:
        return {"name": ctl.station_name}

    def _set_station_name(self, ctl: _Controller, req: Request) -> dict[str, Any]:
        name = req.params["name"]
        if name != self.station.name:
            raise _Refused(
                f"unknown station {_quote(name)} (this server runs {self.station.name!r})"
            )
        ctl.station_name = name
        return {"name": name}

    def _get_control_channels(self, ctl: _Controller, req: Request) -> dict[str, Any]:
        return {
            "channels": [
                {
                    "name": c.name,
                    "modes": [{"name": m.name, "feedbackSignal": m.feedback} for m in c.modes],
                    "activeMode": c.active_mode,
                }
                for c in self.station.channels()
            ]
        }

    def _get_signals(self, ctl: _Controller, req: Request) -> dict[str, Any]:
        return {
            "signals": [
                {"name": s.name, "dimension": s.dimension, "unit": s.unit}
                for s in self.station.signals()
            ]
        }

    def _get_dimensions(self, ctl: _Controller, req: Request) -> dict[str, Any]:
        return {
            "dimensions": [
                {"name": d, "defaultUnit": units.system_unit(d), "units": list(units.units(d))}
                for d in units.dimensions()
            ]
        }

    def _load_configuration(self, ctl: _Controller, req: Request) -> dict[str, Any]:
        self._require(ctl, INITIAL, READY, action="loadConfiguration")
        cfg = Configuration.fromDict(req.params["configuration"])
        cfg.check()
        dofs, feedback = self._validate(cfg)
        ctl.config, ctl.dofs, ctl.feedback = cfg, dofs, feedback
        ctl.forget_jobs()
        ctl.state = READY
        return {"degreesOfFreedom": len(dofs), "feedbackSignals": len(feedback)}

    def _unit_for(self, cfg: Configuration, dimension: str, user: str) -> str:
        du = cfg.dimensionUnits.find(dimension)
        if du is None:
            raise _Refused(
                f"configuration: DimensionUnitSet has no unit for dimension {_quote(dimension)} "
                f"(needed by {user})"
            )
        return du.unit

    def _validate(self, cfg: Configuration) -> tuple[list[_Dof], list[_Feedback]]:
        """Check the configuration against the station; everything a ramp needs, resolved."""
        for du in cfg.dimensionUnits:
            try:
                units.canonical_dimension(du.dimension)
            except units.UnitError:
                continue  # dimensions this station never uses do not matter
            _check_unit(
                du.dimension, du.unit, f"configuration: DimensionUnit {_quote(du.dimension)}"
            )
        channels = {c.name: c for c in self.station.channels()}
        signals = self._signal_map()
        station = self.station.name
        dofs: list[_Dof] = []
        used: dict[str, str] = {}
        for dof in cfg.degreesOfFreedom():
            ch = channels.get(dof.mts793ControlChannel)
            if ch is None:
                raise _Refused(
                    f"configuration: DOF {_quote(dof.name)} names control channel "
                    f"{_quote(dof.mts793ControlChannel)}, which station {station!r} does not "
                    f"have (channels: {', '.join(channels) or 'none'})"
                )
            if ch.name in used:
                raise _Refused(
                    f"configuration: DOFs {_quote(used[ch.name])} and {_quote(dof.name)} both "
                    f"drive control channel {ch.name!r}"
                )
            used[ch.name] = dof.name
            mode = next((m for m in ch.modes if m.name == dof.mts793ControlMode), None)
            if mode is None:
                raise _Refused(
                    f"configuration: DOF {_quote(dof.name)} asks for control mode "
                    f"{_quote(dof.mts793ControlMode)}, which channel {ch.name!r} does not have "
                    f"(modes: {', '.join(m.name for m in ch.modes) or 'none'})"
                )
            sig = signals.get(mode.feedback)
            if sig is None:
                raise _Refused(
                    f"station: control mode {mode.name!r} of channel {ch.name!r} uses "
                    f"feedback {mode.feedback!r}, which is not a station signal"
                )
            dim = _check_unit(sig.dimension, sig.unit, f"station: signal {sig.name!r}")
            unit = self._unit_for(cfg, dim, f"DOF {_quote(dof.name)}")
            dofs.append(
                _Dof(
                    dof.name, ch.name, mode.name, sig.name, dim, unit, sig.unit,
                    (sig.fullscale_min, sig.fullscale_max),
                )
            )
        feedback: list[_Feedback] = []
        for fb in cfg.feedbackSignals():
            sig = signals.get(fb.mts793Signal)
            if sig is None:
                raise _Refused(
                    f"configuration: feedback signal {_quote(fb.name)} names 793 signal "
                    f"{_quote(fb.mts793Signal)}, which station {station!r} does not have"
                )
            dim = _check_unit(sig.dimension, sig.unit, f"station: signal {sig.name!r}")
            unit = self._unit_for(cfg, dim, f"feedback signal {_quote(fb.name)}")
            feedback.append(_Feedback(fb.name, sig.name, dim, unit, sig.unit))
        return dofs, feedback

    def _get_configuration(self, ctl: _Controller, req: Request) -> dict[str, Any]:
        if ctl.config is None:
            raise _Refused("no configuration is loaded")
        return {"configuration": ctl.config.toDict()}

    def _get_state(self, ctl: _Controller, req: Request) -> dict[str, Any]:
        return {}

    def _reset(self, ctl: _Controller, req: Request) -> dict[str, Any]:
        if ctl.state in (HARDWARE_READY, TEST_RUNNING):
            self.station.request_hsm("off")
        ctl.state = INITIAL
        ctl.config, ctl.dofs, ctl.feedback = None, [], []
        ctl.forget_jobs()
        return {}

    def _start_hardware(self, ctl: _Controller, req: Request) -> dict[str, Any] | None:
        self._require(ctl, READY, action="startHardware")
        hsm = self.station.hsm_state()
        if hsm == "high":
            ctl.state = HARDWARE_READY
            return {}
        wait = _Wait(req, "hsm", deadline=self.station.time() + self.hsm_timeout)
        if hsm == "off":
            self.station.request_hsm("low")
            wait.hsm_stage = "low"
        else:
            self.station.request_hsm("high")
            wait.hsm_stage = "high"
        if self._hsm_step(wait):
            ctl.state = HARDWARE_READY
            return {}
        ctl.wait = wait
        return None

    def _start_test(self, ctl: _Controller, req: Request) -> dict[str, Any]:
        self._require(ctl, HARDWARE_READY, action="startTest")
        for other in self._ctl.values():
            if other is not ctl and other.state == TEST_RUNNING:
                raise _Refused(f"another CSI client ({other.conn_id!r}) is running a test")
        causes = self.station.interlocks()
        if causes:
            raise _Refused(f"cannot start the test: {'; '.join(causes)}")
        self._ensure_modes(ctl)
        ctl.state = TEST_RUNNING
        return {}

    def _stop_test(self, ctl: _Controller, req: Request) -> dict[str, Any]:
        self._require(ctl, TEST_RUNNING, action="stopTest")
        ctl.state = HARDWARE_READY
        return {}

    def _stop_hardware(self, ctl: _Controller, req: Request) -> dict[str, Any]:
        self._require(ctl, HARDWARE_READY, TEST_RUNNING, action="stopHardware")
        self.station.request_hsm("off")
        ctl.state = READY
        for job in ctl.running_jobs():
            job.failed = f"{job.kind} {job.csi_id} did not complete: hardware stopped"
        return {}

    def _reset_time(self, ctl: _Controller, req: Request) -> dict[str, Any]:
        ctl.time_origin = self.station.time()
        return {}

    def _run_ramp(self, ctl: _Controller, req: Request) -> dict[str, Any] | None:
        self._require(ctl, TEST_RUNNING, action="runRamp")
        ramp_time = req.params["rampTime"]
        if ramp_time < 0.0:
            raise _Refused(f"rampTime must not be negative (got {ramp_time!r})")
        self._check_time(ramp_time, "rampTime")
        targets = self._targets(ctl, req.params["values"], "ramp")
        wait = req.params.get("wait", False)
        job = _Job(ctl.next_id, "ramp", [targets], ramp_time, notify=not wait)
        self._new_job(ctl, job)
        if wait:
            ctl.wait = _Wait(req, "job", job=job)
            return None
        return {"rampId": job.csi_id, "done": False}

    def _run_profile(self, ctl: _Controller, req: Request) -> dict[str, Any] | None:
        self._require(ctl, TEST_RUNNING, action="runProfile")
        delta_t = req.params["deltaT"]
        if delta_t <= 0.0:
            raise _Refused(f"deltaT must be positive (got {delta_t!r})")
        self._check_time(delta_t, "deltaT")
        points = req.params["points"]
        if not points:
            raise _Refused("profile has no points")
        segments = [self._targets(ctl, p, f"profile point {i}") for i, p in enumerate(points)]
        wait = req.params.get("wait", False)
        job = _Job(ctl.next_id, "profile", segments, delta_t, notify=not wait)
        self._new_job(ctl, job)
        if wait:
            ctl.wait = _Wait(req, "job", job=job)
            return None
        return {"profileId": job.csi_id, "done": False}

    def _job(self, ctl: _Controller, csi_id: int) -> _Job:
        job = ctl.jobs.get(csi_id)
        if job is not None:
            return job
        if 0 < csi_id < ctl.next_id:
            raise _Refused(
                f"feedback of ramp {csi_id} is no longer kept (only the last {KEEP_FEEDBACK})"
            )
        raise _Refused(f"unknown ramp id {csi_id}")

    def _ramp_status(self, ctl: _Controller, req: Request) -> dict[str, Any]:
        job = self._job(ctl, req.params["rampId"])
        status: dict[str, Any] = {"rampId": job.csi_id, "kind": job.kind, "done": job.done}
        if job.failed:
            status["failed"] = job.failed
        return status

    def _acquire_feedback(self, ctl: _Controller, req: Request) -> dict[str, Any] | None:
        self._require(ctl, READY, HARDWARE_READY, TEST_RUNNING, action="acquireFeedback")
        rid = req.params["rampId"]
        if rid == -1:
            values, t = self._capture(ctl)
            return {"rampId": -1, "values": values, "time": t}
        job = self._job(ctl, rid)
        if job.failed:
            raise _Refused(job.failed)
        if job.running:
            ctl.wait = _Wait(req, "feedback", job=job)
            return None
        return {"rampId": rid, "values": job.values, "time": job.time}
