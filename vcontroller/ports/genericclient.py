"""OpenSees ``element genericClient`` port: OpenFresco SimAppElemServer behaviour, sans-IO.

Wire format (wire-protocols.md §2): one 44-byte sizes ID (11 int32 LE), then every message in
both directions is exactly ``dataSize`` float64 LE, with the command code in slot 0.  The module
also holds the vector layout shared by the other OpenFresco binary protocols (ShadowSite,
GenericTCP), so each of them decodes and encodes blocks the same way.
"""

from __future__ import annotations

import struct
from abc import abstractmethod
from collections.abc import Callable, Sequence

from vcontroller.ports.base import (
    RESPONSE_TYPES,
    Commit,
    Die,
    Event,
    Info,
    Measured,
    ProtocolError,
    Query,
    Send,
    Session,
    Setup,
    Sizes,
    Trial,
)

__all__ = [
    "DEFAULT_DATA_SIZE",
    "MAX_DATA_SIZE",
    "UDP_MAX_DATAGRAM",
    "GenericClientSession",
    "GenericClientUdpSession",
    "StreamSession",
    "VectorLayout",
    "command_code",
    "split_datagrams",
    "validate_sizes",
]

DEFAULT_DATA_SIZE = 256  # OF_Network_dataSize / GenericClient default
MAX_DATA_SIZE = 1 << 20  # doubles; anything larger is a desynchronised or hostile stream
UDP_MAX_DATAGRAM = 9126  # MAX_UDP_DATAGRAM in OpenSees Socket.h

ID_STRUCT = struct.Struct("<11i")  # [sizeCtrl(5), sizeDaq(5), dataSize]
_D = struct.Struct("<d")

# RemoteTest_* / OF_RemoteTest_* command codes (GenericClient.h, FrescoGlobals.h).
OPEN, SETUP, SET_TRIAL, EXECUTE, COMMIT, GET_DAQ = 1, 2, 3, 4, 5, 6
GET_DISP, GET_VEL, GET_ACCEL, GET_FORCE, GET_TIME = 7, 8, 9, 10, 11
GET_K_INIT, GET_K_TANGENT, GET_DAMP, GET_MASS = 12, 13, 14, 15
DIE = 99

_QUERY_BY_CODE = {
    GET_DAQ: Query("daq"),
    GET_DISP: Query("disp"),
    GET_VEL: Query("vel"),
    GET_ACCEL: Query("accel"),
    GET_FORCE: Query("force"),
    GET_TIME: Query("time"),
    GET_K_INIT: Query("k_init"),
    GET_K_TANGENT: Query("k_tangent"),
    GET_DAMP: Query("damp"),
    GET_MASS: Query("mass"),
}
_INFO_CODES = {OPEN: "open", SETUP: "setup", EXECUTE: "execute"}
_MATRIX_KINDS = ("k_init", "k_tangent", "damp", "mass")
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


def split_datagrams(payload: bytes, limit: int = UDP_MAX_DATAGRAM) -> list[bytes]:
    """Cut one reply into the datagrams UDP_Socket expects (chunks of at most 9126 bytes)."""
    return [payload[i : i + limit] for i in range(0, len(payload), limit)] or [b""]


