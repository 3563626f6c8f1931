"""The CSI controller: ``Mts::ICsiController`` talking to a station over TCP.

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
from collections import OrderedDict
from collections.abc import MutableSequence
from typing import Any, Protocol

from vcontroller.csi import protocol
from vcontroller.csi.checks import finite
from vcontroller.csi.config import Configuration, CsiList
from vcontroller.csi.errors import CsiException
from vcontroller.csi.link import Link, ReplyFields, resolve_address
from vcontroller.csi.objects import (
    ControlChannelList,
    DimensionList,
    Mts793ControlChannel,
    Mts793ControlMode,
    Mts793Dimension,
    Mts793Signal,
    Mts793Station,
    SignalList,
    StationList,
)
from vcontroller.csi.profiles import Profile, Ramp
from vcontroller.csi.protocol import Event

__all__ = ["CsiController", "CsiControllerState", "CsiCtlrEvents", "EventSink"]


class CsiControllerState(enum.IntEnum):
    """The CSI controller states, with the C++ enumerator names."""

    CsiCtlrInitial = 0
    CsiCtlrReady = 1
    CsiCtlrHardwareReady = 2
    CsiCtlrTestRunning = 3

    @classmethod
    def fromWire(cls, name: object) -> CsiControllerState:
        """Map the wire name ("Initial", "Ready", ...) to the enum member.

        Parameters
        ----------
        name : object
            The ``state`` field of a reply or event.

        Returns
        -------
        CsiControllerState
            The member (CsiException for a name the protocol does not have).
        """
        try:
            return cls["CsiCtlr" + str(name)]
        except KeyError:
            raise CsiException(f"station reported an unknown CSI state {name!r}") from None


class CsiCtlrEvents:
    """``ICsiCtlrEvents``: subclass and override what you need (any object with these works)."""

    def rampComplete(self, ctlr: CsiController, rampId: int, vals: list[float]) -> None:
        """A ramp run without waiting finished.

        Parameters
        ----------
        ctlr : CsiController
            The controller that ran it.
        rampId : int
            The id ``runRamp`` returned.
        vals : list of float
            Its feedback at completion (configuration order and units; NaN = invalid).
        """

    def profileComplete(self, ctlr: CsiController, profileId: int, vals: list[float]) -> None:
        """A profile run without waiting finished.

        Parameters
        ----------
        ctlr : CsiController
            The controller that ran it.
        profileId : int
            The id ``runProfile`` returned.
        vals : list of float
            The feedback at its last point.
        """

    def error(self, msg: str) -> None:
        """Something went wrong asynchronously (e.g. hydraulics tripped during a ramp).

        Parameters
        ----------
        msg : str
            The station's message.
        """


class EventSink(Protocol):
    """What ``setEventHandler`` accepts: any object with CsiCtlrEvents' three methods."""

    def rampComplete(self, ctlr: CsiController, rampId: int, vals: list[float]) -> None: ...
    def profileComplete(self, ctlr: CsiController, profileId: int, vals: list[float]) -> None: ...
    def error(self, msg: str) -> None: ...


