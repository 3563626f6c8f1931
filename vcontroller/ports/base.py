"""Sans-IO building blocks shared by every hybrid-simulation protocol.

A protocol *session* turns the bytes one client sends into *events* and turns the station's
answers back into bytes.  It never touches a socket, a clock or the station: the port server
(``vcontroller.ports.server``) owns the sockets and hands events to the station.  That split is
what lets one station serve OpenSees genericClient, OpenFresco ShadowSite / GenericTCP and the
CSI interface with one loop, and lets each protocol be tested byte for byte without a network.

Units: events and answers are in the *client's* (model's) units; the port server converts to
station (system) units with the port's DOF map.

The three OpenFresco binary protocols (genericClient, ShadowSite, GenericTCP) share more: the
command codes, the sizes-ID check, the block layout of their vectors (``VectorLayout``) and
the stream framing (``StreamSession``), so all three decode and encode blocks the same way.
"""

from __future__ import annotations

import struct
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from operator import itemgetter

__all__ = [
    "COMMIT",
    "DEFAULT_DATA_SIZE",
    "DIE",
    "EXECUTE",
    "GET_ACCEL",
    "GET_DAMP",
    "GET_DAQ",
    "GET_DISP",
    "GET_FORCE",
    "GET_K_INIT",
    "GET_K_TANGENT",
    "GET_MASS",
    "GET_TIME",
    "GET_VEL",
    "ID_STRUCT",
    "MAX_DATA_SIZE",
    "OPEN",
    "QUERY_KINDS",
    "RESPONSE_TYPES",
    "SETUP",
    "SET_TRIAL",
    "Commit",
    "Die",
    "Event",
    "Info",
    "Measured",
    "ProtocolError",
    "Query",
    "Send",
    "Session",
    "Setup",
    "Sizes",
    "StreamSession",
    "Trial",
    "VectorLayout",
    "command_code",
    "printable",
    "validate_sizes",
]

# OpenFresco's response-type order for size vectors and data blocks (OF_Resp_*).
RESPONSE_TYPES = ("disp", "vel", "accel", "force", "time")


def printable(text: str, limit: int = 200) -> str:
    """``text`` fit for a log line: control characters escaped (a client's bytes must not
    drive the operator's terminal), cut to ``limit`` characters with the full length said."""
    head = text[:limit]
    if not head.isprintable():
        head = "".join(c if c.isprintable() else repr(c)[1:-1] for c in head)
    if len(text) > limit:
        head += f"... ({len(text)} characters)"
    return head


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


# ----- the OpenFresco binary vectors (genericClient, ShadowSite, GenericTCP)

DEFAULT_DATA_SIZE = 256  # OF_Network_dataSize / GenericClient default
MAX_DATA_SIZE = 1 << 20  # doubles; anything larger is a desynchronised or hostile stream

ID_STRUCT = struct.Struct("<11i")  # [sizeCtrl(5), sizeDaq(5), dataSize]
_D = struct.Struct("<d")
_NONE = (None,)

# RemoteTest_* / OF_RemoteTest_* command codes (GenericClient.h, FrescoGlobals.h).
OPEN, SETUP, SET_TRIAL, EXECUTE, COMMIT, GET_DAQ = 1, 2, 3, 4, 5, 6
GET_DISP, GET_VEL, GET_ACCEL, GET_FORCE, GET_TIME = 7, 8, 9, 10, 11
GET_K_INIT, GET_K_TANGENT, GET_DAMP, GET_MASS = 12, 13, 14, 15
DIE = 99

_ZERO_DEFAULT_MATRICES = ("damp", "mass")  # a station without C or M answers zeros


def command_code(value: float, protocol: str) -> int:
    """Slot 0 as an int, refusing NaN and fractions so that 4.1 never collapses to 4 (§4.7)."""
    if not value.is_integer():  # False for NaN, +-inf and fractions
        raise ProtocolError(f"{protocol}: command code {value!r} is not an integer")
    if not 0 <= value < 1 << 16:
        raise ProtocolError(f"{protocol}: command code {value!r} is out of range")
    return int(value)


