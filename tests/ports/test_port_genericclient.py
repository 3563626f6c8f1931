"""GenericClientSession against the verbatim bytes of wire-protocols.md §2 (openseespy trace)."""

from __future__ import annotations

import math
import time

import pytest
from port_helpers import doubles, feed_bytewise, feed_chunks, ids, matvec, vector

from vcontroller.ports.base import (
    Commit,
    Die,
    Info,
    Measured,
    ProtocolError,
    Query,
    Send,
    Setup,
    Sizes,
    Trial,
)
from vcontroller.ports.genericclient import (
    UDP_MAX_DATAGRAM,
    GenericClientSession,
    GenericClientUdpSession,
    split_datagrams,
)

# §2.3: the n = 2 sizes ID, verbatim
ID_N2 = bytes.fromhex(
    "0200000002000000020000000000000001000000000000000000000000000000020000000000000000010000"
)
T_001 = "7b14ae47e17a843f"  # t = 0.01
# §2.6 trace message 6 (getTangentStiff) and its reply, first 64 / 32 bytes verbatim
MSG6 = bytes.fromhex("0000000000002a40" + "00" * 48 + T_001) + bytes(2048 - 64)
REPLY6 = bytes.fromhex("000000000000594000000000000059c000000000000059c00000000000005940")
# message 8 (setTrialResponse) and 9 (getForce), complete
MSG8_SLOTS = (
    "0000000000000000"  # db0
    "f10d116d8b1ad8be"  # db1 = -5.746767514361565e-06
    "0000000000000000"  # vb0
    "e45235edbcd452bf"  # vb1 = -1.149353502872313e-03
    "0000000000000000"  # ab0
    "8551a332676ccdbf" + T_001  # ab1 = -0.2298707005744626
)
MSG8 = bytes.fromhex("0000000000000840" + MSG8_SLOTS) + bytes(2048 - 64)
MSG9 = bytes.fromhex("0000000000002440" + MSG8_SLOTS) + bytes(2048 - 64)
REPLY9 = bytes.fromhex("e45235edbcd4423fe45235edbcd442bf")  # q = K·d
K2 = [[100.0, -100.0], [-100.0, 100.0]]
D1 = -5.746767514361565e-06


def started(n: int = 2, data_size: int = 256) -> GenericClientSession:
    session = GenericClientSession()
    events = session.feed(ids(n, n, n, 0, 1, 0, 0, 0, n, 0, data_size))
    assert events == [Setup(Sizes((n, n, n, 0, 1), (0, 0, 0, n, 0)), data_size)]
    return session


def msg(code: float, *slots: float, size: int = 256) -> bytes:
    return vector((code, *slots), size)


def test_id_is_the_verbatim_n2_sequence() -> None:
    assert ids(2, 2, 2, 0, 1, 0, 0, 0, 2, 0, 256) == ID_N2
    session = GenericClientSession()
    (setup,) = session.feed(ID_N2)
    assert setup == Setup(Sizes((2, 2, 2, 0, 1), (0, 0, 0, 2, 0)), 256)
    assert setup.sizes.ndof == 2
    assert session.data_size == 256 and session.buffered == 0


def test_trace_messages_6_8_9_and_replies_byte_exact() -> None:
    session = started()
    (q6,) = session.feed(MSG6)
    assert q6 == Query("k_tangent")
    reply6 = session.answer(q6, matrix=K2)
    assert len(reply6) == 2048
    assert reply6[:32] == REPLY6 and reply6[32:] == bytes(2016)

    (trial,) = session.feed(MSG8)
    assert trial == Trial(
        disp=(0.0, D1),
        vel=(0.0, -1.149353502872313e-03),
        accel=(0.0, -0.2298707005744626),
        force=None,
        time=0.01,
    )
    (q9,) = session.feed(MSG9)
    assert q9 == Query("force")
    reply9 = session.answer(q9, measured=Measured(disp=trial.disp, force=matvec(K2, trial.disp)))
    assert reply9 == REPLY9 + bytes(2048 - 16)


