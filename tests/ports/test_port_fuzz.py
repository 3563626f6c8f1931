"""Fuzz every port session: random bytes and mutated valid streams may only ever give events
or ProtocolError, never another exception or a hang; parsing must not depend on how the
stream is chunked; and every answer must be exactly one message long."""

from __future__ import annotations

import random
import struct
from collections.abc import Callable, Sequence

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from port_helpers import ids, vector

from vcontroller.ports.base import (
    Commit,
    Die,
    Info,
    Measured,
    ProtocolError,
    Query,
    Send,
    Session,
    Setup,
    Trial,
)
from vcontroller.ports.genericclient import (
    GenericClientSession,
    GenericClientUdpSession,
    split_datagrams,
)
from vcontroller.ports.generictcp import INIT_LINE_BYTES, GenericTcpSession
from vcontroller.ports.shadowsite import ShadowSiteSession

EVENT_TYPES = (Setup, Trial, Query, Commit, Send, Info, Die)
FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
values = st.floats(allow_nan=True, allow_infinity=True, width=64)


def mutate(data: bytes, ops: Sequence[tuple[str, int, int]]) -> bytes:
    buf = bytearray(data)
    for op, pos, byte in ops:
        if not buf:
            buf.append(byte)
            continue
        i = pos % len(buf)
        if op == "flip":
            buf[i] ^= byte or 1
        elif op == "set":
            buf[i] = byte
        elif op == "insert":
            buf.insert(i, byte)
        elif op == "delete":
            del buf[i]
        elif op == "truncate":
            del buf[i:]
        elif op == "double" and len(buf) >= 8:  # a whole slot replaced, e.g. 3.0 -> 1.5
            struct.pack_into("<d", buf, min(i // 8 * 8, len(buf) - 8), float(byte) / 7)
    return bytes(buf)


mutations = st.lists(
    st.tuples(
        st.sampled_from(["flip", "set", "insert", "delete", "truncate", "double"]),
        st.integers(0, 1 << 20),
        st.integers(0, 255),
    ),
    max_size=4,
)
chunkings = st.lists(st.integers(1, 5000), max_size=30)


def answer_all(session: Session, events: list) -> None:
    """Every Query gets an answer of exactly the session's message length."""
    layout = getattr(session, "layout", None)
    for event in events:
        assert isinstance(event, EVENT_TYPES), event
        if not isinstance(event, Query):
            continue
        assert layout is not None
        n = layout.sizes.ndof
        m = Measured(disp=[0.5] * n, force=[1.5] * n, vel=[2.5] * n, accel=[3.5] * n, time=4.5)
        reply = session.answer(event, measured=m, matrix=[[1.0] * n for _ in range(n)])
        assert len(reply) == layout.nbytes


def run(factory: Callable[[], Session], stream: bytes, chunks: Sequence[int]) -> None:
    """Whole and chunked feeding must agree: same events (and buffered), or both fail."""
    whole = factory()
    try:
        expected = whole.feed(stream)
    except ProtocolError:
        expected = None
    chunked = factory()
    got: list = []
    pos = 0
    try:
        for size in [*chunks, len(stream)]:
            part = chunked.feed(stream[pos : pos + size])
            answer_all(chunked, part)
            got.extend(part)
            pos += size
    except ProtocolError:
        assert expected is None, "chunked feeding failed where whole feeding did not"
        return
    assert expected is not None, "whole feeding failed where chunked feeding did not"
    assert repr(got) == repr(expected)  # repr: NaN-safe comparison
    assert chunked.buffered == whole.buffered
    assert chunked.buffered <= len(stream)


# ----------------------------------------------------------------- valid stream builders


@st.composite
def generic_client_streams(draw: st.DrawFn) -> bytes:
    n = draw(st.integers(1, 4))
    ds = max(1 + 3 * n + 1, n * n) + draw(st.integers(0, 6))
    out = [ids(n, n, n, 0, 1, 0, 0, 0, n, 0, ds)]
    codes = draw(
        st.lists(st.sampled_from([1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15]), max_size=8)
    )
    for code in [*codes, *draw(st.sampled_from([[], [99]]))]:
        slots = draw(st.lists(values, min_size=3 * n + 1, max_size=3 * n + 1))
        out.append(vector((float(code), *slots), ds))
    return b"".join(out)


@st.composite
def shadow_site_streams(draw: st.DrawFn) -> bytes:
    n = draw(st.integers(1, 3))
    size_trial = (n, draw(st.sampled_from([0, n])), draw(st.sampled_from([0, n])), 0, 1)
    size_out = (n, 0, 0, n, draw(st.sampled_from([0, 1])))
    ds = max(1 + sum(size_trial), sum(size_out)) + draw(st.integers(0, 4))
    out = [struct.pack("<i", 1), vector((1.0, 3.0, 2.8)), vector((2.0, float(ds), 2.8))]
    out += [ids(*size_trial), ids(*size_out)]
    for code in draw(st.lists(st.sampled_from([3, 5, 6]), max_size=8)):
        slots = draw(st.lists(values, min_size=sum(size_trial), max_size=sum(size_trial)))
        out.append(vector((float(code), *slots), ds))
    if draw(st.booleans()):
        out.append(vector((99.0, 3.0), ds))
    return b"".join(out)


@st.composite
def generic_tcp_streams(draw: st.DrawFn) -> bytes:
    n = draw(st.integers(1, 3))
    ctrl = (n, draw(st.sampled_from([0, n])), 0, 0, draw(st.sampled_from([0, 1])))
    daq = (n, 0, 0, n, 0)
    out = [ids(*ctrl, *daq, 256)]
    line = bytearray(random.Random(draw(st.integers(0, 9))).randbytes(INIT_LINE_BYTES))
    line[0] = 2
    for text in draw(st.lists(st.binary(max_size=40).filter(lambda b: b"\0" not in b), max_size=2)):
        line[1 : 2 + len(text)] = text + b"\0"
        out.append(bytes(line))
    for code in draw(st.lists(st.sampled_from([3, 5, 6]), max_size=6)):
        slots = draw(st.lists(values, min_size=sum(ctrl), max_size=sum(ctrl)))
        out.append(vector((float(code), *slots)))
    if draw(st.booleans()):
        out.append(vector((99.0,)))
    return b"".join(out)


# ----------------------------------------------------------------- the properties

STREAMS = {
    "genericClient": (GenericClientSession, generic_client_streams()),
    "ShadowSite": (ShadowSiteSession, shadow_site_streams()),
    "GenericTCP": (GenericTcpSession, generic_tcp_streams()),
}


@FUZZ
@given(stream=generic_client_streams(), chunks=chunkings)
def test_generic_client_valid_streams_parse_identically_in_any_chunking(
    stream: bytes, chunks: list[int]
) -> None:
    session = GenericClientSession()
    events = session.feed(stream)  # a valid stream never fails
    assert isinstance(events[0], Setup) and session.buffered == 0
    run(GenericClientSession, stream, chunks)


@FUZZ
@given(stream=shadow_site_streams(), chunks=chunkings)
def test_shadow_site_valid_streams_parse_identically_in_any_chunking(
    stream: bytes, chunks: list[int]
) -> None:
    session = ShadowSiteSession()
    events = session.feed(stream)
    assert isinstance(events[3], Setup) and session.buffered == 0
    run(ShadowSiteSession, stream, chunks)


@FUZZ
@given(stream=generic_tcp_streams(), chunks=chunkings)
def test_generic_tcp_valid_streams_parse_identically_in_any_chunking(
    stream: bytes, chunks: list[int]
) -> None:
    session = GenericTcpSession()
    events = session.feed(stream)
    assert isinstance(events[0], Setup) and session.buffered == 0
    run(GenericTcpSession, stream, chunks)


@FUZZ
@given(data=st.data(), ops=mutations, chunks=chunkings)
def test_generic_client_mutated_streams(data: st.DataObject, ops: list, chunks: list[int]) -> None:
    run(GenericClientSession, mutate(data.draw(generic_client_streams()), ops), chunks)


@FUZZ
@given(data=st.data(), ops=mutations, chunks=chunkings)
def test_shadow_site_mutated_streams(data: st.DataObject, ops: list, chunks: list[int]) -> None:
    run(ShadowSiteSession, mutate(data.draw(shadow_site_streams()), ops), chunks)


@FUZZ
@given(data=st.data(), ops=mutations, chunks=chunkings)
def test_generic_tcp_mutated_streams(data: st.DataObject, ops: list, chunks: list[int]) -> None:
    run(GenericTcpSession, mutate(data.draw(generic_tcp_streams()), ops), chunks)


@FUZZ
@given(
    protocol=st.sampled_from(sorted(STREAMS)),
    prefix=st.sampled_from([b"", b"\x01\x00\x00\x00"]),
    junk=st.binary(max_size=6000),
    chunks=chunkings,
)
def test_random_bytes(protocol: str, prefix: bytes, junk: bytes, chunks: list[int]) -> None:
    run(STREAMS[protocol][0], prefix + junk, chunks)


@FUZZ
@given(
    head=st.lists(st.integers(-5, 70000), min_size=11, max_size=11),
    tail=st.binary(max_size=3000),
    chunks=chunkings,
)
def test_random_sizes_ids(head: list[int], tail: bytes, chunks: list[int]) -> None:
    """Plausible-looking IDs reach the sizes validation and the vectors behind it."""
    stream = ids(*head) + tail
    run(GenericClientSession, stream, chunks)
    run(GenericTcpSession, stream, chunks)


# ----------------------------------------------------------------- UDP datagrams


@st.composite
def udp_datagrams(draw: st.DrawFn) -> list[bytes]:
    n = draw(st.integers(1, 40))
    ds = max(1 + 3 * n + 1, n * n) + draw(st.integers(0, 4))
    grams = [b"a", ids(n, n, n, 0, 1, 0, 0, 0, n, 0, ds)]
    for code in draw(st.lists(st.sampled_from([3, 5, 10, 13, 14]), max_size=4)):
        grams += split_datagrams(vector((float(code), 1.0, 2.0), ds))
    if draw(st.booleans()):
        grams += split_datagrams(vector((99.0,), ds))
    return grams


@FUZZ
@given(
    grams=udp_datagrams(),
    ops=st.lists(
        st.tuples(
            st.sampled_from(["drop", "dup", "cut", "grow", "flip"]),
            st.integers(0, 1000),
            st.integers(0, 9000),
        ),
        max_size=3,
    ),
)
def test_udp_mutated_datagrams(grams: list[bytes], ops: list[tuple[str, int, int]]) -> None:
    grams = list(grams)
    for op, i, k in ops:
        if not grams:
            break
        i %= len(grams)
        if op == "drop":
            del grams[i]
        elif op == "dup":
            grams.insert(i, grams[i])
        elif op == "cut":
            grams[i] = grams[i][: k % (len(grams[i]) + 1)]
        elif op == "grow":
            grams[i] = grams[i] + bytes(k % 9)
        elif op == "flip" and grams[i]:
            j = k % len(grams[i])
            grams[i] = grams[i][:j] + bytes([grams[i][j] ^ 0x5A]) + grams[i][j + 1 :]
    session = GenericClientUdpSession()
    try:
        for gram in grams:
            answer_all(session, session.feed(gram))
    except ProtocolError:
        pass
    assert session.buffered < 8 * (1 << 20)
