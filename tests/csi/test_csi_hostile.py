"""Hostile CSI requests: each ends in a clear error reply (or a closed connection) with the
station up and its other clients served.

Two levels: the real station (stations/ideal.toml on a CSI port, served in the test process
by ``Station.serve``) over real sockets, and the CsiService against the simulated station
for the paths that need a particular station state.  The CSI port through ``vcontroller
run`` is tests/hybrid/test_hybrid_openfresco_csi.py's.
"""

from __future__ import annotations

import json
import math
import socket
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "ports"))  # hybrid_helpers needs
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "hybrid"))

from csi_sim_station import SimStation
from hybrid_helpers import InProcessStation
from test_csi_service import MNEES, TWO_DOF, Rig

from vcontroller.csi import protocol
from vcontroller.ports.base import ProtocolError
from vcontroller.ports.csi import MAX_QUEUED_BYTES, CsiSession, _Controller, _error

REPO = Path(__file__).resolve().parents[2]
IDEAL = REPO / "stations" / "ideal.toml"
MIB = protocol.MAX_LINE_BYTES

# One DOF of stations/ideal.toml, in inches and kips.
IDEAL_DOF1: dict[str, Any] = {
    "name": "ideal DOF 1",
    "version": "1.0",
    "dimensionUnits": [
        {"dimension": "Length", "unit": "in"},
        {"dimension": "Force", "unit": "kip"},
    ],
    "controlPoints": [
        {
            "name": "Control Point #1",
            "degreesOfFreedom": [
                {
                    "name": "Actuator 1",
                    "mts793ControlChannel": "DOF 1",
                    "mts793ControlMode": "Displacement",
                }
            ],
            "feedbackSignals": [{"name": "d1", "mts793Signal": "DOF 1 Displacement"}],
        }
    ],
}


class Client:
    """A raw CSI connection: one JSON line out, one line back."""

    def __init__(self, port: int) -> None:
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=30.0)
        self.buf = b""
        self.ids = iter(range(1, 1 << 30))

    def send_raw(self, line: bytes) -> None:
        self.sock.sendall(line)

    def line(self) -> bytes:
        """The next line, or b"" once the station closed the connection."""
        while b"\n" not in self.buf:
            chunk = self.sock.recv(1 << 16)
            if not chunk:
                return b""
            self.buf += chunk
        line, self.buf = self.buf.split(b"\n", 1)
        return line

    def call(self, op: str, *, utf8: bool = False, **params: Any) -> dict[str, Any]:
        rid = next(self.ids)
        body = json.dumps({"id": rid, "op": op, **params}, ensure_ascii=not utf8)
        self.send_raw(body.encode("utf-8") + b"\n")
        line = self.line()
        assert line, f"the station closed the connection instead of answering {op}"
        reply = json.loads(line)
        assert reply["id"] == rid
        return reply

    def close(self) -> None:
        self.sock.close()


@contextmanager
def ideal_station(tmp_path: Path) -> Iterator[InProcessStation]:
    """stations/ideal.toml on a CSI port (port 0), its log as ``vcontroller run`` writes it;
    the log is kept in the test's folder."""
    st = InProcessStation(IDEAL, "--protocol", "csi")
    try:
        yield st
    finally:
        st.stop()
        (tmp_path / "station.log").write_text(st.log() + "\n")


# ------------------------------------------------------------------ the real station


