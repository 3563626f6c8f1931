"""ShadowSiteSession against the ShadowExpSite byte sequence of wire-protocols.md §4.3."""

from __future__ import annotations

import math

import pytest
from port_helpers import doubles, feed_bytewise, feed_chunks, ids, vector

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
from vcontroller.ports.shadowsite import ShadowSiteSession

HANDSHAKE = bytes.fromhex("01000000")
VERSION = 2.8  # atof("2.8.0 (Build 250501)")
OPEN = vector((1.0, 7.0, VERSION))  # siteTag 7
N = 2
SIZE_TRIAL = (N, N, N, 0, 1)  # an expElement's sizeTrial
SIZE_OUT = (N, N, N, N, 1)  # and sizeOut
SETUP = vector((2.0, 256.0, VERSION)) + ids(*SIZE_TRIAL) + ids(*SIZE_OUT)  # slot 2 is stale
TRIAL = vector((3.0, 0.1, 0.2, 1.0, 2.0, 10.0, 20.0, 0.5))  # [3, d, v, a, t]
DAQ = vector((6.0, 0.1, 0.2, 1.0, 2.0, 10.0, 20.0, 0.5))  # same buffer, slot 0 changed
COMMIT = vector((5.0, 0.1, 0.2, 1.0, 2.0, 10.0, 20.0, 0.5))
DIE = vector((99.0, 7.0, 0.2, 1.0, 2.0, 10.0, 20.0, 0.5))
OPENED = HANDSHAKE + OPEN
SETUP_256 = vector((2.0, 256.0))
MEASURED = Measured(
    disp=(0.1, 0.2), vel=(1.0, 2.0), accel=(10.0, 20.0), force=(-3.0, 4.0), time=0.5
)


def opened(actor_tag: int = 3) -> ShadowSiteSession:
    session = ShadowSiteSession(actor_tag=actor_tag)
    assert session.feed(HANDSHAKE) == [Send(HANDSHAKE)]
    send, info = session.feed(OPEN)
    assert send == Send(vector((0.0, float(actor_tag), VERSION)))
    assert isinstance(info, Info) and "7" in info.text
    return session


def set_up(actor_tag: int = 3) -> ShadowSiteSession:
    session = opened(actor_tag)
    assert session.feed(SETUP) == [Setup(Sizes(SIZE_TRIAL, SIZE_OUT), 256)]
    return session


def test_handshake_open_reply_byte_exact() -> None:
    session = ShadowSiteSession(actor_tag=3)
    (send,) = session.feed(HANDSHAKE)
    assert send.data == b"\x01\x00\x00\x00"  # type: ignore[union-attr]
    events = session.feed(OPEN)
    reply = events[0].data  # type: ignore[union-attr]
    assert len(reply) == 2048
    assert reply[:24] == bytes.fromhex("000000000000000000000000000008406666666666660640")
    assert reply[24:] == bytes(2024)


def test_a_big_endian_client_probe_is_answered_too() -> None:
    session = ShadowSiteSession()
    assert session.feed(bytes.fromhex("00000001")) == [Send(HANDSHAKE)]


def test_version_is_echoed_exactly() -> None:
    """The client exit()s unless slot 2 of the reply equals its own version bit for bit."""
    session = ShadowSiteSession()
    session.feed(HANDSHAKE)
    odd = 2.7999999999999997
    send, _ = session.feed(vector((1.0, 1.0, odd)))
    assert doubles(send.data)[2] == odd  # type: ignore[union-attr]
    assert session.version == odd


def test_full_session_events_and_replies() -> None:
    session = set_up(actor_tag=3)
    trial, query, commit = session.feed(TRIAL + DAQ + COMMIT)
    assert trial == Trial(disp=(0.1, 0.2), vel=(1.0, 2.0), accel=(10.0, 20.0), time=0.5)
    assert query == Query("daq")
    assert commit == Commit(0.5)
    reply = session.answer(query, measured=MEASURED)  # type: ignore[arg-type]
    assert len(reply) == 2048
    assert doubles(reply)[:10] == (0.1, 0.2, 1.0, 2.0, 10.0, 20.0, -3.0, 4.0, 0.5, 0.0)
    assert doubles(reply)[9:] == (0.0,) * 247
    send, die = session.feed(DIE)
    assert send == Send(vector((4.0, 3.0)))  # [OF_ReturnType_received, actorTag]
    assert die == Die() and session.finished
    with pytest.raises(ProtocolError, match="after DIE"):
        session.feed(b"\x00")


def test_zero_size_blocks_are_skipped_both_ways() -> None:
    session = opened()
    (setup,) = session.feed(vector((2.0, 256.0)) + ids(2, 0, 0, 0, 1) + ids(2, 0, 0, 2, 0))
    assert setup == Setup(Sizes((2, 0, 0, 0, 1), (2, 0, 0, 2, 0)), 256)
    (trial,) = session.feed(vector((3.0, 0.5, -0.5, 1.25)))
    assert trial == Trial(disp=(0.5, -0.5), time=1.25)
    (commit,) = session.feed(vector((5.0, 0.5, -0.5, 1.5)))
    assert commit == Commit(1.5)  # time at slot 1 + nd
    reply = session.answer(Query("daq"), measured=Measured(disp=(1.0, 2.0), force=(3.0, 4.0)))
    assert doubles(reply)[:5] == (1.0, 2.0, 3.0, 4.0, 0.0)


def test_no_time_block_means_commit_without_time() -> None:
    session = opened()
    session.feed(vector((2.0, 256.0)) + ids(1, 0, 0, 0, 0) + ids(0, 0, 0, 1, 0))
    assert session.feed(vector((5.0, 0.5, 9.0))) == [Commit(None)]


