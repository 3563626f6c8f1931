"""libMtsCsiCom's bytes on the wire, against docs/csi-protocol.md and vcontroller.csi's encoder.

A small CSI server in the test (a thread on a real socket) answers as the protocol says and
keeps every line the C++ driver sends.  Those lines must be, byte for byte, the lines
``vcontroller.csi.protocol.encode_request`` builds for the same calls (JSON with "," and ":"
separators, ASCII with \\uXXXX escapes, floats in their shortest round-trip form), and the
lines of the complete session in the page's §7.  The library also handles what a server may
send: events between replies, CR LF line ends, blank lines, ``null`` feedback (NaN)."""

from __future__ import annotations

import json
import math
import re
import select
import socket
import threading
from pathlib import Path
from typing import Any

from hybrid_helpers import REPO
from mtscsi_helpers import RUN_TIMEOUT, Build, parse_steps, run_driver, start_driver

from vcontroller.csi import protocol
from vcontroller.csi.config import load

SPEC = REPO / "docs" / "csi-protocol.md"
DOC_CFG = """<?xml version='1.0' encoding='utf-8' ?>
<Configuration name='' version='1.0'>
  <ControlPointSet>
    <ControlPoint name='Control Point #1'>
      <DegreeOfFreedomSet>
        <DegreeOfFreedom name='DOF #1' mts793ControlChannel='Ch 1'
                         mts793ControlMode='Displacement' />
      </DegreeOfFreedomSet>
      <FeedbackSignalSet>
        <FeedbackSignal name='Ch 1 Displacement' mts793Signal='Ch 1 Displacement' />
        <FeedbackSignal name='Ch 1 Force' mts793Signal='Ch 1 Force' />
      </FeedbackSignalSet>
    </ControlPoint>
  </ControlPointSet>
  <DimensionUnitSet>
    <DimensionUnit dimension='Length' unit='in' />
    <DimensionUnit dimension='Force' unit='kip' />
  </DimensionUnitSet>
</Configuration>
"""
STATES = {"loadConfiguration": "Ready", "startHardware": "HardwareReady",
          "startTest": "TestRunning", "stopTest": "HardwareReady", "stopHardware": "Ready",
          "reset": "Initial"}


class FakeStation:
    """One CSI connection served by a thread: replies per the protocol, keeps the raw lines.

    ``crlf`` ends the server's lines with CR LF; ``chatter`` puts a blank line and an event
    before every runRamp reply; ``invalid`` sends the force of every ramp as ``null``."""

    def __init__(self, crlf: bool = False, chatter: bool = False, invalid: bool = False,
                 hold: bool = False) -> None:
        self.listener = socket.create_server(("127.0.0.1", 0))
        self.listener.settimeout(30.0)
        self.port = self.listener.getsockname()[1]
        self.lines: list[bytes] = []
        self.crlf, self.chatter, self.invalid = crlf, chatter, invalid
        self.hold = hold  # defer each runRamp reply until release is set, as a ramp in progress
        self.holding = threading.Event()
        self.release = threading.Event()
        self.sent_while_held: list[bytes] = []
        self.error: BaseException | None = None
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _send(self, conn: socket.socket, obj: dict[str, Any]) -> None:
        end = b"\r\n" if self.crlf else b"\n"
        conn.sendall(protocol.encode(obj).rstrip(b"\n") + end)

    def _serve(self) -> None:
        try:
            conn, _ = self.listener.accept()
            conn.settimeout(30.0)
            f = conn.makefile("rb")
            ramp = 0
            state = "Initial"
            while line := f.readline():
                self.lines.append(line)
                req = json.loads(line)
                rid, op = req["id"], req["op"]
                state = STATES.get(op, state)
                rep: dict[str, Any] = {"id": rid, "ok": True, "state": state}
                if op == "hello":
                    rep.update(protocol="vcontroller-csi", version=1, server="fake",
                               station="Fake station", systemRate=1024, events=True, crlf=False)
                elif op == "acquireFeedback":
                    rep.update(rampId=req["rampId"], values=[0.0, 0.0], time=0.0)
                elif op == "runRamp":
                    ramp += 1
                    force = None if self.invalid else 0.5 * req["values"][0]
                    rep.update(rampId=ramp, done=True, values=[*req["values"], force],
                               time=0.01 * ramp)
                    if self.chatter:
                        conn.sendall(b"\r\n  \n")
                        self._send(conn, {"event": "rampComplete", "state": state,
                                          "rampId": 1000 + ramp, "done": True,
                                          "values": [0.0, 0.0], "time": 0.0})
                        self._send(conn, {"event": "error", "state": state,
                                          "message": f"test event {ramp}"})
                    if self.hold:
                        self.holding.set()
                        if select.select([conn], [], [], 0.5)[0]:
                            self.sent_while_held.append(conn.recv(65536))
                        assert self.release.wait(30.0)
                self._send(conn, rep)
            conn.close()
        except BaseException as exc:  # reported by the test, not lost in the thread
            self.error = exc
        finally:
            self.listener.close()

    def join(self) -> list[bytes]:
        self.thread.join(30.0)
        assert not self.thread.is_alive(), "the fake station's thread did not end"
        assert self.error is None, self.error
        return self.lines