class CsiController:
    """``ICsiController`` talking to a station's CSI port.

    Connects lazily on the first call that needs the station (``connect()`` forces it).  A
    lost connection resets this controller to Initial, as the station forgets it too.

    Parameters
    ----------
    host : str, optional
        The station's host; default from ``$VCONTROLLER_CSI`` ("host:port"), else
        127.0.0.1.
    port : int, optional
        The CSI port; default from ``$VCONTROLLER_CSI``, else 7930.
    timeout : float
        Seconds to wait for a reply (a ramp's own time is added when a call waits for it).
    """

    FEEDBACK_CACHE = 64  # completed ramps whose feedback is kept client-side

    def __init__(
        self, host: str | None = None, port: int | None = None, timeout: float = 30.0
    ) -> None:
        self.host, self.port = resolve_address(host, port)
        self.timeout = finite(timeout, "timeout")
        self._link: Link | None = None
        self._config = Configuration()
        self._state = CsiControllerState.CsiCtlrInitial
        self._handler: EventSink | None = None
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
        link = Link(self.host, self.port, self.timeout)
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
        rid, line = link.request(op, params)  # too large: refused here, the link stays up
        try:
            reply, events = link.call(rid, line, op, self.timeout if timeout is None else timeout)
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
        return ReplyFields(op, reply.fields)

    # ------------------------------------------------------------ events

    def getEventHandler(self) -> EventSink | None:
        """The event handler (None: no callbacks)."""
        return self._handler

    def setEventHandler(self, handler: EventSink | None) -> None:
        """Set the callbacks for rampComplete / profileComplete / error.

        Parameters
        ----------
        handler : EventSink or None
            A CsiCtlrEvents (or any object with its methods); None: no callbacks.
        """
        self._handler = handler

    def processEvents(self, timeout: float = 0.0) -> int:
        """Extension: deliver the events arriving within ``timeout`` s to the handler.

        Parameters
        ----------
        timeout : float
            Seconds to wait when no event is waiting already.

        Returns
        -------
        int
            How many events were delivered.
        """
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
        """The stations the server runs (one: the station the port belongs to)."""
        return StationList(Mts793Station(str(n)) for n in self._call("getStations")["stations"])

    def getStationName(self) -> str:
        """The station this controller talks to."""
        if not self._station_name:
            self._station_name = str(self._call("getStationName")["name"])
        return self._station_name

    def setStationName(self, name: str) -> None:
        """Choose the station; the server refuses a name other than its station's.

        Parameters
        ----------
        name : str
            The station's name, as ``getStations`` lists it.
        """
        if not isinstance(name, str):
            raise CsiException(f"station name must be a string, not {type(name).__name__}")
        self._call("setStationName", name=name)
        self._station_name = name

    def getControlChannels(self) -> CsiList[Mts793ControlChannel]:
        """The station's control channels with their modes."""
        out = ControlChannelList()
        for c in self._call("getControlChannels")["channels"]:
            modes = tuple(Mts793ControlMode(m["name"], m["feedbackSignal"]) for m in c["modes"])
            out.add(Mts793ControlChannel(c["name"], modes, c.get("activeMode", "")))
        return out

    def getSignals(self) -> CsiList[Mts793Signal]:
        """The station's signals with their dimensions and station units."""
        return SignalList(
            Mts793Signal(s["name"], s["dimension"], s.get("unit", ""))
            for s in self._call("getSignals")["signals"]
        )

    def getDimensions(self) -> CsiList[Mts793Dimension]:
        """The dimensions the station converts, with their units."""
        return DimensionList(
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

        Parameters
        ----------
        cfg : str, os.PathLike or Configuration
            The file, or a configuration (copied: later changes to it do not count).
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
        """Write the loaded configuration as a ``.mtscs`` file.

        Parameters
        ----------
        fileName : str or os.PathLike
            The file.
        """
        self._config.save(fileName)

    # ------------------------------------------------------------ state

    def getState(self) -> CsiControllerState:
        """The controller's state, as the station reports it (asks when connected)."""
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
        """HardwareReady -> TestRunning: ramps may run (one test per station at a time)."""
        self._call("startTest")

    def stopTest(self) -> None:
        """TestRunning -> HardwareReady; the actuators hold their command."""
        self._call("stopTest")

    def stopHardware(self) -> None:
        """Hydraulics off (HSM off); back to Ready."""
        self._call("stopHardware")

    def resetTime(self) -> None:
        """Feedback times (getFeedbackTime) count from now."""
        self._call("resetTime")

    # ------------------------------------------------------------ ramps

    def _dofcount(self) -> int:
        n = len(self._config.degreesOfFreedom())
        if n == 0:
            raise CsiException("no configuration is loaded")
        return n

    def runRamp(self, ramp: Ramp) -> int:
        """Start ``ramp`` (waits for completion when the ramp says so).

        Parameters
        ----------
        ramp : Ramp
            One target per DOF of the configuration.

        Returns
        -------
        int
            The ramp's id, for ``acquireFeedback`` and ``rampStatus``.
        """
        if not isinstance(ramp, Ramp):
            raise CsiException(f"runRamp needs a Ramp, not {type(ramp).__name__}")
        ndof = self._dofcount()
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
        """Run the profile's points, each reached in deltaT s.

        Parameters
        ----------
        profile : Profile
            Its points, one value per DOF each.

        Returns
        -------
        int
            The profile's id (ramp and profile ids share one sequence).
        """
        if not isinstance(profile, Profile):
            raise CsiException(f"runProfile needs a Profile, not {type(profile).__name__}")
        ndof = self._dofcount()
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
        """Extension: whether ramp (or profile) ``rampId`` has completed.

        Parameters
        ----------
        rampId : int
            An id from ``runRamp`` or ``runProfile``.

        Returns
        -------
        bool
            True once it has completed (CsiException when it never will).
        """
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
        signal reads NaN.  Waits while the ramp is still running.

        Parameters
        ----------
        rampId : int
            An id from ``runRamp`` or ``runProfile``, or -1 for the current values.
        vals : mutable sequence of float, optional
            A list or array of at least as many values, filled in like the C++
            ``double*``.

        Returns
        -------
        list of float or bool
            The values; True when they were written into ``vals``.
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