def test_a_reply_beyond_the_line_limit_is_an_error_reply_and_the_station_stays_up(
    tmp_path: Path,
) -> None:
    with ideal_station(tmp_path) as st:
        other = Client(st.port)
        station_name = other.call("hello", events=False)["station"]
        assert station_name == "Ideal virtual test system"
        hostile = Client(st.port)

        # 300,000 non-ASCII characters: 600 kB in, 1.8 MB if echoed as ASCII JSON
        name = "é" * 300_000
        reply = hostile.call("setStationName", utf8=True, name=name)
        assert reply["ok"] is False
        assert reply["error"].startswith("unknown station 'ééé")
        assert "(300000 characters)" in reply["error"]
        assert "this server runs" in reply["error"]
        assert len(json.dumps(reply)) < 1000

        # a configuration the station accepts but whose echo would not fit in one line
        cfg = json.loads(json.dumps(IDEAL_DOF1))
        cfg["controlPoints"][0]["degreesOfFreedom"][0]["name"] = "é" * 200_000
        assert hostile.call("loadConfiguration", utf8=True, configuration=cfg)["ok"]
        reply = hostile.call("getConfiguration")
        assert reply["ok"] is False and reply["state"] == "Ready"
        assert "getConfiguration reply would be" in reply["error"]
        assert f"more than the {MIB}-byte line limit" in reply["error"]

        # a refusal naming a huge channel name quotes its start
        cfg["controlPoints"][0]["degreesOfFreedom"][0]["mts793ControlChannel"] = "ü" * 200_000
        reply = hostile.call("loadConfiguration", utf8=True, configuration=cfg)
        assert reply["ok"] is False
        assert reply["error"].startswith("configuration: DOF 'ééé")
        assert "(200000 characters) names control channel 'üüü" in reply["error"]
        assert f"which station {station_name!r} does not have (channels: DOF 1" in reply["error"]
        assert len(reply["error"]) < 1000

        # the hostile connection still works, and so does the other client
        assert hostile.call("getStationName")["name"] == station_name
        assert other.call("getStations")["stations"] == [station_name]
        hostile.close()
        other.close()
        assert st.alive()
    log = st.log()
    assert "getConfiguration reply of" in log and "exceeds the 1048576-byte line limit" in log
    assert "Traceback" not in log


def test_out_of_range_ramps_are_refused_by_the_real_station(tmp_path: Path) -> None:
    with ideal_station(tmp_path) as st:
        c = Client(st.port)
        assert c.call("loadConfiguration", configuration=IDEAL_DOF1)["ok"]
        assert c.call("startHardware")["ok"]
        assert c.call("startTest")["ok"]

        reply = c.call("runRamp", rampTime=1e308, values=[0.0], wait=True)
        assert reply["ok"] is False and reply["state"] == "TestRunning"
        assert reply["error"].startswith("rampTime of 1e+308 s is too long")

        reply = c.call("runProfile", deltaT=1e300, points=[[0.0]], wait=True)
        assert reply["ok"] is False and reply["state"] == "TestRunning"
        assert reply["error"].startswith("deltaT of 1e+300 s is too long")

        # ideal.toml's displacement full scale is ±1e15 mm: 1e300 in is beyond it (and
        # 1e308 in overflows to inf mm in the conversion)
        for value in (1e300, -1e308):
            reply = c.call("runRamp", rampTime=0.01, values=[value], wait=True)
            assert reply["ok"] is False and reply["state"] == "TestRunning", reply
            assert "beyond the full scale of 'DOF 1 Displacement'" in reply["error"]

        # a ramp in range still runs, so nothing above left the station changed
        reply = c.call("runRamp", rampTime=0.01, values=[0.5], wait=True)
        assert reply["ok"] is True and reply["values"] == [0.5]
        c.close()
        assert st.alive()
    log = st.log()
    assert "interlock" not in log and "Traceback" not in log


# ------------------------------------------------------------------ in process


def _running(rig: Rig, conn: str, cfg: dict[str, Any]) -> None:
    rig.ok(conn, "loadConfiguration", configuration=cfg)
    rig.ok(conn, "startHardware")
    rig.ok(conn, "startTest")


def test_handle_answers_every_odd_but_well_formed_request() -> None:
    """Non-finite-after-conversion, huge and odd values: error replies, never an exception."""
    rig = Rig()
    _running(rig, "a", TWO_DOF)
    odd: list[tuple[str, dict[str, Any], str]] = [
        ("runRamp", {"rampTime": 1e308, "values": [0.0, 0.0]}, "too long"),
        ("runRamp", {"rampTime": 0.01, "values": [1e308, 0.0]}, "beyond the full scale"),
        ("runRamp", {"rampTime": 0.01, "values": [0.0, -1e300]}, "beyond the full scale"),
        ("runRamp", {"rampTime": 0.01, "values": [0.0] * 100_000}, "100000 channels"),
        ("runProfile", {"deltaT": 5e-324, "points": [[1e308, 0.0]]}, "beyond the full scale"),
        ("runProfile", {"deltaT": 1e300, "points": [[0.0, 0.0]]}, "too long"),
        ("rampStatus", {"rampId": 2**53 - 1}, "unknown ramp id"),
        ("acquireFeedback", {"rampId": -(2**53) + 1}, "unknown ramp id"),
        ("setStationName", {"name": "\x00" * 100 + "\udcff"}, "unknown station"),
        ("hello", {"protocol": "x" * 500_000}, "this server speaks"),
    ]
    for op, params, message in odd:
        reply = rig.call("a", op, **params)
        assert reply["ok"] is False and message in reply["error"], (op, reply)
        assert reply["state"] == "TestRunning"
        assert len(reply["error"]) < 3000
    assert [c for c in rig.station.calls if c[0] == "ramp"] == []  # none reached the station