def test_matrix_replies_are_column_major() -> None:
    session = started()
    (query,) = session.feed(msg(13))
    reply = session.answer(query, matrix=[[2.0, 1.0], [0.0, 3.0]])
    assert doubles(reply)[:4] == (2.0, 0.0, 1.0, 3.0)  # §2.4: [2,0,1,3], not row-major
    assert doubles(reply)[4:] == (0.0,) * 252


@pytest.mark.parametrize(
    ("code", "kind"), [(12, "k_init"), (13, "k_tangent"), (14, "damp"), (15, "mass")]
)
def test_every_matrix_query(code: int, kind: str) -> None:
    session = started(n=3)
    (query,) = session.feed(msg(code))
    assert query == Query(kind)
    m = [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0], [7.0, 8.0, 9.0]]
    assert doubles(session.answer(query, matrix=m))[:9] == (1, 4, 7, 2, 5, 8, 3, 6, 9)


def test_damp_and_mass_default_to_zeros_but_stiffness_does_not() -> None:
    session = started()
    assert session.answer(Query("damp")) == bytes(2048)
    assert session.answer(Query("mass")) == bytes(2048)
    with pytest.raises(ValueError, match="needs a matrix"):
        session.answer(Query("k_tangent"))
    with pytest.raises(ValueError, match="2x2"):
        session.answer(Query("k_init"), matrix=[[1.0, 2.0]])


def test_single_quantity_and_daq_queries() -> None:
    session = started(n=2)
    events = session.feed(b"".join(msg(c) for c in (6, 7, 8, 9, 11)))
    assert [e.kind for e in events] == ["daq", "disp", "vel", "accel", "time"]  # type: ignore[union-attr]
    m = Measured(disp=(1.0, 2.0), force=(3.0, 4.0), vel=(5.0, 6.0), accel=(7.0, 8.0), time=9.5)
    # genericClient's DAQ is force only, so daq == q; the others go to slot 0
    assert doubles(session.answer(Query("daq"), measured=m))[:3] == (3.0, 4.0, 0.0)
    assert doubles(session.answer(Query("disp"), measured=m))[:3] == (1.0, 2.0, 0.0)
    assert doubles(session.answer(Query("vel"), measured=m))[:3] == (5.0, 6.0, 0.0)
    assert doubles(session.answer(Query("accel"), measured=m))[:3] == (7.0, 8.0, 0.0)
    assert doubles(session.answer(Query("time"), measured=m))[:2] == (9.5, 0.0)
    with pytest.raises(ValueError, match="expects 2"):
        session.answer(Query("force"), measured=Measured(disp=(1.0,), force=(1.0, 2.0, 3.0)))
    with pytest.raises(ValueError, match="measured"):
        session.answer(Query("force"))


def test_quantities_follow_the_daq_layout_of_other_simapp_clients() -> None:
    """A client whose DAQ is [disp, force] gets the force at slot n, like SimAppElemServer."""
    session = GenericClientSession()
    session.feed(ids(2, 0, 0, 0, 1, 2, 0, 0, 2, 0, 16))
    m = Measured(disp=(1.0, 2.0), force=(3.0, 4.0))
    assert doubles(session.answer(Query("daq"), measured=m)) == (1, 2, 3, 4) + (0.0,) * 12
    assert doubles(session.answer(Query("force"), measured=m))[:4] == (0.0, 0.0, 3.0, 4.0)
    (trial,) = session.feed(msg(3, 0.5, 0.25, 7.0, size=16))
    assert trial == Trial(disp=(0.5, 0.25), time=7.0)


def test_commit_carries_the_trial_time_and_die_ends_the_session() -> None:
    session = started()
    events = session.feed(msg(5, 0.0, D1, 0, 0, 0, 0, 0.25) + msg(99, 0.0, D1, 0, 0, 0, 0, 0.25))
    assert events == [Commit(0.25), Die()]
    assert session.finished
    with pytest.raises(ProtocolError, match="after DIE"):
        session.feed(b"\x00")


