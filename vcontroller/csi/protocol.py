"""The CSI wire format: one JSON object per line over TCP (docs/csi-protocol.md).

Why JSON lines: the MTS CSI is a DLL, so there is no vendor wire format to copy, and lab
engineers need to write clients in LabVIEW, MATLAB or Python with nothing but a TCP socket and
a JSON library.  Python's ``json`` writes floats with ``repr``, so every double round-trips
bit for bit.

Framing: UTF-8, each message ends with LF (a CR before it is ignored, blank lines are
skipped), at most ``MAX_LINE_BYTES`` bytes including the LF.  Requests are
``{"id": n, "op": "...", ...fields}``; replies ``{"id": n, "ok": true, "state": ..., ...}`` or
``{"id": n, "ok": false, "error": "...", "state": ...}``; unsolicited events (only when the
client asked for them in ``hello``) are ``{"event": "...", ...}`` and carry no ``id``.

Anything that breaks the framing or the request schema below (bad JSON, NaN/Infinity,
duplicate keys, a non-object, a missing or non-integer id, an unknown op, an unknown field, a
field of the wrong type) raises ``ProtocolError``: the server closes such a connection rather
than guess.  Requests that are well formed but refused (wrong state, wrong channel count,
unknown channel) get an error reply instead.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from vcontroller import lines

__all__ = [
    "DEFAULT_PORT",
    "MAX_LINE_BYTES",
    "OPS",
    "PROTOCOL",
    "STATES",
    "VERSION",
    "Event",
    "LineBuffer",
    "MessageTooLarge",
    "ProtocolError",
    "Reply",
    "Request",
    "decode_line",
    "encode",
    "encode_error",
    "encode_event",
    "encode_reply",
    "encode_request",
    "parse_message",
    "parse_request",
]

PROTOCOL = "vcontroller-csi"
VERSION = 1
DEFAULT_PORT = 7930
MAX_LINE_BYTES = 1 << 20  # 1 MiB, LF included
MAX_ID = (1 << 53) - 1  # integers a double (LabVIEW, MATLAB, JavaScript) holds exactly



class ProtocolError(Exception):
    """Bytes that break the CSI framing or request schema; the connection must close.

    The station's CSI session (``vcontroller.ports.csi``) raises a subclass that is also the
    port server's ``ports.base.ProtocolError``, so this module needs nothing from ``ports``.
    """


class MessageTooLarge(ValueError):
    """A message that would not fit in one line of ``MAX_LINE_BYTES`` once encoded.

    Parameters
    ----------
    size : int
        The encoded message's length in bytes (kept as ``size``).
    """

    def __init__(self, size: int) -> None:
        super().__init__(f"message of {size} bytes exceeds {MAX_LINE_BYTES}")
        self.size = size


# CSI controller states on the wire (CsiControllerState without the "CsiCtlr" prefix).
STATES = ("Initial", "Ready", "HardwareReady", "TestRunning")

# op -> {field: (kind, required)}.  Kinds: str, bool, int, number, numbers, matrix, object.
OPS: dict[str, dict[str, tuple[str, bool]]] = {
    "hello": {
        "protocol": ("str", False),
        "version": ("int", False),
        "client": ("str", False),
        "events": ("bool", False),
        "crlf": ("bool", False),
    },
    "getStations": {},
    "getStationName": {},
    "setStationName": {"name": ("str", True)},
    "getControlChannels": {},
    "getSignals": {},
    "getDimensions": {},
    "loadConfiguration": {"configuration": ("object", True)},
    "getConfiguration": {},
    "getState": {},
    "reset": {},
    "startHardware": {},
    "startTest": {},
    "stopTest": {},
    "stopHardware": {},
    "resetTime": {},
    "runRamp": {"rampTime": ("number", True), "values": ("numbers", True), "wait": ("bool", False)},
    "runProfile": {"deltaT": ("number", True), "points": ("matrix", True), "wait": ("bool", False)},
    "rampStatus": {"rampId": ("int", True)},
    "acquireFeedback": {"rampId": ("int", True)},
}


@dataclass(frozen=True, slots=True)
class Request:
    """A schema-checked request; ``params`` holds only the op's documented fields.

    Parameters
    ----------
    id : int
        The client's request id.
    op : str
        The operation.
    params : mapping
        The op's fields, checked against ``OPS``.
    size : int
        The request's length on the wire in bytes (0 when unknown): the station bounds
        the memory of requests waiting in a queue by it.
    """

    id: int
    op: str
    params: Mapping[str, Any]
    size: int = field(default=0, compare=False)


@dataclass(frozen=True, slots=True)
class Reply:
    """A reply to one request.

    Parameters
    ----------
    id : int
        The request's id.
    ok : bool
        Whether the request was carried out.
    error : str
        The refusal's message ("" when ``ok``).
    fields : mapping
        The other fields (``state`` and the op's results), without id/ok/error.
    """

    id: int
    ok: bool
    error: str
    fields: Mapping[str, Any]


@dataclass(frozen=True, slots=True)
class Event:
    """An unsolicited message (rampComplete, profileComplete, error).

    Parameters
    ----------
    name : str
        The ``event`` field.
    fields : mapping
        The other fields.
    """

    name: str
    fields: Mapping[str, Any]


# ------------------------------------------------------------------ framing


class LineBuffer(lines.LineBuffer):
    """Splits a byte stream into CSI lines; ProtocolError once a line outgrows the limit.

    The project's one line buffer (vcontroller/lines.py) with the CSI's framing: a CR before
    the LF is dropped, blank lines are skipped.

    Parameters
    ----------
    max_line : int
        The longest line accepted, in bytes, LF included.
    """

    def __init__(self, max_line: int = MAX_LINE_BYTES) -> None:
        super().__init__(max_line)

    def feed(self, data: bytes) -> list[bytes]:
        """Append ``data`` and take the lines it completes.

        Parameters
        ----------
        data : bytes
            What arrived (any split of the stream).

        Returns
        -------
        list of bytes
            The complete lines without CR LF, blank lines dropped; a partial line is kept.
        """
        try:
            raw = super().feed(data)
        except lines.LineTooLong as exc:
            raise ProtocolError(str(exc)) from None
        out = []
        for line in raw:
            if line.endswith(b"\r"):
                line = line[:-1]
            if line.strip(b" \t\r"):
                out.append(line)
        return out


def _reject_constant(name: str) -> float:
    raise ValueError(f"{name} is not allowed")


def _finite_float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise ValueError(f"number {text} is out of range")
    return value


def _no_duplicates(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise ValueError(f"duplicate key {key!r}")
        out[key] = value
    return out


def decode_line(line: bytes) -> dict[str, Any]:
    """One line -> a JSON object; ProtocolError for anything else.

    Parameters
    ----------
    line : bytes
        One line without its LF.

    Returns
    -------
    dict
        The object (no NaN/Infinity, no duplicate keys).
    """
    try:
        text = line.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ProtocolError(f"line is not UTF-8 ({exc.reason} at byte {exc.start})") from None
    try:
        obj = json.loads(
            text,
            parse_constant=_reject_constant,
            parse_float=_finite_float,
            object_pairs_hook=_no_duplicates,
        )
    except (ValueError, RecursionError) as exc:
        raise ProtocolError(f"malformed JSON: {exc}") from None
    if not isinstance(obj, dict):
        raise ProtocolError(f"message must be a JSON object, not {type(obj).__name__}")
    return obj


def encode(obj: Mapping[str, Any]) -> bytes:
    """One message -> one line (ASCII JSON, shortest exact floats, LF).

    Parameters
    ----------
    obj : mapping
        The message (finite numbers only).

    Returns
    -------
    bytes
        The line; MessageTooLarge when it would exceed ``MAX_LINE_BYTES``.
    """
    data = json.dumps(obj, ensure_ascii=True, allow_nan=False, separators=(",", ":")) + "\n"
    raw = data.encode("ascii")
    if len(raw) > MAX_LINE_BYTES:
        raise MessageTooLarge(len(raw))
    return raw


# ------------------------------------------------------------------ schema


def _is_int(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _number(value: Any, where: str) -> float:
    if not _is_number(value):
        raise ProtocolError(f"{where} must be a number")
    result = float(value)  # a huge JSON integer overflows here
    if not math.isfinite(result):
        raise ProtocolError(f"{where} is out of range")
    return result


def _field(op: str, name: str, kind: str, value: Any) -> Any:
    where = f"{op}.{name}"
    if kind == "str":
        if not isinstance(value, str):
            raise ProtocolError(f"{where} must be a string")
        return value
    if kind == "bool":
        if not isinstance(value, bool):
            raise ProtocolError(f"{where} must be true or false")
        return value
    if kind == "int":
        if not _is_int(value) or not -MAX_ID <= value <= MAX_ID:
            raise ProtocolError(f"{where} must be an integer")
        return value
    if kind == "number":
        try:
            return _number(value, where)
        except OverflowError:
            raise ProtocolError(f"{where} is out of range") from None
    if kind == "numbers":
        if not isinstance(value, list):
            raise ProtocolError(f"{where} must be a list of numbers")
        try:
            return tuple(_number(v, f"{where}[{i}]") for i, v in enumerate(value))
        except OverflowError:
            raise ProtocolError(f"{where} holds a number out of range") from None
    if kind == "matrix":
        if not isinstance(value, list):
            raise ProtocolError(f"{where} must be a list of lists of numbers")
        return tuple(_field(op, f"{name}[{i}]", "numbers", row) for i, row in enumerate(value))
    if kind == "object":
        if not isinstance(value, dict):
            raise ProtocolError(f"{where} must be an object")
        return value
    raise AssertionError(kind)


def parse_request(obj: Mapping[str, Any], size: int = 0) -> Request:
    """Check a decoded message against the request schema (ProtocolError when it fails).

    Parameters
    ----------
    obj : mapping
        A decoded line (``decode_line``).
    size : int
        The line's length in bytes, carried into the Request.

    Returns
    -------
    Request
        The checked request.
    """
    if "id" not in obj:
        raise ProtocolError("request has no 'id'")
    rid = obj["id"]
    if not _is_int(rid) or not 0 <= rid <= MAX_ID:
        raise ProtocolError("request 'id' must be an integer from 0 to 2**53-1")
    if "op" not in obj:
        raise ProtocolError(f"request {rid} has no 'op'")
    op = obj["op"]
    if not isinstance(op, str):
        raise ProtocolError(f"request {rid}: 'op' must be a string")
    schema = OPS.get(op)
    if schema is None:
        raise ProtocolError(f"request {rid}: unknown op {op!r}")
    params: dict[str, Any] = {}
    for key, value in obj.items():
        if key in ("id", "op"):
            continue
        if key not in schema:
            raise ProtocolError(f"request {rid}: op {op!r} has no field {key!r}")
        params[key] = _field(op, key, schema[key][0], value)
    for key, (_kind, required) in schema.items():
        if required and key not in params:
            raise ProtocolError(f"request {rid}: op {op!r} needs field {key!r}")
    return Request(rid, op, params, size)


def parse_message(obj: Mapping[str, Any]) -> Reply | Event:
    """Client side: a decoded server message -> Reply or Event (ProtocolError otherwise).

    Parameters
    ----------
    obj : mapping
        A decoded line from the server.

    Returns
    -------
    Reply or Event
        The message.
    """
    if "event" in obj:
        name = obj["event"]
        if not isinstance(name, str):
            raise ProtocolError("'event' must be a string")
        return Event(name, {k: v for k, v in obj.items() if k != "event"})
    rid = obj.get("id")
    ok = obj.get("ok")
    if not _is_int(rid) or not isinstance(ok, bool):
        raise ProtocolError("reply needs an integer 'id' and a boolean 'ok'")
    error = obj.get("error", "")
    if not ok and not isinstance(error, str):
        raise ProtocolError("error reply needs a string 'error'")
    fields = {k: v for k, v in obj.items() if k not in ("id", "ok", "error")}
    return Reply(rid, ok, error if not ok else "", fields)


# ------------------------------------------------------------------ builders


def encode_request(rid: int, op: str, **params: Any) -> bytes:
    """Client side: one request line.

    Parameters
    ----------
    rid : int
        The request id.
    op : str
        The operation.
    **params
        The op's fields.

    Returns
    -------
    bytes
        The line.
    """
    return encode({"id": rid, "op": op, **params})


def encode_reply(rid: int, **fields: Any) -> bytes:
    """Server side: a success reply.

    Parameters
    ----------
    rid : int
        The request's id.
    **fields
        ``state`` and the op's results.

    Returns
    -------
    bytes
        The line.
    """
    return encode({"id": rid, "ok": True, **fields})


def encode_error(rid: int, message: str, **fields: Any) -> bytes:
    """Server side: a refusal with the reason a lab engineer should read.

    Parameters
    ----------
    rid : int
        The request's id.
    message : str
        The reason.
    **fields
        ``state`` and any other fields.

    Returns
    -------
    bytes
        The line.
    """
    return encode({"id": rid, "ok": False, "error": message, **fields})


def encode_event(name: str, **fields: Any) -> bytes:
    """Server side: an unsolicited event.

    Parameters
    ----------
    name : str
        The event (rampComplete, profileComplete, error).
    **fields
        Its fields.

    Returns
    -------
    bytes
        The line.
    """
    return encode({"event": name, **fields})
