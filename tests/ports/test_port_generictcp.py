"""GenericTcpSession against the ECGenericTCP byte sequence of wire-protocols.md §4.4."""

from __future__ import annotations

import math
import random

import pytest
from port_helpers import doubles, feed_bytewise, feed_chunks, ids, vector

from vcontroller.ports.base import (
    Commit,
    Die,
    Info,
    Measured,
    ProtocolError,
    Query,
    Setup,
    Sizes,
    Trial,
)
from vcontroller.ports.generictcp import (
    INIT_CHARS_KEPT,
    INIT_LINE_BYTES,
    INIT_LINES_KEPT,
    INIT_LINES_LOGGED,
    GenericTcpSession,
)

# expSetup OneActuator, -ctrlModes 1 0 0 0 0 -daqModes 1 0 0 1 0 (§4.4)
ID = bytes.fromhex(
    "0100000000000000000000000000000000000000010000000000000000000000010000000000000000010000"
)
ZERO_TRIAL = vector((3.0,))  # the initial control() after 'Enter'
DAQ = vector((6.0,))


def init_lines(*lines: str, seed: int = 3) -> bytes:
    """What ECGenericTCP::setup sends: one 16385-byte buffer per line, never cleared."""
    buf = bytearray(random.Random(seed).randbytes(INIT_LINE_BYTES))  # uninitialised stack
    buf[0] = 0x02
    out = b""
    for line in lines:
        raw = line.encode()
        buf[1 : 2 + len(raw)] = raw + b"\x00"
        out += bytes(buf)
    return out


def started() -> GenericTcpSession:
    session = GenericTcpSession()
    assert session.feed(ID) == [Setup(Sizes((1, 0, 0, 0, 0), (1, 0, 0, 1, 0)), 256)]
    return session


def test_id_matches_the_documented_bytes() -> None:
    assert ids(1, 0, 0, 0, 0, 1, 0, 0, 1, 0, 256) == ID


def test_init_lines_become_info_and_stale_bytes_are_ignored() -> None:
    session = started()
    lines = ["a much longer first parameter line = 123456789", "short=1", "", "x y z"]
    data = init_lines(*lines)
    assert data[1 + len("short=1") + 1 : 30] != bytes(30 - 9)  # stale bytes really are there
    events = session.feed(data)
    assert events == [Info(text) for text in lines]
    assert session.init_lines == lines


def test_full_sequence_trial_daq_die() -> None:
    session = started()
    events = session.feed(init_lines("p=1") + ZERO_TRIAL + DAQ + vector((3.0, 0.0125)))
    assert events == [Info("p=1"), Trial(disp=(0.0,)), Query("daq"), Trial(disp=(0.0125,))]
    (query,) = session.feed(vector((6.0, 0.0125)))  # sData keeps the trial after slot 0
    reply = session.answer(query, measured=Measured(disp=(0.0124,), force=(2.5,)))  # type: ignore[arg-type]
    assert len(reply) == 2048
    assert doubles(reply)[:3] == (0.0124, 2.5, 0.0)
    assert reply[16:] == bytes(2032)
    assert session.feed(vector((99.0, 0.0125))) == [Die()]
    assert session.finished
    with pytest.raises(ProtocolError, match="after DIE"):
        session.feed(b"\x00")


def test_commit_is_accepted_though_the_client_never_sends_it() -> None:
    session = started()
    assert session.feed(vector((5.0,))) == [Commit(None)]


def test_all_blocks_and_time() -> None:
    session = GenericTcpSession()
    session.feed(ids(2, 2, 0, 2, 1, 2, 0, 0, 2, 1, 256))
    (trial,) = session.feed(vector((3.0, 1.0, 2.0, 3.0, 4.0, 5.0, 5.5, 6.0)))
    assert trial == Trial(disp=(1.0, 2.0), vel=(3.0, 4.0), force=(5.0, 5.5), time=6.0)
    assert session.feed(vector((5.0, 1.0, 2.0, 3.0, 4.0, 5.0, 5.5, 6.5))) == [Commit(6.5)]
    m = Measured(disp=(1.0, 2.0), force=(3.0, 4.0), time=7.0)
    assert doubles(session.answer(Query("daq"), measured=m))[:6] == (1, 2, 3, 4, 7, 0)