def test_bytes_after_die_in_the_same_chunk_are_refused() -> None:
    session = started()
    with pytest.raises(ProtocolError, match="after DIE"):
        session.feed(msg(99) + b"\x00\x01")


@pytest.mark.parametrize("code", [1, 2, 4])
def test_info_codes_need_no_reply(code: int) -> None:
    session = started()
    (event,) = session.feed(msg(code))
    assert isinstance(event, Info) and str(code) in event.text


@pytest.mark.parametrize("code", [0.0, 4.1, 4.2, 42.0, 50.0, 98.0, -3.0, 1e300, math.nan, math.inf])
def test_unknown_or_fractional_codes_are_protocol_errors(code: float) -> None:
    session = started()
    with pytest.raises(ProtocolError, match="command code"):
        session.feed(msg(code))


@pytest.mark.parametrize(
    ("sizes", "reason"),
    [
        ((2, 2, 2, 0, 1, 0, 0, 0, 2, 0, -256), "negative"),
        ((-2, 2, 2, 0, 1, 0, 0, 0, 2, 0, 256), "negative"),
        ((0, 0, 0, 0, 1, 0, 0, 0, 0, 0, 256), "no DOFs"),
        ((2, 2, 2, 0, 1, 0, 0, 0, 2, 0, 7), "smaller than the 8"),  # 1+3n+1 = 8
        ((20, 20, 20, 0, 1, 0, 0, 0, 20, 0, 256), "smaller than the 400"),  # n*n
        ((2, 2, 2, 0, 1, 0, 0, 0, 2, 0, 1 << 21), "absurdly large"),
        ((2, 2, 2, 0, 1, 0, 0, 0, 3, 0, 256), "inconsistent"),
        ((2, 2, 2, 0, 2, 0, 0, 0, 2, 0, 256), "time block"),
        ((2**30, 2**30, 2**30, 0, 1, 0, 0, 0, 2**30, 0, 2**31 - 1), "absurdly large"),
    ],
)
def test_bad_sizes_ids_are_protocol_errors(sizes: tuple[int, ...], reason: str) -> None:
    with pytest.raises(ProtocolError, match=reason):
        GenericClientSession().feed(ids(*sizes))


def test_datasize_rules_match_genericclient() -> None:
    """GenericClient raises dataSize to max(user, 1+3n+1, n*n); exactly that is accepted."""
    for n, ds in ((1, 5), (2, 8), (3, 11), (4, 16), (6, 36), (10, 100)):
        session = GenericClientSession()
        (setup,) = session.feed(ids(n, n, n, 0, 1, 0, 0, 0, n, 0, ds))
        assert setup.data_size == ds  # type: ignore[union-attr]
        (q,) = session.feed(msg(13, size=ds))
        assert len(session.answer(q, matrix=[[1.0] * n] * n)) == 8 * ds


def test_data_size_16_gives_128_byte_messages() -> None:
    session = started(data_size=16)
    (trial,) = session.feed(msg(3, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 0.5, size=16))
    assert trial == Trial((1.0, 2.0), (3.0, 4.0), (5.0, 6.0), None, 0.5)
    (q,) = session.feed(msg(10, size=16))
    assert len(session.answer(q, measured=Measured(disp=(0, 0), force=(1, 2)))) == 128


def test_byte_by_byte_feeding_gives_the_same_events() -> None:
    stream = ID_N2 + MSG8 + MSG9 + MSG6 + msg(5, 0, D1, 0, 0, 0, 0, 0.01) + msg(99)
    whole = GenericClientSession().feed(stream)
    session = GenericClientSession()
    assert feed_bytewise(session, stream) == whole
    assert session.buffered == 0
    assert [type(e) for e in whole] == [Setup, Trial, Query, Query, Commit, Die]
    session = GenericClientSession()
    assert feed_chunks(session, stream, [1, 43, 2047, 1, 3000, 5]) == whole


def test_buffered_reports_pending_bytes() -> None:
    session = GenericClientSession()
    session.feed(ID_N2[:10])
    assert session.buffered == 10
    session.feed(ID_N2[10:] + MSG8[:100])
    assert session.buffered == 100
    session.feed(MSG8[100:])
    assert session.buffered == 0