def validate_sizes(
    ctrl: Sequence[int],
    daq: Sequence[int],
    data_size: int,
    *,
    protocol: str,
    matrices: bool,
    max_data_size: int = MAX_DATA_SIZE,
) -> Sizes:
    """Check a sizes ID before any buffer is sized from it; a bad one means a confused client.

    Every non-zero disp/vel/accel/force size must be the same n, as SimAppElemServer demands
    and every OpenFresco expElement/expSetup produces; that is what lets a Measured carry one
    entry per DOF.  ``matrices`` demands room for an n×n matrix reply.
    """
    raw = [*ctrl, *daq, data_size]
    if any(v < 0 for v in raw):
        raise ProtocolError(f"{protocol}: negative size in sizes ID {raw}")
    if ctrl[4] > 1 or daq[4] > 1:
        raise ProtocolError(f"{protocol}: time block size must be 0 or 1 in sizes ID {raw}")
    blocks = [v for v in (*ctrl[:4], *daq[:4]) if v]
    if not blocks:
        raise ProtocolError(f"{protocol}: sizes ID {raw} announces no DOFs (n == 0)")
    if len(set(blocks)) != 1:
        raise ProtocolError(f"{protocol}: inconsistent DOF counts in sizes ID {raw}")
    if data_size > max_data_size:
        raise ProtocolError(
            f"{protocol}: dataSize {data_size} is absurdly large (cap {max_data_size} doubles)"
        )
    n = max(blocks)
    needed = max(1 + sum(ctrl), sum(daq), n * n if matrices else 0)
    if data_size < needed:
        raise ProtocolError(
            f"{protocol}: dataSize {data_size} is smaller than the {needed} doubles "
            f"sizes ID {raw} needs"
        )
    return Sizes(ctrl=tuple(ctrl), daq=tuple(daq))  # type: ignore[arg-type]



