"""OpenFresco ``expSite ShadowSite`` port: we play the ActorExpSite server, sans-IO.

Wire format (wire-protocols.md §4.3): a 4-byte endianness handshake, then 256-double vectors
until setup completes (``[1, siteTag, version]`` open, ``[2, dataSize]`` + ID(5) sizeTrial +
ID(5) sizeOut), then ``dataSize``-double vectors: 3 trial, 6 DAQ query, 5 commit, 99 DIE.
Open and DIE need replies that the session produces itself (Send events); only the DAQ query
goes to the station.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence

from vcontroller.ports.base import (
    COMMIT,
    DEFAULT_DATA_SIZE,
    DIE,
    GET_DAQ,
    MAX_DATA_SIZE,
    OPEN,
    SET_TRIAL,
    SETUP,
    Die,
    Event,
    Info,
    Measured,
    ProtocolError,
    Query,
    Send,
    Setup,
    StreamSession,
    VectorLayout,
    command_code,
    validate_sizes,
)

__all__ = ["ShadowSiteSession"]

_I = struct.Struct("<i")
_D = struct.Struct("<d")
_D3 = struct.Struct("<3d")
_SIZES = struct.Struct("<10i")  # ID(5) sizeTrial + ID(5) sizeOut
_HANDSHAKES = (b"\x01\x00\x00\x00", b"\x00\x00\x00\x01")  # native int 1 from an LE / BE host
_COMPLETED = 0.0  # OF_ReturnType_completed
_RECEIVED = 4.0  # OF_ReturnType_received
_DAQ_QUERY = Query("daq")

# states
_HANDSHAKE, _OPEN, _WAIT_SETUP, _SETUP_IDS, _RUN, _DEAD = range(6)


class ShadowSiteSession(StreamSession):
    """Server side of one ShadowExpSite connection, replying like ActorExpSite ``actor_tag``.

    The open reply echoes the client's version (slot 2) exactly, since the client exits on a
    mismatch; the DIE reply ``[4, actor_tag]`` is mandatory, or the client hangs on exit.
    """

    protocol = "ShadowSite"

    def __init__(self, actor_tag: int = 1, max_data_size: int = MAX_DATA_SIZE) -> None:
        super().__init__(max_data_size)
        self.actor_tag = actor_tag
        self._state = _HANDSHAKE
        self._msg_doubles = DEFAULT_DATA_SIZE  # OF_Network_dataSize until setup completes
        self._pending_data_size = 0
        self.site_tag: float | None = None
        self.version: float | None = None

    @property
    def finished(self) -> bool:
        """True once DIE has arrived."""
        return self._state == _DEAD

    def _unit(self, view: bytes | bytearray | memoryview, off: int) -> int:
        state = self._state
        if state == _HANDSHAKE:
            return 4
        if state == _SETUP_IDS:
            return _SIZES.size
        return 8 * self._msg_doubles

    def _vector(self, values: Sequence[float]) -> bytes:
        """A reply of the current message length (256 before setup, dataSize after)."""
        return struct.pack(f"<{len(values)}d", *values) + bytes(
            8 * (self._msg_doubles - len(values))
        )

    def _die(self, events: list[Event]) -> None:
        self._state = _DEAD
        events.append(Send(self._vector((_RECEIVED, float(self.actor_tag)))))
        events.append(Die())

    def _step(self, view: bytes | bytearray | memoryview, off: int, events: list[Event]) -> None:
        state = self._state
        if state == _HANDSHAKE:
            probe = bytes(view[off : off + 4])
            if probe not in _HANDSHAKES:
                raise ProtocolError(
                    f"{self.protocol}: endianness handshake must be int32 1, got {probe.hex()}"
                )
            events.append(Send(_I.pack(1)))
            self._state = _OPEN
            return
        if state == _SETUP_IDS:
            ids = _SIZES.unpack_from(view, off)
            sizes = validate_sizes(
                ids[0:5],
                ids[5:10],
                self._pending_data_size,
                protocol=self.protocol,
                matrices=False,
                max_data_size=self._max_data_size,
            )
            self.layout = VectorLayout(sizes, self._pending_data_size, self.protocol)
            self._msg_doubles = self._pending_data_size
            self._state = _RUN
            events.append(Setup(sizes, self._pending_data_size))
            return
        code = command_code(_D.unpack_from(view, off)[0], self.protocol)
        if state == _OPEN:
            if code != OPEN:
                raise ProtocolError(f"{self.protocol}: expected open (1) first, got {code}")
            _, self.site_tag, self.version = _D3.unpack_from(view, off)
            events.append(Send(self._vector((_COMPLETED, float(self.actor_tag), self.version))))
            events.append(
                Info(
                    f"{self.protocol}: site {self.site_tag:g} connected "
                    f"(OpenFresco version {self.version!r})"
                )
            )
            self._state = _WAIT_SETUP
        elif code == SETUP:
            self._setup_size(view, off)
        elif code == DIE:
            self._die(events)
        elif state == _WAIT_SETUP:
            raise ProtocolError(f"{self.protocol}: command {code} before setup (2)")
        elif code == SET_TRIAL:
            events.append(self.layout.trial(view, off))  # type: ignore[union-attr]
        elif code == GET_DAQ:
            events.append(_DAQ_QUERY)
        elif code == COMMIT:
            events.append(self.layout.commit(view, off))  # type: ignore[union-attr]
        else:
            raise ProtocolError(f"{self.protocol}: unexpected command code {code}")

    def _setup_size(self, view: bytes | bytearray | memoryview, off: int) -> None:
        """``[2, dataSize]``: the two size IDs follow; a second setup (shared site) is allowed."""
        value = _D.unpack_from(view, off + 8)[0]
        if not value.is_integer() or not 0 < value <= self._max_data_size:
            raise ProtocolError(f"{self.protocol}: setup dataSize {value!r} is not valid")
        self._pending_data_size = int(value)
        self._state = _SETUP_IDS

    def answer(
        self,
        query: Query,
        measured: Measured | None = None,
        matrix: Sequence[Sequence[float]] | None = None,
    ) -> bytes:
        """The DAQ reply ``[d, v, a, f, t]`` sized by sizeOut, from slot 0, one dataSize long."""
        return self._answer_daq(query, measured)