def drive(built: Build, cfg: Path, *args: str, **server: bool) -> tuple[Any, list[bytes]]:
    fake = FakeStation(**server)
    proc = run_driver(built, "run", str(cfg), *args, port=fake.port)
    return proc, fake.join()


def test_a_waited_ramp_blocks_until_the_station_reports_it_done(built: Build,
                                                                tmp_path: Path) -> None:
    """While the runRamp reply is deferred the driver sends nothing more and prints no step."""
    cfg = tmp_path / "doc.mtscs"
    cfg.write_text(DOC_CFG)
    fake = FakeStation(hold=True)
    proc = start_driver(built, "run", str(cfg), "--targets", "0.5", "--steps", "1",
                        port=fake.port)
    assert fake.holding.wait(30.0)
    assert proc.poll() is None  # still inside runRamp
    fake.release.set()
    out, err = proc.communicate(timeout=RUN_TIMEOUT)
    lines = fake.join()
    assert proc.returncode == 0, err
    assert fake.sent_while_held == []
    assert [json.loads(x)["op"] for x in lines][-2:] == ["runRamp", "reset"]
    assert [s.feedback for s in parse_steps(out)] == [[0.5, 0.25]]


def expected_session(cfg: Path, targets: list[float], ramp_time: float,
                     stop: bool) -> list[bytes]:
    """vcontroller.csi's encoding of ECMtsCsi's calls (acquireFeedback of a waited ramp is
    answered from the runRamp reply, so it sends nothing)."""
    calls: list[tuple[str, dict[str, Any]]] = [
        ("hello", {"protocol": "vcontroller-csi", "version": 1, "client": "libMtsCsiCom",
                   "events": True}),
        ("loadConfiguration", {"configuration": load(cfg).toDict()}),
        ("startHardware", {}), ("startTest", {}), ("acquireFeedback", {"rampId": -1}),
    ]
    calls += [("runRamp", {"rampTime": ramp_time, "values": [t], "wait": True}) for t in targets]
    if stop:
        calls += [("stopTest", {}), ("stopHardware", {})]
    calls.append(("reset", {}))
    return [protocol.encode_request(i, op, **kw) for i, (op, kw) in enumerate(calls, 1)]


def test_ecmtscsi_session_bytes_equal_the_python_encoders(built: Build, tmp_path: Path) -> None:
    cfg = tmp_path / "doc.mtscs"
    cfg.write_text(DOC_CFG)
    proc, lines = drive(built, cfg, "--targets", "0.1,0.2,-0.35", "--steps", "3", "--stop")
    assert proc.returncode == 0, proc.stderr
    assert lines == expected_session(cfg, [0.1, 0.2, -0.35], 0.01, stop=True)
    assert [s.feedback for s in parse_steps(proc.stdout)] == [[0.1, 0.05], [0.2, 0.1],
                                                               [-0.35, -0.175]]


