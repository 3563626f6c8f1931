"""The JSON-lines codec and CsiSession: framing, schema, exact floats and fuzzing."""

from __future__ import annotations

import json
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vcontroller.csi import protocol
from vcontroller.csi.protocol import Event, LineBuffer, ProtocolError, Reply, Request
from vcontroller.ports.csi import CsiSession


def _bits(x: float) -> bytes:
    return struct.pack("<d", x)


def test_request_round_trip() -> None:
    line = protocol.encode_request(7, "runRamp", rampTime=0.01, values=[1, 2.5], wait=True)
    assert line.endswith(b"\n") and line.count(b"\n") == 1
    (req,) = CsiSession().feed(line)
    assert req == Request(7, "runRamp", {"rampTime": 0.01, "values": (1.0, 2.5), "wait": True})
    assert isinstance(req.params["values"][0], float)


@given(st.lists(st.floats(allow_nan=False, allow_infinity=False), min_size=1, max_size=20))
def test_floats_round_trip_bit_for_bit(values: list[float]) -> None:
    (req,) = CsiSession().feed(protocol.encode_request(1, "runRamp", rampTime=0.0, values=values))
    assert [_bits(v) for v in req.params["values"]] == [_bits(v) for v in values]
    # and back out through a reply
    msg = protocol.parse_message(protocol.decode_line(protocol.encode_reply(1, values=values)[:-1]))
    assert isinstance(msg, Reply)
    assert [_bits(v) for v in msg.fields["values"]] == [_bits(v) for v in values]


def test_framing_bytewise_crlf_and_blank_lines() -> None:
    data = (
        protocol.encode_request(1, "getState")
        + b"\r\n\n   \n"
        + protocol.encode_request(2, "hello", version=1)[:-1]
        + b"\r\n"
    )
    session = CsiSession()
    got: list[Request] = []
    for i in range(len(data)):
        got += session.feed(data[i : i + 1])
    assert [(r.id, r.op) for r in got] == [(1, "getState"), (2, "hello")]
    assert session.buffered == 0


def test_partial_line_is_buffered() -> None:
    session = CsiSession()
    line = protocol.encode_request(3, "getState")
    assert session.feed(line[:5]) == []
    assert session.buffered == 5
    assert [r.id for r in session.feed(line[5:] + line)] == [3, 3]


def test_line_limit() -> None:
    session = CsiSession(max_line=64)
    ok = b'{"id":1,"op":"getState"}'
    ok = ok + b" " * (63 - len(ok)) + b"\n"
    assert len(ok) == 64
    assert len(session.feed(ok)) == 1
    with pytest.raises(ProtocolError, match="exceeds 64"):
        CsiSession(max_line=64).feed(ok[:-1] + b" \n")
    with pytest.raises(ProtocolError, match="without LF"):
        CsiSession(max_line=64).feed(b"x" * 64)
    # the default limit is 1 MiB
    with pytest.raises(ProtocolError):
        CsiSession().feed(b" " * protocol.MAX_LINE_BYTES)


def test_line_buffer_does_not_rescan(monkeypatch: pytest.MonkeyPatch) -> None:
    buf = LineBuffer(max_line=1 << 20)
    for _ in range(1000):
        assert buf.feed(b"x" * 100) == []
    assert buf._scanned == buf.buffered == 100_000
    assert buf.feed(b"\n") == [b"x" * 100_000]


@pytest.mark.parametrize(
    ("line", "message"),
    [
        (b"{", "malformed JSON"),
        (b"[1,2]", "must be a JSON object"),
        (b'"hi"', "must be a JSON object"),
        (b'{"id":1,"op":"getState"', "malformed JSON"),
        (b'{"id":1,"op":"runRamp","rampTime":NaN,"values":[]}', "NaN is not allowed"),
        (b'{"id":1,"op":"runRamp","rampTime":Infinity,"values":[]}', "Infinity"),
        (b'{"id":1,"op":"runRamp","rampTime":1e400,"values":[]}', "out of range"),
        (b'{"id":1,"op":"runRamp","rampTime":0,"values":[' + b"9" * 400 + b"]}", "out of range"),
        (b'{"id":1,"id":2,"op":"getState"}', "duplicate key 'id'"),
        (b'{"op":"getState"}', "no 'id'"),
        (b'{"id":true,"op":"getState"}', "'id' must be an integer"),
        (b'{"id":-1,"op":"getState"}', "'id' must be an integer"),
        (b'{"id":1.5,"op":"getState"}', "'id' must be an integer"),
        (b'{"id":9007199254740992,"op":"getState"}', "'id' must be an integer"),
        (b'{"id":1}', "has no 'op'"),
        (b'{"id":1,"op":3}', "'op' must be a string"),
        (b'{"id":1,"op":"selfDestruct"}', "unknown op 'selfDestruct'"),
        (b'{"id":1,"op":"getState","x":1}', "has no field 'x'"),
        (b'{"id":1,"op":"runRamp","values":[1]}', "needs field 'rampTime'"),
        (b'{"id":1,"op":"runRamp","rampTime":"1","values":[1]}', "rampTime must be a number"),
        (b'{"id":1,"op":"runRamp","rampTime":true,"values":[1]}', "rampTime must be a number"),
        (b'{"id":1,"op":"runRamp","rampTime":1,"values":[true]}', r"values\[0\] must be a number"),
        (b'{"id":1,"op":"runRamp","rampTime":1,"values":1}', "list of numbers"),
        (b'{"id":1,"op":"runRamp","rampTime":1,"values":[],"wait":1}', "true or false"),
        (b'{"id":1,"op":"runProfile","deltaT":1,"points":[[1],2]}', r"points\[1\] must be"),
        (b'{"id":1,"op":"acquireFeedback","rampId":1.0}', "rampId must be an integer"),
        (b'{"id":1,"op":"loadConfiguration","configuration":[]}', "must be an object"),
        (b'{"id":1,"op":"setStationName","name":null}', "name must be a string"),
        (b"\xff\xfe{}", "not UTF-8"),
        (b"\xef\xbb\xbf{}", "malformed JSON"),
        (b"[" * 100_000 + b"]" * 100_000, "malformed JSON"),
    ],
)
def test_malformed_requests_raise_protocol_error(line: bytes, message: str) -> None:
    with pytest.raises(ProtocolError, match=message):
        CsiSession().feed(line + b"\n")


