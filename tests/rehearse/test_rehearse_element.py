"""GenericClientElement writes OpenSees's genericClient bytes (wire-protocols.md §2.3-2.6):
the 44-byte sizes ID, ``dataSize`` doubles per message, one send buffer whose trial slots
every later message repeats, matrices read column-major; and a rehearsal's session, as the
port's own genericClient session decodes it, is the element's explicit-step sequence."""

from __future__ import annotations

import struct

import numpy as np

from vcontroller.hybrid.rehearsal import GenericClientElement
from vcontroller.ports.base import Commit, Die, Query, Setup, Trial
from vcontroller.ports.genericclient import GenericClientSession


def test_sizes_id_and_trial_bytes_are_the_elements() -> None:
    sent: list[bytes] = []
    replies = [struct.pack("<4d", 100.0, -100.0, -100.0, 100.0) + bytes(8 * 252),
               struct.pack("<2d", 0.5, -0.5) + bytes(8 * 254)]
    elem = GenericClientElement(2, lambda b: sent.append(bytes(b)), lambda n: replies.pop(0))
    elem.setup()
    # §2.3, observed for n = 2: [2,2,2,0,1, 0,0,0,2,0, 256]
    assert sent[0] == bytes.fromhex("02000000020000000200000000000000010000000000000000000000"
                                    "000000000200000000000000" "00010000")
    assert len(sent[1]) == 2048 and struct.unpack_from("<8d", sent[1]) == (3.0,) + (0.0,) * 7
    k = elem.matrix(13)  # §2.6 msg 6: the station answers K column-major
    assert np.array_equal(k, [[100.0, -100.0], [-100.0, 100.0]])
    q = elem.trial_force([0.0, -5.746767514361565e-06], [0.0, -1.149353502872313e-03],
                         [0.0, -0.2298707005744626], 0.01)
    assert q == (0.5, -0.5)
    trial, force = sent[-1][:2048], sent[-1][2048:]
    # §2.6 msg 8's slots, then msg 9: identical except slot 0 = 10.0
    assert struct.unpack_from("<8d", trial) == (
        3.0, 0.0, -5.746767514361565e-06, 0.0, -1.149353502872313e-03, 0.0,
        -0.2298707005744626, 0.01)
    assert force[8:] == trial[8:] and struct.unpack_from("<d", force)[0] == 10.0
    assert trial[64:] == bytes(2048 - 64)


def test_a_steps_messages_decode_as_the_port_session_sees_them() -> None:
    session = GenericClientSession()
    events: list = []
    force = struct.pack("<d", 1.0) + bytes(8 * 255)
    elem = GenericClientElement(1, lambda b: events.extend(session.feed(bytes(b))),
                                lambda n: force)
    elem.setup()
    for step in range(3):
        assert elem.trial_force([0.1 * step], [0.0], [0.0], 0.01 * step) == (1.0,)
        elem.commit()
    elem.die()
    kinds = [type(e).__name__ + (f":{e.kind}" if isinstance(e, Query) else "") for e in events]
    assert kinds == ["Setup", "Trial", *["Trial", "Query:force", "Commit"] * 3, "Die"]
    assert isinstance(events[0], Setup) and events[0].data_size == 256
    trials = [e for e in events if isinstance(e, Trial)]
    assert [t.disp for t in trials] == [(0.0,), (0.0,), (0.1,), (0.2,)]
    commits = [e for e in events if isinstance(e, Commit)]
    assert [c.time for c in commits] == [0.0, 0.01, 0.02]  # each carries its step's trial
    assert isinstance(events[-1], Die)