def test_session_lines_are_the_pages_complete_session(built: Build, tmp_path: Path) -> None:
    """§7's request lines, id aside, for each op the ECMtsCsi sequence sends."""
    cfg = tmp_path / "doc.mtscs"
    cfg.write_text(DOC_CFG)
    proc, lines = drive(built, cfg, "--targets", "0.1", "--steps", "1", "--stop")
    assert proc.returncode == 0, proc.stderr
    page = re.findall(r"^-> (\{.*\})$", SPEC.read_text(), flags=re.M)

    def without_id(line: str) -> str:
        return re.sub(r'^\{"id":\d+,', "{", line.strip())

    ours = {json.loads(x)["op"]: without_id(x.decode()) for x in lines}
    ours["acquireFeedback"] = without_id(lines[4].decode())  # the -1 read, before any ramp
    compared = 0
    for line in page:
        req = json.loads(line)
        if req["op"] in ("hello", "getControlChannels", "rampStatus", "runProfile"):
            continue  # calls ECMtsCsi does not make (hello's client name is the caller's own)
        if req["op"] == "runRamp" and (req.get("wait") is not True or req["values"] != [0.1]):
            continue  # the page's other ramps: not waited, or the wrong channel count
        if req["op"] == "acquireFeedback" and req["rampId"] != -1:
            continue  # a waited ramp's feedback came with its reply: nothing to send
        assert ours[req["op"]] == without_id(line), req["op"]
        compared += 1
    assert compared == 8  # loadConfiguration ... runRamp, stopTest, stopHardware, reset


def test_floats_travel_in_shortest_round_trip_form(built: Build, tmp_path: Path) -> None:
    cfg = tmp_path / "doc.mtscs"
    cfg.write_text(DOC_CFG)
    values = [0.1, 1e-05, 0.0001, 1e16, 1e15, 123456789.125, -0.0, 5e-324, 1.7976931348623157e308,
              2.5, 100.0, 1e22, -3.0000000000000004, 1 / 3, 2.0 ** -30, 6.02214076e23]
    args = ["--targets", ",".join(repr(v) for v in values), "--steps", str(len(values))]
    proc, lines = drive(built, cfg, *args, "--ramp-time", "0.125")
    assert proc.returncode == 0, proc.stderr
    ramps = [x for x in lines if b'"op":"runRamp"' in x]
    assert ramps == expected_session(cfg, values, 0.125, stop=False)[5:-1]
    got = [s.targets[0] for s in parse_steps(proc.stdout)]
    assert [math.copysign(1.0, g) for g in got] == [math.copysign(1.0, v) for v in values]
    assert got == values  # and back, bit for bit (printed with %.17g)


def test_names_with_escapes_and_non_ascii_are_encoded_as_python_does(
        built: Build, tmp_path: Path) -> None:
    cfg = tmp_path / "names.mtscs"
    cfg.write_text(DOC_CFG.replace(
        "name='DOF #1'", "name='Déplacement \"x\" &amp; \\ tab&#9;nl&#10;\U0001d6c5 &#x7f;'")
        .replace("name='Control Point #1'", "name='Poutre &lt;1&gt; ü'"), encoding="utf-8")
    proc, lines = drive(built, cfg, "--targets", "0.5", "--steps", "1")
    assert proc.returncode == 0, proc.stderr
    assert lines[1] == expected_session(cfg, [0.5], 0.01, stop=False)[1]
    assert b"\\u00e9" in lines[1] and b"\\ud835\\udec5" in lines[1] and b"\\u007f" in lines[1]


def test_crlf_blank_lines_events_and_invalid_feedback(built: Build, tmp_path: Path) -> None:
    cfg = tmp_path / "doc.mtscs"
    cfg.write_text(DOC_CFG)
    proc, lines = drive(built, cfg, "--targets", "0.25,0.5", "--steps", "2", "--events",
                        crlf=True, chatter=True, invalid=True)
    assert proc.returncode == 0, proc.stderr
    assert lines == expected_session(cfg, [0.25, 0.5], 0.01, stop=False)
    steps = parse_steps(proc.stdout)
    assert [s.feedback[0] for s in steps] == [0.25, 0.5]
    assert all(math.isnan(s.feedback[1]) for s in steps)  # null: an invalid signal
    events = [line for line in proc.stdout.splitlines() if line.startswith("event ")]
    assert events == [  # the events read with each reply, then the waited ramp's completion
        "event rampComplete 1001 0 0", "event error test event 1", "event rampComplete 1 0.25 nan",
        "event rampComplete 1002 0 0", "event error test event 2", "event rampComplete 2 0.5 nan",
    ]