def test_answer_before_setup_is_a_server_bug() -> None:
    with pytest.raises(ValueError):
        GenericClientSession().answer(Query("force"))
    with pytest.raises(ValueError, match="cannot answer"):
        started().answer(Query("bogus"))


def test_decode_is_cheap() -> None:
    """The per-step path: a 2048-byte message must decode in a few µs (generous bound)."""
    session = started()
    m = Measured(disp=(0.0, D1), force=(1.0, 2.0))
    rounds = 20000
    start = time.perf_counter()
    for _ in range(rounds):
        session.feed(MSG8)
        session.feed(MSG9)
        session.answer(Query("force"), measured=m)
    per_round = (time.perf_counter() - start) / rounds
    assert per_round < 100e-6, f"{per_round * 1e6:.1f} µs per trial+query+answer"


# ---------------------------------------------------------------- UDP


def test_udp_handshake_id_and_messages() -> None:
    session = GenericClientUdpSession()
    assert session.feed(b"a") == [Send(b"b")]
    assert session.feed(b"a") == [Send(b"b")]  # a re-sent greeting is answered again
    (setup,) = session.feed(ID_N2)
    assert setup.data_size == 256  # type: ignore[union-attr]
    assert session.feed(MSG8) == [GenericClientSession().feed(ID_N2 + MSG8)[1]]
    assert session.feed(MSG9) == [Query("force")]
    assert session.feed(msg(99)) == [Die()]
    with pytest.raises(ProtocolError, match="after DIE"):
        session.feed(MSG8)


def test_udp_large_messages_arrive_as_9126_byte_chunks() -> None:
    n, ds = 40, 1600  # 12800 bytes: 9126 + 3674
    session = GenericClientUdpSession()
    session.feed(b"a")
    session.feed(ids(n, n, n, 0, 1, 0, 0, 0, n, 0, ds))
    trial = msg(3, *range(1, 3 * n + 2), size=ds)
    chunks = split_datagrams(trial)
    assert [len(c) for c in chunks] == [UDP_MAX_DATAGRAM, 8 * ds - UDP_MAX_DATAGRAM]
    assert session.feed(chunks[0]) == []
    assert session.buffered == UDP_MAX_DATAGRAM
    (event,) = session.feed(chunks[1])
    assert isinstance(event, Trial) and event.disp == tuple(float(i) for i in range(1, n + 1))
    assert event.time == float(3 * n + 1)
    assert session.feed(msg(13, size=ds)[:UDP_MAX_DATAGRAM]) == []
    with pytest.raises(ProtocolError, match="expected 3674"):
        session.feed(bytes(100))
    reply = GenericClientUdpSession.datagrams(bytes(8 * ds))
    assert [len(c) for c in reply] == [9126, 3674]


@pytest.mark.parametrize(
    "datagrams",
    [
        [b"x"],  # wrong greeting
        [b"ab"],
        [b"a", ID_N2[:40]],  # short ID datagram
        [b"a", ID_N2 + b"\x00"],  # long ID datagram
        [b"a", ID_N2, MSG8[:1024]],  # short message datagram
        [b"a", ID_N2, MSG8 + bytes(8)],
    ],
)
def test_udp_bad_datagrams_are_protocol_errors(datagrams: list[bytes]) -> None:
    session = GenericClientUdpSession()
    with pytest.raises(ProtocolError):
        for d in datagrams:
            session.feed(d)


def test_struct_view_inputs_are_accepted() -> None:
    """The server may hand over memoryviews of a recv buffer; nothing may be kept by reference."""
    session = GenericClientSession()
    buf = bytearray(ID_N2 + MSG8[:50])
    session.feed(memoryview(buf))
    buf[:] = bytes(len(buf))  # the server reuses its buffer
    (trial,) = session.feed(memoryview(MSG8[50:]))
    assert trial.disp == (0.0, D1)  # type: ignore[union-attr]
