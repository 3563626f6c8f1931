"""The CSI controller client: ``Mts::ICsiController`` and friends, over TCP to a station.

Mirrors ``MtsCsi.h`` so OpenFresco-style code ports line by line::

    ctl = CsiFactory.newController()               # host/port args or $VCONTROLLER_CSI
    ctl.loadConfiguration("OpenFresco_mNEES.mtscs")
    ctl.startHardware(); ctl.startTest()
    ramp = CsiFactory.newRamp()
    ramp.setWaitUntilCompletion(True); ramp.setChannelCount(1); ramp.setRampTime(0.01)
    ramp[0] = 0.1                                   # in the DimensionUnitSet's units
    rid = ctl.runRamp(ramp)
    fb = [0.0, 0.0]; ctl.acquireFeedback(rid, fb)   # or: fb = ctl.acquireFeedback(rid)
    ctl.stopTest(); ctl.stopHardware(); ctl.reset()

The client is synchronous and thread-free: a call sends one request and waits for its reply.
Events (``rampComplete`` for ramps run without waiting, asynchronous ``error``) are read with
the replies and delivered to the event handler after the call that read them returns, or
from ``processEvents()``.  The station is the authority on state; every reply updates the
cached ``getState()`` answer.
"""

from __future__ import annotations

import enum
import math
import os
import select
import socket
import time
from collections import OrderedDict, deque
from collections.abc import Iterable, MutableSequence, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from vcontroller.csi import protocol
from vcontroller.csi.config import Configuration, CsiList
from vcontroller.csi.errors import CsiException, CsiIndexError
from vcontroller.csi.protocol import Event, LineBuffer, ProtocolError, Reply

__all__ = [
    "CsiController",
    "CsiControllerState",
    "CsiCtlrEvents",
    "CsiProfileDataType",
    "Mts793ControlChannel",
    "Mts793ControlMode",
    "Mts793Dimension",
    "Mts793Signal",
    "Mts793Station",
    "Mts793Unit",
    "Profile",
    "Ramp",
]

ENV_ADDRESS = "VCONTROLLER_CSI"
DEFAULT_HOST = "127.0.0.1"


class CsiControllerState(enum.IntEnum):
    """The CSI controller states, with the C++ enumerator names."""

    CsiCtlrInitial = 0
    CsiCtlrReady = 1
    CsiCtlrHardwareReady = 2
    CsiCtlrTestRunning = 3

    @classmethod
    def fromWire(cls, name: object) -> CsiControllerState:
        """Map the wire name ("Initial", "Ready", ...) to the enum member."""
        try:
            return cls["CsiCtlr" + str(name)]
        except KeyError:
            raise CsiException(f"station reported an unknown CSI state {name!r}") from None


class CsiProfileDataType(enum.IntEnum):
    """Profile file formats: CSV rows of channel values, optionally led by a time column."""

    CsiProfileData_CSV = 0
    CsiProfileData_CSVwithTime = 1