class VectorLayout:
    """Block positions of one session's vectors, computed once so the per-step path is cheap.

    Client vectors are ``[cmd | ctrl blocks…]`` (blocks from slot 1, zero-size blocks skipped);
    replies are ``[daq blocks…]`` from slot 0, padded with zeros to ``data_size``.
    """

    __slots__ = (
        "_ctrl_blocks",
        "_ctrl_struct",
        "_ctrl_take",
        "_daq_blocks",
        "_daq_offsets",
        "_packers",
        "_qpack",
        "_time_slot",
        "data_size",
        "n",
        "nbytes",
        "protocol",
        "sizes",
    )

    def __init__(self, sizes: Sizes, data_size: int, protocol: str) -> None:
        self.sizes = sizes
        self.data_size = data_size
        self.nbytes = 8 * data_size
        self.n = sizes.ndof
        self.protocol = protocol
        blocks: list[tuple[int, int, int]] = []  # (field index, start, stop) in the unpacked tuple
        slot = 1
        for i, size in enumerate(sizes.ctrl):
            if size:
                blocks.append((i, slot, slot + size))
                slot += size
        self._ctrl_blocks = tuple(blocks)
        self._ctrl_struct = struct.Struct(f"<{slot}d")  # cmd + every ctrl block
        # the Trial's five fields from the unpacked tuple with a None appended, in one C call
        # (an omitted block takes the None): trial() is on every step's path
        parts: list[slice | int] = [slot] * 5
        for i, start, stop in blocks:
            parts[i] = start if i == 4 else slice(start, stop)
        self._ctrl_take = itemgetter(*parts)
        self._time_slot = (
            1 + sum(sizes.ctrl[:4]) if sizes.ctrl[4] else None
        )  # where Commit finds its time
        offsets: dict[str, int] = {}
        daq: list[tuple[str, int]] = []
        slot = 0
        for kind, size in zip(RESPONSE_TYPES, sizes.daq, strict=True):
            if size:
                offsets[kind] = slot
                daq.append((kind, size))
                slot += size
        self._daq_blocks = tuple(daq)
        self._daq_offsets = offsets
        self._packers: dict[int, tuple[struct.Struct, bytes]] = {}  # reply length -> packer
        self._qpack: dict[str, Callable[..., bytes]] = {}

    def code(self, buf: bytes | bytearray | memoryview, off: int) -> int:
        """The command code of the message at ``off``."""
        return command_code(_D.unpack_from(buf, off)[0], self.protocol)

    def trial(self, buf: bytes | bytearray | memoryview, off: int) -> Trial:
        """Decode the ctrl blocks of the message at ``off`` (only the slots that matter)."""
        return Trial(*self._ctrl_take(self._ctrl_struct.unpack_from(buf, off) + _NONE))

    def step_decoders(self) -> tuple[Callable, Callable, int | None]:
        """What ``trial`` and ``commit`` use, for a session's per-message loop to inline:
        ``(unpack_ctrl, take, time_offset)``; ``Trial(*take(unpack_ctrl(buf, off) + (None,)))``
        is ``trial(buf, off)``, and the commit time is the double at ``off + time_offset``."""
        return (self._ctrl_struct.unpack_from, self._ctrl_take,
                None if self._time_slot is None else 8 * self._time_slot)

    def commit(self, buf: bytes | bytearray | memoryview, off: int) -> Commit:
        """A Commit with the time the message carries at the ctrl-time slot, if it has one."""
        if self._time_slot is None:
            return Commit()
        return Commit(_D.unpack_from(buf, off + 8 * self._time_slot)[0])

    def pad(self, values: Sequence[float]) -> bytes:
        """``values`` from slot 0, zero-padded to exactly one message."""
        count = len(values)
        packer = self._packers.get(count)
        if packer is None:
            if count > self.data_size:
                raise ValueError(f"{count} values do not fit in dataSize {self.data_size}")
            packer = self._packers[count] = (
                struct.Struct(f"<{count}d"),
                bytes(8 * (self.data_size - count)),
            )
        return packer[0].pack(*values) + packer[1]

    def daq(self, measured: Measured | None) -> bytes:
        """``[disp | vel | accel | force | time]`` as the sizes' DAQ part asks for."""
        if measured is None:
            raise ValueError(f"{self.protocol}: a data query needs measured values")
        values: list[float] = []
        for kind, size in self._daq_blocks:
            values.extend(_block(measured, kind, size))
        return self.pad(values)

    def quantity(self, kind: str, measured: Measured | None) -> bytes:
        """One quantity at its DAQ-layout slot (SimAppElemServer), or slot 0 if not in the DAQ."""
        if measured is None:
            raise ValueError(f"{self.protocol}: a {kind} query needs measured values")
        size = 1 if kind == "time" else self.n
        offset = self._daq_offsets.get(kind, 0)
        return self.pad([0.0] * offset + list(_block(measured, kind, size)))

    def quantity_packer(self, kind: str) -> Callable[..., bytes]:
        """``pack(*values)``: one quantity's whole reply in one struct call (its zero slots and
        padding are in the format), for the per-step force replies."""
        pack = self._qpack.get(kind)
        if pack is None:
            size = 1 if kind == "time" else self.n
            offset = self._daq_offsets.get(kind, 0)
            tail = self.data_size - offset - size
            if tail < 0:
                raise ValueError(f"{self.protocol}: {kind} does not fit in dataSize")
            pack = self._qpack[kind] = struct.Struct(
                f"<{8 * offset}x{size}d{8 * tail}x").pack
        return pack

    def matrix(self, kind: str, matrix: Sequence[Sequence[float]] | None) -> bytes:
        """An n×n matrix, column-major (``slot[j*n+i] = M(i, j)``), padded to one message."""
        n = self.n
        if matrix is None:
            if kind in _ZERO_DEFAULT_MATRICES:
                return bytes(self.nbytes)
            raise ValueError(f"{self.protocol}: a {kind} query needs a matrix")
        if len(matrix) != n or any(len(row) != n for row in matrix):
            raise ValueError(f"{self.protocol}: {kind} must be {n}x{n}")
        return self.pad([matrix[i][j] for j in range(n) for i in range(n)])


