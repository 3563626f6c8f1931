"""Sans-IO building blocks shared by every hybrid-simulation protocol.

A protocol *session* turns the bytes one client sends into *events* and turns the station's
answers back into bytes.  It never touches a socket, a clock or the station: the port server
(``vcontroller.ports.server``) owns the sockets and hands events to the station.  That split is
what lets one station serve OpenSees genericClient, OpenFresco ShadowSite / GenericTCP and the
CSI interface with one loop, and lets each protocol be tested byte for byte without a network.

Units: events and answers are in the *client's* (model's) units; the port server converts to
station (system) units with the port's DOF map.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass, field

# OpenFresco's response-type order for size vectors and data blocks (OF_Resp_*).
RESPONSE_TYPES = ("disp", "vel", "accel", "force", "time")


class ProtocolError(Exception):
    """The client sent something the protocol does not allow; the connection must close."""


@dataclass(frozen=True, slots=True)
class Sizes:
    """Block sizes per response type, in RESPONSE_TYPES order (disp, vel, accel, force, time)."""

    ctrl: tuple[int, int, int, int, int]
    daq: tuple[int, int, int, int, int]

    @property
    def ndof(self) -> int:
        """Number of DOFs the client controls (largest non-time control block)."""
        return max(self.ctrl[:4]) if any(self.ctrl[:4]) else max(self.daq[:4])


@dataclass(slots=True, eq=True)
class Setup:
    """The client announced its sizes; the server checks them against the port's DOF map."""

    sizes: Sizes
    data_size: int


@dataclass(slots=True, eq=True)
class Trial:
    """Trial response (command) for the client's DOFs; ``None`` for a block the client omits."""

    disp: tuple[float, ...] | None = None
    vel: tuple[float, ...] | None = None
    accel: tuple[float, ...] | None = None
    force: tuple[float, ...] | None = None
    time: float | None = None


# Query kinds a session may emit.
QUERY_KINDS = (
    "daq",  # all DAQ blocks the sizes ask for (disp, vel, accel, force, time)
    "force",  # resisting forces only
    "disp",
    "vel",
    "accel",
    "time",
    "k_init",  # initial stiffness matrix
    "k_tangent",  # tangent stiffness matrix
    "damp",  # damping matrix
    "mass",  # mass matrix
)


@dataclass(slots=True, eq=True)
class Query:
    """The client waits for data; the server answers with ``session.answer(query, ...)``.

    Replies go out in the order the queries arrived, and a query that follows a Trial is
    answered only once the station has finished ramping to that trial.
    """

    kind: str
    tag: int = 0  # protocol-specific (e.g. a CSI ramp id)


@dataclass(slots=True, eq=True)
class Commit:
    """The client committed its step (time in model units when the protocol carries it)."""

    time: float | None = None


@dataclass(slots=True, eq=True)
class Send:
    """Bytes to send right away, in order with the other replies (handshakes, DIE replies)."""

    data: bytes


@dataclass(slots=True, eq=True)
class Info:
    """Something worth a log line (e.g. a GenericTCP init-file line)."""

    text: str


@dataclass(slots=True, eq=True)
class Die:
    """The client ended the session; keep the socket open until the peer closes it."""


Event = Setup | Trial | Query | Commit | Send | Info | Die


@dataclass(slots=True)
class Measured:
    """What the station measured, in model units, one entry per client DOF."""

    disp: Sequence[float]
    force: Sequence[float]
    vel: Sequence[float] = ()
    accel: Sequence[float] = ()
    time: float = 0.0
    extra: dict[str, Sequence[float]] = field(default_factory=dict)


class Session(ABC):
    """Base class of a protocol session (sans-IO)."""

    protocol = "base"

    @abstractmethod
    def feed(self, data: bytes) -> list[Event]:
        """Consume received bytes (or one datagram) and return the complete events.

        Raise ProtocolError when the bytes break the protocol; partial messages are buffered.
        """

    @abstractmethod
    def answer(
        self,
        query: Query,
        measured: Measured | None = None,
        matrix: Sequence[Sequence[float]] | None = None,
    ) -> bytes:
        """Encode the reply to ``query``: ``measured`` for data queries, ``matrix`` for matrices."""

    @property
    def buffered(self) -> int:
        """Bytes received but not yet consumed (the server caps this to stop floods)."""
        return 0