def _finite(value: object, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise CsiException(f"{what} must be a number, not {type(value).__name__}")
    result = float(value)
    if not math.isfinite(result):
        raise CsiException(f"{what} must be finite (got {result!r})")
    return result


def _count(value: object, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise CsiException(f"{what} must be a non-negative int (got {value!r})")
    return value


# ------------------------------------------------------------------ ramps and profiles


class Ramp:
    """``ICsiRamp``: one target per DOF (DimensionUnitSet units), reached in rampTime s."""

    def __init__(self, channelCount: int = 0, rampTime: float = 0.0, wait: bool = False) -> None:
        self._values: list[float] = []
        self._ramp_time = 0.0
        self._wait = False
        self.setChannelCount(channelCount)
        self.setRampTime(rampTime)
        self.setWaitUntilCompletion(wait)

    def getRampTime(self) -> float:
        return self._ramp_time

    def setRampTime(self, rampTime: float) -> None:
        """Ramp duration in seconds (>= 0)."""
        t = _finite(rampTime, "rampTime")
        if t < 0.0:
            raise CsiException(f"rampTime must not be negative (got {t!r})")
        self._ramp_time = t

    def getChannelCount(self) -> int:
        return len(self._values)

    def setChannelCount(self, channelCount: int) -> None:
        """Resize; existing targets are kept, new ones are 0."""
        n = _count(channelCount, "channelCount")
        self._values = (self._values + [0.0] * n)[:n]

    def getWaitUntilCompletion(self) -> bool:
        return self._wait

    def setWaitUntilCompletion(self, wait: bool) -> None:
        """True: runRamp returns only once the ramp is done."""
        self._wait = bool(wait)

    def values(self) -> list[float]:
        """A copy of the targets."""
        return list(self._values)

    def setValues(self, values: Iterable[float]) -> None:
        """Set all targets at once (also sets the channel count)."""
        self._values = [_finite(v, f"ramp value {i}") for i, v in enumerate(values)]

    def _index(self, i: int) -> int:
        if isinstance(i, bool) or not isinstance(i, int):
            raise CsiException(f"ramp index must be an int, not {type(i).__name__}")
        if not 0 <= i < len(self._values):
            raise CsiIndexError(
                f"ramp channel {i} out of range (channel count {len(self._values)})"
            )
        return i

    def __getitem__(self, i: int) -> float:
        return self._values[self._index(i)]

    def __setitem__(self, i: int, value: float) -> None:
        self._values[self._index(i)] = _finite(value, f"ramp value {i}")

    def __len__(self) -> int:
        return len(self._values)

    def __repr__(self) -> str:
        return f"Ramp(values={self._values!r}, rampTime={self._ramp_time!r}, wait={self._wait})"


class Profile:
    """``ICsiProfile``: points at a fixed ``deltaT``, each reached by a ramp of deltaT s.

    ``point(ch, pt)`` reads a value; since Python has no ``double&`` use
    ``setPoint(ch, pt, v)`` or ``profile[ch, pt] = v`` to write one.
    """

    def __init__(self, channelCount: int = 0, pointCount: int = 0, deltaT: float = 0.01) -> None:
        self._channels = 0
        self._points: list[list[float]] = []
        self._delta_t = 0.01
        self.WaitUntilCompletion = False
        self.setChannelCount(channelCount)
        self.setPointCount(pointCount)
        self.setDeltaT(deltaT)

    def getDeltaT(self) -> float:
        return self._delta_t

    def setDeltaT(self, deltaT: float) -> None:
        """Time between points in seconds (> 0)."""
        t = _finite(deltaT, "deltaT")
        if t <= 0.0:
            raise CsiException(f"deltaT must be positive (got {t!r})")
        self._delta_t = t

    def getChannelCount(self) -> int:
        return self._channels

    def setChannelCount(self, channelCount: int) -> None:
        n = _count(channelCount, "channelCount")
        self._points = [(row + [0.0] * n)[:n] for row in self._points]
        self._channels = n

    def getPointCount(self) -> int:
        return len(self._points)

    def setPointCount(self, pointCount: int) -> None:
        n = _count(pointCount, "pointCount")
        self._points = (self._points + [[0.0] * self._channels for _ in range(n)])[:n]

    def getWaitUntilCompletion(self) -> bool:
        return self.WaitUntilCompletion

    def setWaitUntilCompletion(self, wait: bool) -> None:
        self.WaitUntilCompletion = bool(wait)

    def _at(self, ch: int, pt: int) -> tuple[int, int]:
        for v, n, what in ((ch, self._channels, "channel"), (pt, len(self._points), "point")):
            if isinstance(v, bool) or not isinstance(v, int):
                raise CsiException(f"profile {what} index must be an int")
            if not 0 <= v < n:
                raise CsiIndexError(f"profile {what} {v} out of range ({what} count {n})")
        return ch, pt

    def point(self, ch: int, pt: int) -> float:
        c, p = self._at(ch, pt)
        return self._points[p][c]

    def setPoint(self, ch: int, pt: int, value: float) -> None:
        c, p = self._at(ch, pt)
        self._points[p][c] = _finite(value, f"profile point ({ch}, {pt})")

    def __getitem__(self, key: tuple[int, int]) -> float:
        return self.point(*key)

    def __setitem__(self, key: tuple[int, int], value: float) -> None:
        self.setPoint(key[0], key[1], value)

    def points(self) -> list[list[float]]:
        """A copy of all points, ``[point][channel]``."""
        return [list(row) for row in self._points]

    def setPoints(self, points: Iterable[Sequence[float]]) -> None:
        """Replace all points (sets point and channel counts)."""
        rows = [
            [_finite(v, f"profile point ({c}, {p})") for c, v in enumerate(row)]
            for p, row in enumerate(points)
        ]
        widths = {len(r) for r in rows}
        if len(widths) > 1:
            raise CsiException(f"profile rows have different lengths {sorted(widths)}")
        self._points = rows
        self._channels = widths.pop() if widths else self._channels

    def clear(self) -> None:
        """Drop all points (channel count and deltaT stay)."""
        self._points = []

    def load(self, dataType: CsiProfileDataType, fileName: str | os.PathLike[str]) -> None:
        """Read CSV (rows = points); with time, deltaT comes from the time column."""
        path = os.fspath(fileName)
        try:
            text = Path(path).read_text(encoding="utf-8")
        except OSError as exc:
            raise CsiException(f"cannot read profile {path!r}: {exc.strerror}") from None
        with_time = CsiProfileDataType(dataType) is CsiProfileDataType.CsiProfileData_CSVwithTime
        rows: list[list[float]] = []
        times: list[float] = []
        for lineno, line in enumerate(text.splitlines(), 1):
            line = line.strip()
            if not line or line.startswith("#"):
                continue
            try:
                nums = [float(f) for f in line.split(",")]
            except ValueError:
                raise CsiException(f"{path}:{lineno}: not a row of numbers: {line!r}") from None
            if not all(math.isfinite(v) for v in nums):
                raise CsiException(f"{path}:{lineno}: non-finite value")
            if with_time:
                if len(nums) < 2:
                    raise CsiException(f"{path}:{lineno}: expected time and at least one channel")
                times.append(nums[0])
                nums = nums[1:]
            if rows and len(nums) != len(rows[0]):
                raise CsiException(
                    f"{path}:{lineno}: {len(nums)} channels, earlier rows have {len(rows[0])}"
                )
            rows.append(nums)
        delta_t = self._delta_t
        if with_time and len(times) >= 2:
            delta_t = times[1] - times[0]
            for i in range(1, len(times)):
                step = times[i] - times[i - 1]
                if delta_t <= 0.0 or abs(step - delta_t) > 1e-6 * delta_t:
                    raise CsiException(f"{path}: time column is not evenly spaced at row {i + 1}")
        self.setPoints(rows)
        self.setDeltaT(delta_t)

    def save(self, dataType: CsiProfileDataType, fileName: str | os.PathLike[str]) -> None:
        """Write CSV with exact (repr) floats; the time column gives when each point is reached."""
        with_time = CsiProfileDataType(dataType) is CsiProfileDataType.CsiProfileData_CSVwithTime
        lines = []
        for i, row in enumerate(self._points):
            cells = [repr(v) for v in row]
            if with_time:
                cells.insert(0, repr((i + 1) * self._delta_t))
            lines.append(",".join(cells))
        path = os.fspath(fileName)
        try:
            Path(path).write_text("\n".join(lines) + ("\n" if lines else ""), encoding="utf-8")
        except OSError as exc:
            raise CsiException(f"cannot write profile {path!r}: {exc.strerror}") from None


# ------------------------------------------------------------------ 793 station objects


@dataclass(frozen=True, slots=True)
class Mts793Station:
    name: str

    def getName(self) -> str:
        return self.name


@dataclass(frozen=True, slots=True)
class Mts793ControlMode:
    name: str
    feedbackSignal: str

    def getName(self) -> str:
        return self.name

    def getFeedbackSignal(self) -> str:
        return self.feedbackSignal


@dataclass(frozen=True, slots=True)
class Mts793ControlChannel:
    name: str
    modes: tuple[Mts793ControlMode, ...]
    activeMode: str = ""

    def getName(self) -> str:
        return self.name

    def getModes(self) -> CsiList[Mts793ControlMode]:
        return _ModeList(self.modes)

    def getActiveMode(self) -> str:
        """Extension: the mode the channel is in now."""
        return self.activeMode


@dataclass(frozen=True, slots=True)
class Mts793Signal:
    name: str
    dimension: str
    unit: str = ""

    def getName(self) -> str:
        return self.name

    def getDimension(self) -> str:
        return self.dimension

    def getUnit(self) -> str:
        """Extension: the station (system) unit of the signal."""
        return self.unit


@dataclass(frozen=True, slots=True)
class Mts793Unit:
    name: str

    def getName(self) -> str:
        return self.name


@dataclass(frozen=True, slots=True)
class Mts793Dimension:
    name: str
    defaultUnit: str
    units: tuple[str, ...]

    def getName(self) -> str:
        return self.name

    def getDefaultUnit(self) -> Mts793Unit:
        return Mts793Unit(self.defaultUnit)

    def getUnits(self) -> CsiList[Mts793Unit]:
        return _UnitList(Mts793Unit(u) for u in self.units)


class _StationList(CsiList[Mts793Station]):
    item_type = Mts793Station


class _ModeList(CsiList[Mts793ControlMode]):
    item_type = Mts793ControlMode


class _ChannelList(CsiList[Mts793ControlChannel]):
    item_type = Mts793ControlChannel


class _SignalList(CsiList[Mts793Signal]):
    item_type = Mts793Signal


class _UnitList(CsiList[Mts793Unit]):
    item_type = Mts793Unit


class _DimensionList(CsiList[Mts793Dimension]):
    item_type = Mts793Dimension


# ------------------------------------------------------------------ events


class CsiCtlrEvents:
    """``ICsiCtlrEvents``: subclass and override what you need (any object with these works)."""

    def rampComplete(self, ctlr: CsiController, rampId: int, vals: list[float]) -> None:
        """A ramp finished; ``vals`` are its feedback (configuration order and units)."""

    def profileComplete(self, ctlr: CsiController, profileId: int, vals: list[float]) -> None:
        """A profile finished; ``vals`` are the feedback at its last point."""

    def error(self, msg: str) -> None:
        """Something went wrong asynchronously (e.g. hydraulics tripped during a ramp)."""


class _EventSink(Protocol):
    def rampComplete(self, ctlr: CsiController, rampId: int, vals: list[float]) -> None: ...
    def profileComplete(self, ctlr: CsiController, profileId: int, vals: list[float]) -> None: ...
    def error(self, msg: str) -> None: ...


# ------------------------------------------------------------------ the connection


class _Fields(dict[str, Any]):
    """Reply fields; a missing one is a CsiException naming it, not a KeyError."""

    def __init__(self, op: str, fields: Any) -> None:
        super().__init__(fields)
        self.op = op

    def __missing__(self, key: str) -> Any:
        raise CsiException(f"the station's {self.op} reply lacks {key!r}")


def _address(host: str | None, port: int | None) -> tuple[str, int]:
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


class _Link:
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

    def call(self, op: str, timeout: float, params: dict[str, Any]) -> tuple[Reply, list[Event]]:
        rid = self.next_id
        self.next_id += 1
        try:
            self.sock.sendall(protocol.encode_request(rid, op, **params))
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


# ------------------------------------------------------------------ the controller


class CsiController:
    """``ICsiController`` talking to a station's CSI port.

    Connects lazily on the first call that needs the station (``connect()`` forces it).  A
    lost connection resets this controller to Initial, as the station forgets it too.
    """

    FEEDBACK_CACHE = 64  # completed ramps whose feedback is kept client-side

    def __init__(
        self, host: str | None = None, port: int | None = None, timeout: float = 30.0
    ) -> None:
        self.host, self.port = _address(host, port)
        self.timeout = _finite(timeout, "timeout")
        self._link: _Link | None = None
        self._config = Configuration()
        self._state = CsiControllerState.CsiCtlrInitial
        self._handler: _EventSink | None = None
        self._station_name = ""
        self._cache: OrderedDict[int, tuple[list[float], float]] = OrderedDict()
        self._durations: dict[int, float] = {}
        self._feedback_time = math.nan
        self.serverInfo: dict[str, Any] = {}

    # ------------------------------------------------------------ connection

    def connect(self) -> None:
        """Open the connection now and say hello (otherwise the first call does)."""
        if self._link is not None:
            return
        link = _Link(self.host, self.port, self.timeout)
        self._link = link
        reply = self._call(
            "hello",
            protocol="vcontroller-csi",
            version=protocol.VERSION,
            client="vcontroller.csi",
            events=True,
        )
        self.serverInfo = dict(reply)
        self._station_name = str(reply.get("station", ""))

    def close(self) -> None:
        """Close the connection (the station keeps the actuators at their last command)."""
        if self._link is not None:
            self._link.close()
            self._link = None
        self._forget()

    def __enter__(self) -> CsiController:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _forget(self) -> None:
        self._state = CsiControllerState.CsiCtlrInitial
        self._cache.clear()
        self._durations.clear()

    def _call(self, op: str, timeout: float | None = None, **params: Any) -> dict[str, Any]:
        if self._link is None:
            self.connect()
        link = self._link
        assert link is not None
        try:
            reply, events = link.call(op, self.timeout if timeout is None else timeout, params)
        except CsiException:
            link.close()
            self._link = None
            self._forget()
            self._config = Configuration()
            raise
        if "state" in reply.fields:
            self._state = CsiControllerState.fromWire(reply.fields["state"])
        self._dispatch(events)
        if not reply.ok:
            raise CsiException(reply.error)
        return _Fields(op, reply.fields)

    # ------------------------------------------------------------ events

    def getEventHandler(self) -> _EventSink | None:
        return self._handler

    def setEventHandler(self, handler: _EventSink | None) -> None:
        """Callbacks for rampComplete / profileComplete / error (None: no callbacks)."""
        self._handler = handler

    def processEvents(self, timeout: float = 0.0) -> int:
        """Extension: deliver events arriving within ``timeout`` s; returns how many."""
        if self._link is None:
            return 0
        try:
            events = self._link.pending_events(timeout)
        except CsiException:
            self._link.close()
            self._link = None
            self._forget()
            raise
        self._dispatch(events)
        return len(events)

    def _dispatch(self, events: list[Event]) -> None:
        for ev in events:
            f = ev.fields
            if "state" in f:
                self._state = CsiControllerState.fromWire(f["state"])
            if ev.name in ("rampComplete", "profileComplete"):
                key = "rampId" if ev.name == "rampComplete" else "profileId"
                jid = int(f[key])
                vals = self._values(f)
                self._remember(jid, vals, float(f.get("time", math.nan)))
                self._notify(ev.name, jid, vals)
            elif ev.name == "error":
                self._notify("error", 0, [], str(f.get("message", "")))

    def _notify(self, kind: str, jid: int, vals: list[float], msg: str = "") -> None:
        handler = self._handler
        if handler is None:
            return
        callback = getattr(handler, kind, None)
        if callback is None:
            return
        if kind == "error":
            callback(msg)
        else:
            callback(self, jid, list(vals))

    @staticmethod
    def _values(fields: dict[str, Any] | Any) -> list[float]:
        raw = fields.get("values")
        if not isinstance(raw, list):
            raise CsiException("reply carries no feedback values")
        return [math.nan if v is None else float(v) for v in raw]

    def _remember(self, jid: int, vals: list[float], t: float) -> None:
        self._cache[jid] = (vals, t)
        while len(self._cache) > self.FEEDBACK_CACHE:
            self._cache.popitem(last=False)

    # ------------------------------------------------------------ station information

    def getStations(self) -> CsiList[Mts793Station]:
        return _StationList(Mts793Station(str(n)) for n in self._call("getStations")["stations"])

    def getStationName(self) -> str:
        if not self._station_name:
            self._station_name = str(self._call("getStationName")["name"])
        return self._station_name

    def setStationName(self, name: str) -> None:
        self._call("setStationName", name=name)
        self._station_name = name

    def getControlChannels(self) -> CsiList[Mts793ControlChannel]:
        out = _ChannelList()
        for c in self._call("getControlChannels")["channels"]:
            modes = tuple(Mts793ControlMode(m["name"], m["feedbackSignal"]) for m in c["modes"])
            out.add(Mts793ControlChannel(c["name"], modes, c.get("activeMode", "")))
        return out

    def getSignals(self) -> CsiList[Mts793Signal]:
        return _SignalList(
            Mts793Signal(s["name"], s["dimension"], s.get("unit", ""))
            for s in self._call("getSignals")["signals"]
        )

    def getDimensions(self) -> CsiList[Mts793Dimension]:
        return _DimensionList(
            Mts793Dimension(d["name"], d["defaultUnit"], tuple(d["units"]))
            for d in self._call("getDimensions")["dimensions"]
        )

    # ------------------------------------------------------------ configuration

    def getConfiguration(self) -> Configuration:
        """The loaded configuration (empty in state Initial)."""
        return self._config

    def loadConfiguration(self, cfg: str | os.PathLike[str] | Configuration) -> None:
        """Load a ``.mtscs`` file (or a Configuration) and hand it to the station.

        OpenFresco's checks apply (>= 1 control point, each with >= 1 DOF and feedback
        signal); the station then checks channels, modes, signals and units.
        """
        if isinstance(cfg, Configuration):
            new = Configuration.fromDict(cfg.toDict())
            new.fileName = cfg.fileName
        else:
            new = Configuration()
            new.load(cfg)
        new.check()
        self._call("loadConfiguration", configuration=new.toDict())
        self._config = new
        self._cache.clear()

    def saveConfiguration(self, fileName: str | os.PathLike[str]) -> None:
        self._config.save(fileName)

    # ------------------------------------------------------------ state

    def getState(self) -> CsiControllerState:
        if self._link is None:
            return self._state
        self._call("getState")
        return self._state

    def reset(self) -> None:
        """Back to Initial: test stopped, hydraulics off, configuration forgotten."""
        if self._link is not None:
            self._call("reset")
        self._config = Configuration()
        self._forget()

    def startHardware(self) -> None:
        """Hydraulics on (HSM low, then high); returns once the station is at high pressure."""
        self._call("startHardware", timeout=self.timeout * 2)

    def startTest(self) -> None:
        self._call("startTest")

    def stopTest(self) -> None:
        self._call("stopTest")

    def stopHardware(self) -> None:
        self._call("stopHardware")

    def resetTime(self) -> None:
        """Feedback times (getFeedbackTime) count from now."""
        self._call("resetTime")

    # ------------------------------------------------------------ ramps

    def _dof_count(self) -> int:
        n = len(self._config.degreesOfFreedom())
        if n == 0:
            raise CsiException("no configuration is loaded")
        return n

    def runRamp(self, ramp: Ramp) -> int:
        """Start ``ramp`` (waits for completion when the ramp says so); returns its id."""
        if not isinstance(ramp, Ramp):
            raise CsiException(f"runRamp needs a Ramp, not {type(ramp).__name__}")
        ndof = self._dof_count()
        if ramp.getChannelCount() != ndof:
            raise CsiException(
                f"ramp has {ramp.getChannelCount()} channels but the configuration has "
                f"{ndof} degrees of freedom"
            )
        wait = ramp.getWaitUntilCompletion()
        t = ramp.getRampTime()
        reply = self._call(
            "runRamp",
            timeout=self.timeout + (t if wait else 0.0),
            rampTime=t,
            values=ramp.values(),
            wait=wait,
        )
        rid = int(reply["rampId"])
        self._durations[rid] = t
        if reply.get("done"):
            vals = self._values(reply)
            self._remember(rid, vals, float(reply.get("time", math.nan)))
            self._notify("rampComplete", rid, vals)
        return rid

    def runProfile(self, profile: Profile) -> int:
        """Run the profile's points, each reached in deltaT s; returns its id."""
        if not isinstance(profile, Profile):
            raise CsiException(f"runProfile needs a Profile, not {type(profile).__name__}")
        ndof = self._dof_count()
        if profile.getChannelCount() != ndof:
            raise CsiException(
                f"profile has {profile.getChannelCount()} channels but the configuration has "
                f"{ndof} degrees of freedom"
            )
        if profile.getPointCount() == 0:
            raise CsiException("profile has no points")
        wait = profile.getWaitUntilCompletion()
        duration = profile.getDeltaT() * profile.getPointCount()
        reply = self._call(
            "runProfile",
            timeout=self.timeout + (duration if wait else 0.0),
            deltaT=profile.getDeltaT(),
            points=profile.points(),
            wait=wait,
        )
        pid = int(reply["profileId"])
        self._durations[pid] = duration
        if reply.get("done"):
            vals = self._values(reply)
            self._remember(pid, vals, float(reply.get("time", math.nan)))
            self._notify("profileComplete", pid, vals)
        return pid

    def rampStatus(self, rampId: int) -> bool:
        """Extension: True once ramp (or profile) ``rampId`` has completed."""
        if rampId in self._cache:
            return True
        reply = self._call("rampStatus", rampId=rampId)
        if reply.get("failed"):
            raise CsiException(str(reply["failed"]))
        return bool(reply["done"])

    def acquireFeedback(
        self, rampId: int, vals: MutableSequence[float] | Any | None = None
    ) -> list[float] | bool:
        """Feedback captured when ramp ``rampId`` completed (-1: the current values).

        Values follow the configuration's feedback-signal order and units; an invalid
        signal reads NaN.  With ``vals`` (a list or array of at least that length) the
        values are written into it and True is returned, like the C++ ``double*``;
        without it the values are returned.  Waits while the ramp is still running.
        """
        if isinstance(rampId, bool) or not isinstance(rampId, int):
            raise CsiException(f"rampId must be an int, not {type(rampId).__name__}")
        cached = self._cache.get(rampId) if rampId != -1 else None
        if cached is not None:
            values, t = cached
        else:
            timeout = self.timeout + self._durations.get(rampId, 0.0)
            reply = self._call("acquireFeedback", timeout=timeout, rampId=rampId)
            values, t = self._values(reply), float(reply.get("time", math.nan))
            if rampId != -1:
                self._remember(rampId, values, t)
        self._feedback_time = t
        if vals is None:
            return list(values)
        try:
            size = len(vals)
        except TypeError:
            raise CsiException("acquireFeedback buffer must support len() and [i] = v") from None
        if size < len(values):
            raise CsiException(
                f"acquireFeedback buffer holds {size} values, the configuration has "
                f"{len(values)} feedback signals"
            )
        for i, v in enumerate(values):
            vals[i] = v
        return True

    def getFeedbackTime(self) -> float:
        """Extension: station time (s since resetTime) of the last acquired feedback."""
        return self._feedback_time