def _block(measured: Measured, kind: str, size: int) -> Sequence[float]:
    """One DAQ block from ``measured``; an empty field (not measured) is sent as zeros."""
    values: Sequence[float] = (measured.time,) if kind == "time" else getattr(measured, kind)
    if len(values) == size:
        return values
    if len(values) == 0:
        return (0.0,) * size
    raise ValueError(f"measured {kind} has {len(values)} values, the client expects {size}")


class StreamSession(Session):
    """A session on a byte stream: fixed-size units decoded in order, the rest buffered.

    Subclasses say how long the next unit is (``_unit``, which may peek at its first byte) and
    decode it (``_step``); bytes after DIE are a protocol error for all of them.
    """

    protocol = "stream"

    def __init__(self, max_data_size: int = MAX_DATA_SIZE) -> None:
        self._buf = bytearray()
        self._max_data_size = max_data_size
        self.layout: VectorLayout | None = None

    @property
    def buffered(self) -> int:
        """Bytes received but not yet consumed."""
        return len(self._buf)

    @property
    def sizes(self) -> Sizes | None:
        """The client's sizes once its set-up has arrived."""
        return self.layout.sizes if self.layout else None

    @property
    @abstractmethod
    def finished(self) -> bool:
        """True once DIE has arrived."""

    @abstractmethod
    def _unit(self, view: bytes | bytearray | memoryview, off: int) -> int:
        """Bytes of the unit that starts at ``off`` (at least one byte is there)."""

    @abstractmethod
    def _step(self, view: bytes | bytearray | memoryview, off: int, events: list[Event]) -> None:
        """Decode one complete unit at ``off``."""

    def _sizes_id(self, view: bytes | bytearray | memoryview, off: int, events: list[Event],
                  *, matrices: bool) -> None:
        """The 11-int sizes ID ``[sizeCtrl(5), sizeDaq(5), dataSize]``: checked, then the layout."""
        ids = ID_STRUCT.unpack_from(view, off)
        sizes = validate_sizes(ids[0:5], ids[5:10], ids[10], protocol=self.protocol,
                               matrices=matrices, max_data_size=self._max_data_size)
        self.layout = VectorLayout(sizes, ids[10], self.protocol)
        events.append(Setup(sizes, ids[10]))

    def _answer_daq(self, query: Query, measured: Measured | None) -> bytes:
        """The reply of protocols that answer only DAQ queries (ShadowSite, GenericTCP)."""
        if query.kind != "daq":
            raise ValueError(f"{self.protocol}: cannot answer a {query.kind!r} query")
        if self.layout is None:
            raise ValueError(f"{self.protocol}: no set-up yet, nothing to answer")
        return self.layout.daq(measured)

    def feed(self, data: bytes) -> list[Event]:
        """Consume stream bytes; complete units become events, the rest stays buffered."""
        if self.finished and data:
            raise ProtocolError(f"{self.protocol}: {len(data)} bytes after DIE")
        if self._buf:
            self._buf += data
            view: bytes | bytearray | memoryview = self._buf
        else:
            view = data
        events: list[Event] = []
        off, end = 0, len(view)
        while off < end and not self.finished:
            unit = self._unit(view, off)
            if end - off < unit:
                break
            self._step(view, off, events)
            off += unit
        if self.finished and off < end:
            raise ProtocolError(f"{self.protocol}: {end - off} bytes after DIE")
        if view is self._buf:
            del self._buf[:off]
        elif off < end:
            self._buf = bytearray(view[off:])
        return events