def test_vectors_switch_from_256_to_data_size_after_setup() -> None:
    """open/setup are 256 doubles whatever -dataSize says; later messages use dataSize."""
    session = opened()
    session.feed(vector((2.0, 16.0)) + ids(*SIZE_TRIAL) + ids(*SIZE_OUT))
    (trial,) = session.feed(vector((3.0, 0.1, 0.2, 1.0, 2.0, 10.0, 20.0, 0.5), 16))
    assert trial.time == 0.5  # type: ignore[union-attr]
    (query,) = session.feed(vector((6.0,), 16))
    assert len(session.answer(query, measured=MEASURED)) == 128  # type: ignore[arg-type]
    send, _ = session.feed(vector((99.0, 7.0), 16))
    assert send == Send(vector((4.0, 3.0), 16))


def test_data_size_rule_is_max_of_user_trial_and_out() -> None:
    """ShadowExpSite sends max(user, 1+nTrial, nOut): exactly that is accepted, less is not."""
    trial, out = (5, 5, 5, 0, 1), (5, 5, 5, 5, 1)  # 1+nTrial = 17, nOut = 21
    session = opened()
    (setup,) = session.feed(vector((2.0, 21.0)) + ids(*trial) + ids(*out))
    assert setup.data_size == 21  # type: ignore[union-attr]
    session = opened()
    with pytest.raises(ProtocolError, match="smaller than the 21"):
        session.feed(vector((2.0, 20.0)) + ids(*trial) + ids(*out))


def test_a_second_setup_at_the_current_size_is_accepted() -> None:
    """Two expElements on one site call setSize twice; the second message is dataSize long."""
    session = opened()
    session.feed(vector((2.0, 16.0)) + ids(*SIZE_TRIAL) + ids(*SIZE_OUT))
    (setup,) = session.feed(vector((2.0, 32.0), 16) + ids(*SIZE_TRIAL) + ids(*SIZE_OUT))
    assert setup.data_size == 32  # type: ignore[union-attr]
    assert len(session.feed(vector((3.0,), 32))) == 1


def test_die_before_setup_is_answered_at_256() -> None:
    session = opened(actor_tag=5)
    send, die = session.feed(vector((99.0, 7.0)))
    assert send == Send(vector((4.0, 5.0))) and die == Die()


def test_byte_by_byte_feeding() -> None:
    stream = HANDSHAKE + OPEN + SETUP + TRIAL + DAQ + COMMIT + DIE
    whole = ShadowSiteSession().feed(stream)
    assert [type(e) for e in whole] == [Send, Send, Info, Setup, Trial, Query, Commit, Send, Die]
    session = ShadowSiteSession()
    assert feed_bytewise(session, stream) == whole
    assert feed_chunks(ShadowSiteSession(), stream, [3, 2, 2047, 2088, 1, 1]) == whole


def test_buffered() -> None:
    session = opened()
    session.feed(SETUP[: 2048 + 10])
    assert session.buffered == 10  # the setup vector is consumed, 10 bytes of ID pending
    session.feed(SETUP[2058:] + TRIAL[:7])
    assert session.buffered == 7


@pytest.mark.parametrize(
    ("stream", "reason"),
    [
        (bytes.fromhex("02000000"), "handshake"),
        (b"GET / HTTP/1.1\r\n", "handshake"),
        (HANDSHAKE + TRIAL, "expected open"),
        (HANDSHAKE + OPEN + TRIAL, "before setup"),
        (HANDSHAKE + OPEN + vector((6.0,)), "before setup"),
        (HANDSHAKE + OPEN + OPEN, "before setup"),
        (HANDSHAKE + OPEN + vector((2.0, 255.5)), "dataSize"),
        (HANDSHAKE + OPEN + vector((2.0, -1.0)), "dataSize"),
        (HANDSHAKE + OPEN + vector((2.0, math.nan)), "dataSize"),
        (HANDSHAKE + OPEN + vector((2.0, 1e12)), "dataSize"),
        (
            HANDSHAKE + OPEN + vector((2.0, 256.0)) + ids(-1, 0, 0, 0, 1) + ids(1, 0, 0, 1, 0),
            "negative",
        ),
        (
            HANDSHAKE + OPEN + vector((2.0, 256.0)) + ids(0, 0, 0, 0, 0) + ids(0, 0, 0, 0, 0),
            "no DOFs",
        ),
        (HANDSHAKE + OPEN + vector((2.0, 256.0)) + ids(1, 0, 0, 0, 3) + ids(1, 0, 0, 1, 0), "time"),
        (HANDSHAKE + OPEN + SETUP + vector((4.0,)), "unexpected command code 4"),
        (HANDSHAKE + OPEN + SETUP + vector((10.0,)), "unexpected command code 10"),
        (HANDSHAKE + OPEN + SETUP + vector((1.0, 7.0, VERSION)), "unexpected command code 1"),
        (HANDSHAKE + OPEN + SETUP + vector((4.1,)), "not an integer"),
        (HANDSHAKE + OPEN + SETUP + vector((math.nan,)), "not an integer"),
        (HANDSHAKE + OPEN + SETUP + DIE + b"\x00", "after DIE"),
    ],
)
def test_protocol_violations(stream: bytes, reason: str) -> None:
    with pytest.raises(ProtocolError, match=reason):
        ShadowSiteSession().feed(stream)


def test_answer_rejects_other_queries() -> None:
    with pytest.raises(ValueError):
        set_up().answer(Query("force"), measured=MEASURED)
    with pytest.raises(ValueError):
        opened().answer(Query("daq"), measured=MEASURED)
