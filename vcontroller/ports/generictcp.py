"""OpenFresco ``expControl GenericTCP`` port: we are the "generic controller", sans-IO.

Wire format (wire-protocols.md §4.4): a 44-byte sizes ID ``[sizeCtrl(5), sizeDaq(5), 256]``,
then zero or more 16385-byte init-file line messages (byte 0 = 0x02, the line, a NUL, then
stale bytes), then 256-double vectors: 3 trial, 6 DAQ query (the only one with a reply),
99 DIE.  Init lines and vectors are told apart by their first byte: every valid command code
(3.0, 5.0, 6.0, 99.0) starts with a zero byte as an LE double.
"""

from __future__ import annotations

from collections.abc import Sequence

from vcontroller.ports.base import (
    COMMIT,
    DIE,
    GET_DAQ,
    ID_STRUCT,
    MAX_DATA_SIZE,
    SET_TRIAL,
    SETUP,
    Die,
    Event,
    Info,
    Measured,
    ProtocolError,
    Query,
    StreamSession,
    VectorLayout,
    printable,
)

__all__ = [
    "INIT_CHARS_KEPT",
    "INIT_LINES_KEPT",
    "INIT_LINES_LOGGED",
    "INIT_LINE_BYTES",
    "GenericTcpSession",
]

INIT_LINE_BYTES = 16385  # maxLineLength + 1 in ECGenericTCP::setup
# An init file is a few dozen short lines; a client sending thousands of 16 KB lines is not
# one, so a session keeps and reports a bounded part of them and counts the rest.
INIT_LINES_KEPT = 256  # lines kept in ``init_lines``, at most INIT_CHARS_KEPT characters in all
INIT_CHARS_KEPT = 64 << 10
INIT_LINES_LOGGED = 64  # lines that become Info events (escaped, cut to 200 characters)
_DAQ_QUERY = Query("daq")

# states
_ID, _INIT, _RUN, _DEAD = range(4)


class GenericTcpSession(StreamSession):
    """Server side of one ECGenericTCP connection.

    Init-file lines are accepted only between the ID and the first vector, as the client
    sends them; commit sends nothing on this protocol, but a 5 is still taken as a Commit.
    ``init_lines`` keeps the first lines (bounded), ``init_line_count`` counts them all.
    """

    protocol = "GenericTCP"

    def __init__(self, max_data_size: int = MAX_DATA_SIZE) -> None:
        super().__init__(max_data_size)
        self._state = _ID
        self.init_lines: list[str] = []
        self.init_line_count = 0
        self._init_chars = 0

    @property
    def finished(self) -> bool:
        """True once DIE has arrived."""
        return self._state == _DEAD

    def _unit(self, view: bytes | bytearray | memoryview, off: int) -> int:
        if self._state == _ID:
            return ID_STRUCT.size
        if self._state == _INIT and view[off] == SETUP:  # an init-file line, not a vector
            return INIT_LINE_BYTES
        return self.layout.nbytes  # type: ignore[union-attr]

    def _step(self, view: bytes | bytearray | memoryview, off: int, events: list[Event]) -> None:
        if self._state == _ID:
            self._setup(view, off, events)
        elif self._state == _INIT and view[off] == SETUP:
            self._init_line(view, off, events)
        else:
            self._state = _RUN
            self._message(self.layout, view, off, events)  # type: ignore[arg-type]

    def _setup(self, view: bytes | bytearray | memoryview, off: int, events: list[Event]) -> None:
        self._sizes_id(view, off, events, matrices=False)
        self._state = _INIT

    def _init_line(
        self, view: bytes | bytearray | memoryview, off: int, events: list[Event]
    ) -> None:
        raw = bytes(view[off + 1 : off + INIT_LINE_BYTES])
        nul = raw.find(b"\x00")
        if nul < 0:
            raise ProtocolError(f"{self.protocol}: init-file line without a NUL terminator")
        text = raw[:nul].decode("utf-8", "replace").rstrip("\r")  # the rest is stale bytes
        self.init_line_count += 1
        if (len(self.init_lines) < INIT_LINES_KEPT
                and self._init_chars + len(text) <= INIT_CHARS_KEPT):
            self.init_lines.append(text)
            self._init_chars += len(text)
        if self.init_line_count <= INIT_LINES_LOGGED:
            events.append(Info(printable(text)))
        elif self.init_line_count == INIT_LINES_LOGGED + 1:
            events.append(Info(f"more than {INIT_LINES_LOGGED} init-file lines; the rest are "
                               "not logged"))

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
        elif code == GET_DAQ:
            events.append(_DAQ_QUERY)
        elif code == COMMIT:
            events.append(layout.commit(view, off))
        elif code == DIE:
            self._state = _DEAD
            events.append(Die())
        else:
            raise ProtocolError(f"{self.protocol}: unexpected command code {code}")

    def answer(
        self,
        query: Query,
        measured: Measured | None = None,
        matrix: Sequence[Sequence[float]] | None = None,
    ) -> bytes:
        """The DAQ reply: enabled DAQ blocks from slot 0, padded to dataSize (256) doubles."""
        return self._answer_daq(query, measured)
