"""OpenSees ``element genericClient`` port: OpenFresco SimAppElemServer behaviour, sans-IO.

Wire format (wire-protocols.md §2): one 44-byte sizes ID (11 int32 LE), then every message in
both directions is exactly ``dataSize`` float64 LE, with the command code in slot 0.  The
vector layout and the stream framing it shares with ShadowSite and GenericTCP live in
``vcontroller.ports.base``.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence

from vcontroller.ports.base import (
    COMMIT,
    DIE,
    EXECUTE,
    GET_ACCEL,
    GET_DAMP,
    GET_DAQ,
    GET_DISP,
    GET_FORCE,
    GET_K_INIT,
    GET_K_TANGENT,
    GET_MASS,
    GET_TIME,
    GET_VEL,
    ID_STRUCT,
    MAX_DATA_SIZE,
    OPEN,
    RESPONSE_TYPES,
    SET_TRIAL,
    SETUP,
    Commit,
    Die,
    Event,
    Info,
    Measured,
    ProtocolError,
    Query,
    Send,
    StreamSession,
    Trial,
    VectorLayout,
)

__all__ = [
    "UDP_MAX_DATAGRAM",
    "GenericClientSession",
    "GenericClientUdpSession",
    "split_datagrams",
]

UDP_MAX_DATAGRAM = 9126  # MAX_UDP_DATAGRAM in OpenSees Socket.h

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
# the per-step messages, as the doubles slot 0 carries (GenericClientSession.feed)
_TRIAL_CODE, _FORCE_CODE, _COMMIT_CODE = float(SET_TRIAL), float(GET_FORCE), float(COMMIT)
_FORCE = _QUERY_BY_CODE[GET_FORCE]
_D = struct.Struct("<d")
_NONE = (None,)
_INFO_CODES = {OPEN: "open", SETUP: "setup", EXECUTE: "execute"}
_MATRIX_KINDS = ("k_init", "k_tangent", "damp", "mass")


def split_datagrams(payload: bytes, limit: int = UDP_MAX_DATAGRAM) -> list[bytes]:
    """Cut one reply into the datagrams UDP_Socket expects (chunks of at most 9126 bytes)."""
    return [payload[i : i + limit] for i in range(0, len(payload), limit)] or [b""]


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

    def feed(self, data: bytes) -> list[Event]:
        """Consume stream bytes.  Once the ID is in and nothing is buffered, whole messages
        are decoded here directly: setTrialResponse, getForce and commitState by their
        slot-0 double, any other value through the checked path (``_message``)."""
        layout = self.layout
        if layout is None or self._buf or self._done:
            return super().feed(data)
        nb = layout.nbytes
        end = len(data)
        full = end - end % nb
        events: list[Event] = []
        append = events.append
        ctrl, take, at = self._decoders  # layout.trial and layout.commit, inlined
        unpack = _D.unpack_from
        off = 0
        while off < full:
            code = unpack(data, off)[0]
            if code == _TRIAL_CODE:
                append(Trial(*take(ctrl(data, off) + _NONE)))
            elif code == _FORCE_CODE:
                append(_FORCE)
            elif code == _COMMIT_CODE:
                append(Commit() if at is None else Commit(unpack(data, off + at)[0]))
            else:
                self._message(layout, data, off, events)
                if self._done:
                    off += nb
                    if off < end:
                        raise ProtocolError(f"{self.protocol}: {end - off} bytes after DIE")
                    return events
            off += nb
        if off < end:
            self._buf = bytearray(data[off:])
        return events

    def _unit(self, view: bytes | bytearray | memoryview, off: int) -> int:
        return ID_STRUCT.size if self.layout is None else self.layout.nbytes

    def _step(self, view: bytes | bytearray | memoryview, off: int, events: list[Event]) -> None:
        if self.layout is None:
            self._setup(view, off, events)
        else:
            self._message(self.layout, view, off, events)

    def _setup(self, view: bytes | bytearray | memoryview, off: int, events: list[Event]) -> None:
        self._sizes_id(view, off, events, matrices=True)
        self._decoders = self.layout.step_decoders()  # type: ignore[union-attr]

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