def test_a_long_error_message_is_cut_with_a_log_line(capsys: pytest.CaptureFixture[str]) -> None:
    """The backstop for a message no refusal quotes briefly (e.g. a station's own text)."""
    ctl = _Controller("conn 7", "ideal", state="Ready")
    line = _error(ctl, 3, "refused: " + "ä" * 500_000)
    assert len(line) < 20_000
    reply = json.loads(line)
    assert reply == {
        "id": 3,
        "ok": False,
        "error": "refused: " + "ä" * 1991 + "... (message cut, 500009 characters)",
        "state": "Ready",
    }
    assert "'conn 7': error message of 500009 characters cut to 2000" in capsys.readouterr().err


def test_queued_requests_are_bounded_in_bytes() -> None:
    """Pipelined requests behind a deferred reply may not pile up unbounded memory."""
    rig = Rig()
    _running(rig, "a", MNEES)
    _rid, reply = rig.send("a", "runRamp", rampTime=10.0, values=[0.0], wait=True)
    assert reply is None  # deferred: what follows is queued
    line = protocol.encode_request(2, "runProfile", deltaT=0.01, points=[[0.0]] * 150_000)
    assert len(line) < MIB
    session = CsiSession()
    queued = 0
    with pytest.raises(ProtocolError, match=f"exceed {MAX_QUEUED_BYTES} bytes"):
        for _ in range(10):
            (req,) = session.feed(line)
            assert req.size == len(line)
            assert rig.service.handle("a", req) is None
            queued += 1
    assert queued == MAX_QUEUED_BYTES // len(line)


def test_a_finished_profile_lets_go_of_its_points() -> None:
    """Only the feedback of the last 1000 ramps is kept, not their targets."""
    rig = Rig()
    _running(rig, "a", MNEES)
    points = [[0.001 * i] for i in range(1, 501)]
    pid = rig.ok("a", "runProfile", deltaT=0.001, points=points, wait=True)["profileId"]
    superseded = rig.ok("a", "runProfile", deltaT=1.0, points=points)["profileId"]
    rig.ok("a", "runRamp", rampTime=0.0, values=[0.0], wait=True)  # supersedes it
    rig.step()
    jobs = rig.service._ctl["a"].jobs
    assert jobs[pid].done and jobs[pid].segments == []
    assert jobs[superseded].failed and jobs[superseded].segments == []
    assert rig.ok("a", "acquireFeedback", rampId=pid)["values"][0] == pytest.approx(0.5)


def test_deep_json_is_a_protocol_error_or_a_refusal() -> None:
    """Nesting too deep for the decoder closes the connection; nesting the decoder takes
    but the configuration schema does not is an error reply."""
    deep: Any = 0.0
    for _ in range(500):
        deep = {"a": deep}
    rig = Rig()
    for key in ("controlPoints", "dimensionUnits", "name"):
        cfg = json.loads(json.dumps(MNEES))
        cfg[key] = [deep]
        reply = rig.call("a", "loadConfiguration", configuration=cfg)
        assert reply["ok"] is False and reply["state"] == "Initial", reply
        assert "internal error" not in reply["error"]
    line = b'{"id":1,"op":"loadConfiguration","configuration":' + b"[" * 200_000 + b"\n"
    with pytest.raises(ProtocolError, match="malformed JSON"):
        CsiSession().feed(line)


def test_a_station_value_json_cannot_carry_is_an_internal_error_reply(
    capsys: pytest.CaptureFixture[str],
) -> None:
    class NanClock(SimStation):
        def time(self) -> float:
            return math.nan

    rig = Rig(NanClock())
    rig.ok("a", "loadConfiguration", configuration=MNEES)
    msg = rig.call("a", "acquireFeedback", rampId=-1)["error"]
    assert msg.startswith("internal error: the acquireFeedback reply cannot be encoded: ")
    assert "acquireFeedback reply cannot be encoded" in capsys.readouterr().err
    assert rig.ok("a", "getState")["state"] == "Ready"