def test_large_ids_and_negative_ramp_id_are_fine() -> None:
    (req,) = CsiSession().feed(b'{"id":9007199254740991,"op":"acquireFeedback","rampId":-1}\n')
    assert req.id == 2**53 - 1 and req.params == {"rampId": -1}


def test_every_op_has_a_documented_schema() -> None:
    for op, schema in protocol.OPS.items():
        params = {}
        for name, (kind, required) in schema.items():
            if required:
                params[name] = {
                    "str": "x",
                    "bool": True,
                    "int": 1,
                    "number": 1.0,
                    "numbers": [1.0],
                    "matrix": [[1.0]],
                    "object": {},
                }[kind]
        (req,) = CsiSession().feed(protocol.encode_request(1, op, **params))
        assert req.op == op


def test_encode_refuses_nan_and_oversized_messages() -> None:
    with pytest.raises(ValueError):
        protocol.encode({"x": float("nan")})
    with pytest.raises(ValueError, match="exceeds"):
        protocol.encode({"x": "a" * protocol.MAX_LINE_BYTES})
    assert protocol.encode({"s": "Ünïcode"}).isascii()


def test_parse_message() -> None:
    assert protocol.parse_message({"id": 3, "ok": True, "state": "Ready"}) == Reply(
        3, True, "", {"state": "Ready"}
    )
    assert protocol.parse_message({"id": 3, "ok": False, "error": "no"}) == Reply(
        3, False, "no", {}
    )
    assert protocol.parse_message({"event": "rampComplete", "rampId": 2}) == Event(
        "rampComplete", {"rampId": 2}
    )
    for bad in ({"id": 1}, {"ok": True}, {"id": 1, "ok": False, "error": 3}, {"event": 1}):
        with pytest.raises(ProtocolError):
            protocol.parse_message(bad)


# ------------------------------------------------------------------ fuzzing

_VALID = [
    protocol.encode_request(1, "hello", protocol="vcontroller-csi", version=1, events=True),
    protocol.encode_request(2, "runRamp", rampTime=0.01, values=[0.1, -2.5e-3], wait=True),
    protocol.encode_request(3, "runProfile", deltaT=0.01, points=[[0.0, 1.0], [2.0, 3.0]]),
    protocol.encode_request(4, "acquireFeedback", rampId=-1),
    protocol.encode_request(
        5,
        "loadConfiguration",
        configuration={"name": "", "version": "1.0", "controlPoints": [], "dimensionUnits": []},
    ),
]


def _feed_all(chunks: list[bytes]) -> list[Request]:
    session = CsiSession(max_line=4096)
    out: list[Request] = []
    try:
        for chunk in chunks:
            out += session.feed(chunk)
    except ProtocolError:
        return out
    return out


@settings(max_examples=400)
@given(st.lists(st.binary(max_size=200), max_size=10))
def test_fuzz_random_bytes_only_give_requests_or_protocol_error(chunks: list[bytes]) -> None:
    for req in _feed_all(chunks):
        assert isinstance(req, Request)
        assert req.op in protocol.OPS


@settings(max_examples=400)
@given(
    st.sampled_from(_VALID),
    st.lists(
        st.tuples(
            st.sampled_from(["flip", "insert", "delete"]),
            st.integers(min_value=0, max_value=10_000),
            st.integers(min_value=0, max_value=255),
        ),
        min_size=1,
        max_size=6,
    ),
    st.integers(min_value=1, max_value=64),
)
def test_fuzz_mutated_requests(line: bytes, edits: list[tuple[str, int, int]], chunk: int) -> None:
    data = bytearray(line)
    for kind, pos, byte in edits:
        pos %= max(len(data), 1)
        if kind == "flip" and data:
            data[pos] ^= byte or 1
        elif kind == "insert":
            data.insert(pos, byte)
        elif data:
            del data[pos]
    raw = bytes(data)
    for req in _feed_all([raw[i : i + chunk] for i in range(0, len(raw), chunk)]):
        assert req.op in protocol.OPS
        # whatever got through re-encodes as a valid request
        params = {k: (list(v) if isinstance(v, tuple) else v) for k, v in req.params.items()}
        if req.op == "runProfile":
            params["points"] = [list(p) for p in req.params["points"]]
        again = json.loads(protocol.encode_request(req.id, req.op, **params))
        assert again["op"] == req.op