class VectorLayout:
    """Block positions of one session's vectors, computed once so the per-step path is cheap.

    Client vectors are ``[cmd | ctrl blocks…]`` (blocks from slot 1, zero-size blocks skipped);
    replies are ``[daq blocks…]`` from slot 0, padded with zeros to ``data_size``.
    """

    __slots__ = (
        "_ctrl_blocks",
        "_ctrl_struct",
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
        values = self._ctrl_struct.unpack_from(buf, off)
        fields: list[tuple[float, ...] | float | None] = [None] * 5
        for i, start, stop in self._ctrl_blocks:
            fields[i] = values[start] if i == 4 else values[start:stop]
        return Trial(*fields)  # type: ignore[arg-type]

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


class GenericClientSession(StreamSession):
    """Server side of one OpenSees ``genericClient`` TCP connection (SimAppElemServer semantics).

    Replies only to 6-15 (through ``answer``); 1, 2 and 4 become Info, 3 Trial, 5 Commit,
    99 Die.  Anything else, and any bytes after DIE, raise ProtocolError.
    """

    protocol = "genericClient"

    def __init__(self, max_data_size: int = MAX_DATA_SIZE) -> None:
        super().__init__(max_data_size)
        self._done = False

    @property
    def finished(self) -> bool:
        """True once DIE has arrived."""
        return self._done

    @property
    def data_size(self) -> int | None:
        """Doubles per message once the ID has arrived."""
        return self.layout.data_size if self.layout else None

    def _unit(self, view: bytes | bytearray | memoryview, off: int) -> int:
        return ID_STRUCT.size if self.layout is None else self.layout.nbytes

    def _step(self, view: bytes | bytearray | memoryview, off: int, events: list[Event]) -> None:
        if self.layout is None:
            self._setup(view, off, events)
        else:
            self._message(self.layout, view, off, events)

    def _setup(self, view: bytes | bytearray | memoryview, off: int, events: list[Event]) -> None:
        self._sizes_id(view, off, events, matrices=True)

    def _message(
        self,
        layout: VectorLayout,
        view: bytes | bytearray | memoryview,
        off: int,
        events: list[Event],
    ) -> None:
        code = layout.code(view, off)
        if code == SET_TRIAL:
            events.append(layout.trial(view, off))
        elif code in _QUERY_BY_CODE:
            events.append(_QUERY_BY_CODE[code])
        elif code == COMMIT:
            events.append(layout.commit(view, off))
        elif code == DIE:
            self._done = True
            events.append(Die())
        elif code in _INFO_CODES:
            events.append(Info(f"{self.protocol}: {_INFO_CODES[code]} ({code}) needs no reply"))
        else:
            raise ProtocolError(f"{self.protocol}: unknown command code {code}")

    def answer(
        self,
        query: Query,
        measured: Measured | None = None,
        matrix: Sequence[Sequence[float]] | None = None,
    ) -> bytes:
        """Exactly one ``dataSize`` reply: q(n) etc. at their DAQ slots, matrices column-major.

        ``matrix=None`` is allowed for damp/mass (sent as zeros).  Bad arguments are the
        server's bug, so they raise ValueError, not ProtocolError.
        """
        layout = self.layout
        if layout is None:
            raise ValueError(f"{self.protocol}: no sizes ID yet, nothing to answer")
        kind = query.kind
        if kind in _MATRIX_KINDS:
            return layout.matrix(kind, matrix)
        if kind == "daq":
            return layout.daq(measured)
        if kind in RESPONSE_TYPES:
            return layout.quantity(kind, measured)
        raise ValueError(f"{self.protocol}: cannot answer a {kind!r} query")


class GenericClientUdpSession(GenericClientSession):
    """``genericClient … -udp``: one ``feed`` per datagram (UDP_Socket framing, §1.6).

    The 1-byte ``'a'`` greeting is answered with ``b'b'`` (a Send; a repeated greeting, sent
    when our ``'b'`` was lost, is answered again).  The ID and every message then arrive as
    datagrams of at most 9126 bytes, in order; a datagram of any other length is a
    ProtocolError.  Replies from ``answer`` must go out through ``split_datagrams``.
    """

    protocol = "genericClient-udp"

    def __init__(self, max_data_size: int = MAX_DATA_SIZE) -> None:
        super().__init__(max_data_size)
        self.greeted = False

    datagrams = staticmethod(split_datagrams)

    def feed(self, data: bytes) -> list[Event]:
        """Consume exactly one datagram."""
        if self.finished:
            raise ProtocolError(f"{self.protocol}: datagram after DIE")
        if not self.greeted or (self.layout is None and not self._buf and data == b"a"):
            if data != b"a":
                raise ProtocolError(
                    f"{self.protocol}: expected the 1-byte 'a' greeting, got {bytes(data[:16])!r}"
                )
            self.greeted = True
            return [Send(b"b")]
        expected = min(UDP_MAX_DATAGRAM, self._unit(data, 0) - len(self._buf))
        if len(data) != expected:
            raise ProtocolError(
                f"{self.protocol}: datagram of {len(data)} bytes, expected {expected}"
            )
        return super().feed(data)