def test_no_init_lines_at_all() -> None:
    session = started()
    assert session.feed(ZERO_TRIAL + DAQ) == [Trial(disp=(0.0,)), Query("daq")]


def test_byte_by_byte_feeding() -> None:
    stream = ID + init_lines("first line", "second") + ZERO_TRIAL + DAQ + vector((99.0,))
    whole = GenericTcpSession().feed(stream)
    assert [type(e) for e in whole] == [Setup, Info, Info, Trial, Query, Die]
    assert feed_bytewise(GenericTcpSession(), stream) == whole
    assert feed_chunks(GenericTcpSession(), stream, [1, 44, 16384, 2, 2047]) == whole


def test_buffered() -> None:
    session = started()
    session.feed(init_lines("abc")[:1000])
    assert session.buffered == 1000
    session.feed(init_lines("abc")[1000:] + DAQ[:5])
    assert session.buffered == 5


@pytest.mark.parametrize(
    ("stream", "reason"),
    [
        (ids(1, 0, 0, 0, 0, 1, 0, 0, 1, 0, -1), "negative"),
        (ids(-1, 0, 0, 0, 0, 1, 0, 0, 1, 0, 256), "negative"),
        (ids(0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 256), "no DOFs"),
        (ids(300, 0, 0, 0, 0, 300, 0, 0, 300, 0, 256), "smaller than the 600"),
        (ids(3, 0, 0, 0, 0, 1, 0, 0, 3, 0, 256), "inconsistent"),
        (ids(1, 0, 0, 0, 0, 1, 0, 0, 1, 0, 1 << 30), "absurdly large"),
        (ID + vector((10.0,)), "unexpected command code 10"),
        (ID + vector((13.0,)), "unexpected command code 13"),
        (ID + vector((1.0,)), "unexpected command code 1"),
        (ID + vector((4.1,)), "not an integer"),
        (ID + vector((math.nan,)), "not an integer"),
        (ID + b"\x02" + b"x" * (INIT_LINE_BYTES - 1), "NUL"),
        (ID + DAQ + init_lines("late line"), "command code"),  # lines only before vectors
        (ID + b"\xff" * 2048, "not an integer"),
        (ID + vector((1e9,)), "out of range"),
        (ID + vector((-3.0,)), "out of range"),
    ],
)
def test_protocol_violations(stream: bytes, reason: str) -> None:
    with pytest.raises(ProtocolError, match=reason):
        GenericTcpSession().feed(stream)


def test_answer_rejects_other_queries() -> None:
    with pytest.raises(ValueError):
        started().answer(Query("force"), measured=Measured(disp=(0.0,), force=(0.0,)))
    with pytest.raises(ValueError):
        GenericTcpSession().answer(Query("daq"), measured=Measured(disp=(0.0,), force=(0.0,)))


def test_init_lines_are_kept_and_logged_bounded_and_escaped() -> None:
    """A client is no init file: thousands of long lines keep a bounded record."""
    session = started()
    long_line = "\x1b[31m" + "y" * 16000
    events = session.feed(init_lines(*[f"{i:04d} {long_line}" for i in range(400)]))
    assert session.init_line_count == 400
    assert len(session.init_lines) <= INIT_LINES_KEPT
    assert sum(map(len, session.init_lines)) <= INIT_CHARS_KEPT
    assert session.init_lines[0] == f"0000 {long_line}"  # kept as sent
    texts = [e.text for e in events if isinstance(e, Info)]
    assert len(texts) == INIT_LINES_LOGGED + 1
    assert texts[0] == "0000 \\x1b[31m" + "y" * 190 + "... (16010 characters)"
    assert texts[-1] == f"more than {INIT_LINES_LOGGED} init-file lines; the rest are not logged"
    assert not any("\x1b" in t for t in texts)
    assert session.feed(ZERO_TRIAL) == [Trial(disp=(0.0,))]  # the session goes on
