"""The CSI client against CsiService over a real TCP socket (server in its own process)."""

from __future__ import annotations

import array
import json
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from vcontroller.csi import (
    CsiController,
    CsiControllerState,
    CsiCtlrEvents,
    CsiException,
    CsiFactory,
    Profile,
    protocol,
)

HERE = Path(__file__).resolve().parent
EXAMPLES = HERE.parents[1] / "examples" / "csi"
MNEES = EXAMPLES / "OpenFresco_mNEES.mtscs"
TWO_DOF = EXAMPLES / "TwoActuators_2DOF.mtscs"
IN = 25.4
KIP = 4.4482216152605
K1 = 2.0  # SimStation's Ch 1 stiffness, kN/mm
S = CsiControllerState


@dataclass
class Server:
    proc: subprocess.Popen[str]
    port: int

    def control(self, line: str) -> list[str]:
        """Send a control line; returns the output lines up to its 'ok'."""
        assert self.proc.stdin is not None and self.proc.stdout is not None
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()
        out = []
        while (reply := self.proc.stdout.readline().strip()) != "ok":
            assert reply, "server died"
            out.append(reply)
        return out

    def controller(self, timeout: float = 10.0) -> CsiController:
        return CsiFactory.newController("127.0.0.1", self.port, timeout=timeout)


@pytest.fixture
def server() -> Iterator[Server]:
    proc = subprocess.Popen(
        [sys.executable, str(HERE / "csi_server.py")],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout is not None
        first = proc.stdout.readline().split()
        assert first and first[0] == "PORT", first
        yield Server(proc, int(first[1]))
    finally:
        if proc.poll() is None:
            assert proc.stdin is not None
            proc.stdin.close()
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


class Recorder(CsiCtlrEvents):
    def __init__(self) -> None:
        self.ramps: list[tuple[int, list[float]]] = []
        self.profiles: list[tuple[int, list[float]]] = []
        self.errors: list[str] = []

    def rampComplete(self, ctlr: CsiController, rampId: int, vals: list[float]) -> None:
        self.ramps.append((rampId, vals))

    def profileComplete(self, ctlr: CsiController, profileId: int, vals: list[float]) -> None:
        self.profiles.append((profileId, vals))

    def error(self, msg: str) -> None:
        self.errors.append(msg)


def test_openfresco_call_sequence(server: Server) -> None:
    """ECMtsCsi: load, startHardware, startTest, ramps of 0.01 s with wait, acquire, stop."""
    ctl = server.controller()
    events = Recorder()
    ctl.setEventHandler(events)
    ctl.loadConfiguration(str(MNEES))
    assert ctl.getState() is S.CsiCtlrReady
    cps = ctl.getConfiguration().getControlPoints()
    n_ctrl = sum(cp.getDegreesOfFreedom().count() for cp in cps)
    n_daq = sum(cp.getFeedbackSignals().count() for cp in cps)
    assert (n_ctrl, n_daq) == (1, 2)

    ctl.startHardware()
    assert ctl.getState() is S.CsiCtlrHardwareReady
    ctl.startTest()
    assert ctl.getState() is S.CsiCtlrTestRunning

    daq = [9.9] * n_daq  # OpenFresco's initial acquire() (rampId -1)
    assert ctl.acquireFeedback(-1, daq) is True
    assert daq == [0.0, 0.0]

    ids = []
    for step in range(1, 11):
        ramp = CsiFactory.newRamp()
        ramp.setWaitUntilCompletion(True)
        ramp.setChannelCount(n_ctrl)
        ramp.setRampTime(0.01)
        ramp[0] = 0.005 * step  # inches
        rid = ctl.runRamp(ramp)
        ids.append(rid)
        assert ctl.acquireFeedback(rid, daq) is True
        assert daq[0] == pytest.approx(0.005 * step, rel=1e-12)
        assert daq[1] == pytest.approx(K1 * 0.005 * step * IN / KIP, rel=1e-12)
    assert len(set(ids)) == 10 and ids == sorted(ids)
    assert [r[0] for r in events.ramps] == ids  # rampComplete for every ramp

    current = ctl.acquireFeedback(-1)
    assert current == pytest.approx([0.05, K1 * 0.05 * IN / KIP])
    # a numeric buffer such as array('d') works like the C++ double*
    buf = array.array("d", [0.0] * 3)
    assert ctl.acquireFeedback(ids[4], buf) is True
    assert buf[0] == pytest.approx(0.025)

    ctl.stopTest()
    assert ctl.getState() is S.CsiCtlrHardwareReady
    ctl.stopHardware()
    assert ctl.getState() is S.CsiCtlrReady
    ctl.reset()
    assert ctl.getState() is S.CsiCtlrInitial
    assert ctl.getConfiguration().getControlPoints().count() == 0
    assert events.errors == []
    calls = json.loads(server.control("calls")[0])
    ramps = [c for c in calls if c[0] == "ramp"]
    assert len(ramps) == 10
    assert ramps[-1] == ["ramp", [{"Ch 1": pytest.approx(0.05 * IN)}, 0.01]]
    assert ["request_hsm", "off"] in calls
    ctl.close()


def test_wrong_channel_count_is_refused_client_side(server: Server) -> None:
    with server.controller() as ctl:
        ctl.loadConfiguration(MNEES)
        ctl.startHardware()
        ctl.startTest()
        ramp = CsiFactory.newRamp()
        ramp.setChannelCount(2)
        with pytest.raises(CsiException, match="ramp has 2 channels but the configuration has 1"):
            ctl.runRamp(ramp)
        assert ctl.getState() is S.CsiCtlrTestRunning
        # the check needs no station: with the server gone it still names the count
        server.control("quit")
        server.proc.wait(timeout=5)
        with pytest.raises(CsiException, match="ramp has 2 channels"):
            ctl.runRamp(ramp)


def test_ramp_before_start_test(server: Server) -> None:
    with server.controller() as ctl:
        ctl.loadConfiguration(MNEES)
        ramp = CsiFactory.newRamp()
        ramp.setChannelCount(1)
        with pytest.raises(CsiException) as info:
            ctl.runRamp(ramp)
        assert info.value.what() == "runRamp needs state TestRunning (state is Ready)"
        ctl.startHardware()
        with pytest.raises(CsiException, match="state is HardwareReady"):
            ctl.runRamp(ramp)


def test_unknown_channel_in_configuration(server: Server, tmp_path: Path) -> None:
    text = MNEES.read_text().replace("mts793ControlChannel='Ch 1'", "mts793ControlChannel='Ch 9'")
    bad = tmp_path / "bad.mtscs"
    bad.write_text(text)
    with server.controller() as ctl:
        with pytest.raises(CsiException, match="control channel 'Ch 9', which station"):
            ctl.loadConfiguration(bad)
        assert ctl.getState() is S.CsiCtlrInitial
        assert ctl.getConfiguration().getControlPoints().count() == 0


def test_station_objects(server: Server) -> None:
    with server.controller() as ctl:
        assert [s.getName() for s in ctl.getStations()] == ["Virtual Frame"]
        assert ctl.getStationName() == "Virtual Frame"
        ctl.setStationName("Virtual Frame")
        with pytest.raises(CsiException, match="unknown station"):
            ctl.setStationName("Frame 2")
        channels = ctl.getControlChannels()
        assert channels.count() == 2
        modes = channels[0].getModes()
        assert [(m.getName(), m.getFeedbackSignal()) for m in modes] == [
            ("Displacement", "Ch 1 Displacement"),
            ("Force", "Ch 1 Force"),
        ]
        signals = {s.getName(): s for s in ctl.getSignals()}
        assert signals["Ch 1 Force"].getDimension() == "Force"
        dims = {d.getName(): d for d in ctl.getDimensions()}
        assert dims["Length"].getDefaultUnit().getName() == "mm"
        assert "in" in [u.getName() for u in dims["Length"].getUnits()]


def test_two_dof_configuration_and_save(server: Server, tmp_path: Path) -> None:
    with server.controller() as ctl:
        ctl.loadConfiguration(TWO_DOF)
        ctl.saveConfiguration(tmp_path / "saved.mtscs")
        assert (tmp_path / "saved.mtscs").read_text().count("<DegreeOfFreedom ") == 2
        ctl.startHardware()
        ctl.startTest()
        ramp = CsiFactory.newRamp()
        ramp.setChannelCount(2)
        ramp.setWaitUntilCompletion(True)
        ramp.setRampTime(0.02)
        ramp[0], ramp[1] = 0.002, 800.0  # m, N
        vals = ctl.acquireFeedback(ctl.runRamp(ramp))
        assert isinstance(vals, list) and len(vals) == 4
        assert vals[0] == pytest.approx(0.002) and vals[3] == pytest.approx(800.0)
        with pytest.raises(CsiException, match="buffer holds 3 values"):
            ctl.acquireFeedback(-1, [0.0] * 3)


def test_ramp_without_waiting_and_events(server: Server) -> None:
    with server.controller() as ctl:
        events = Recorder()
        ctl.setEventHandler(events)
        ctl.loadConfiguration(MNEES)
        ctl.startHardware()
        ctl.startTest()
        ramp = CsiFactory.newRamp()
        ramp.setChannelCount(1)
        ramp.setRampTime(0.05)
        ramp[0] = 0.1
        rid = ctl.runRamp(ramp)
        assert events.ramps == []
        for _ in range(200):
            if ctl.processEvents(timeout=0.05) and events.ramps:
                break
        assert events.ramps and events.ramps[0][0] == rid
        assert events.ramps[0][1][0] == pytest.approx(0.1)
        assert ctl.rampStatus(rid) is True
        # feedback comes from the event, identical to the station's
        assert ctl.acquireFeedback(rid) == events.ramps[0][1]


def test_acquire_feedback_waits_for_a_running_ramp(server: Server) -> None:
    """Simulated time is paused while the ramp runs, so nothing races the wall clock."""
    with server.controller() as ctl:
        ctl.loadConfiguration(MNEES)
        ctl.startHardware()
        ctl.startTest()
        ramp = CsiFactory.newRamp()
        ramp.setChannelCount(1)
        ramp.setRampTime(0.1)
        ramp[0] = -0.2
        server.control("pause")
        rid = ctl.runRamp(ramp)
        assert ctl.rampStatus(rid) is False
        result: list[object] = []
        waiter = threading.Thread(target=lambda: result.append(ctl.acquireFeedback(rid)))
        waiter.start()
        deadline = time.monotonic() + 30.0
        while server.control("deferred") != ["1"]:  # the request reached the station
            assert time.monotonic() < deadline, "acquireFeedback never reached the station"
            time.sleep(0.01)
        assert waiter.is_alive() and not result  # its reply waits for the paused ramp
        server.control("resume")
        waiter.join(timeout=30.0)
        assert not waiter.is_alive()
        assert result[0][0] == pytest.approx(-0.2)  # type: ignore[index]


def test_profile(server: Server) -> None:
    with server.controller() as ctl:
        events = Recorder()
        ctl.setEventHandler(events)
        ctl.loadConfiguration(MNEES)
        ctl.startHardware()
        ctl.startTest()
        prof = Profile(channelCount=1, pointCount=0, deltaT=0.005)
        prof.setPoints([[0.01 * i] for i in range(1, 21)])
        prof.setWaitUntilCompletion(True)
        pid = ctl.runProfile(prof)
        assert events.profiles and events.profiles[0][0] == pid
        assert ctl.acquireFeedback(pid)[0] == pytest.approx(0.2)
        prof.setChannelCount(2)
        with pytest.raises(CsiException, match="profile has 2 channels"):
            ctl.runProfile(prof)


def test_interlock_during_test(server: Server) -> None:
    with server.controller() as ctl:
        events = Recorder()
        ctl.setEventHandler(events)
        ctl.loadConfiguration(MNEES)
        ctl.startHardware()
        ctl.startTest()
        server.control("trip E-stop")
        ctl.processEvents(timeout=2.0)
        assert events.errors == ["hydraulic power lost (E-stop)"]
        assert ctl.getState() is S.CsiCtlrReady
        with pytest.raises(CsiException, match="Cannot turn on hydraulic power"):
            ctl.startHardware()
        server.control("clear")
        ctl.startHardware()
        ctl.startTest()
        assert ctl.getState() is S.CsiCtlrTestRunning


def test_env_variable_selects_the_station(server: Server, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("VCONTROLLER_CSI", f"127.0.0.1:{server.port}")
    with CsiFactory.newController() as ctl:
        assert ctl.getStationName() == "Virtual Frame"
        assert ctl.serverInfo["protocol"] == "vcontroller-csi"


def test_garbage_closes_only_that_connection(server: Server) -> None:
    with socket.create_connection(("127.0.0.1", server.port), timeout=5) as raw:
        raw.sendall(b'{"id":1,"op":"getState"}\n')
        reply = json.loads(raw.makefile("rb").readline())
        assert reply == {"id": 1, "ok": True, "state": "Initial"}
        raw.sendall(b"this is not json\n")
        assert raw.recv(100) == b""  # closed by the server
    with server.controller() as ctl:  # the port still serves others
        assert ctl.getState() is S.CsiCtlrInitial
        ctl.loadConfiguration(MNEES)
        assert ctl.getState() is S.CsiCtlrReady


def test_lost_connection_resets_the_client(server: Server) -> None:
    ctl = server.controller(timeout=5.0)
    ctl.loadConfiguration(MNEES)
    server.control("quit")
    server.proc.wait(timeout=5)
    with pytest.raises(CsiException, match=r"closed the CSI connection|connection to"):
        ctl.startHardware()
    assert ctl.getState() is S.CsiCtlrInitial
    assert ctl.getConfiguration().getControlPoints().count() == 0


def test_raw_protocol_example_from_the_docs(server: Server) -> None:
    """The exchange shown in docs/csi-protocol.md, byte for byte on the request side."""
    cfg = {
        "name": "",
        "version": "1.0",
        "controlPoints": [
            {
                "name": "Control Point #1",
                "degreesOfFreedom": [
                    {
                        "name": "DOF #1",
                        "mts793ControlChannel": "Ch 1",
                        "mts793ControlMode": "Displacement",
                    }
                ],
                "feedbackSignals": [
                    {"name": "Ch 1 Displacement", "mts793Signal": "Ch 1 Displacement"},
                    {"name": "Ch 1 Force", "mts793Signal": "Ch 1 Force"},
                ],
            }
        ],
        "dimensionUnits": [
            {"dimension": "Length", "unit": "in"},
            {"dimension": "Force", "unit": "kip"},
        ],
    }
    lines = [
        protocol.encode_request(1, "hello", protocol="vcontroller-csi", version=1),
        protocol.encode_request(2, "loadConfiguration", configuration=cfg),
        protocol.encode_request(3, "startHardware"),
        protocol.encode_request(4, "startTest"),
        protocol.encode_request(5, "runRamp", rampTime=0.01, values=[0.1], wait=True),
        protocol.encode_request(6, "acquireFeedback", rampId=1),
        protocol.encode_request(7, "runRamp", rampTime=0.01, values=[0.1, 0.2]),
        protocol.encode_request(8, "reset"),
    ]
    with socket.create_connection(("127.0.0.1", server.port), timeout=5) as raw:
        raw.sendall(b"".join(lines))  # pipelined: replies still come in order
        reader = raw.makefile("rb")
        replies = [json.loads(reader.readline()) for _ in lines]
    assert [r["id"] for r in replies] == list(range(1, 9))
    assert [r["ok"] for r in replies] == [True] * 6 + [False, True]
    assert replies[4]["values"] == replies[5]["values"]
    assert replies[5]["values"][0] == pytest.approx(0.1)
    assert replies[5]["values"][1] == pytest.approx(K1 * 2.54 / KIP)
    assert replies[6]["error"] == (
        "ramp has 2 channels but the configuration has 1 degrees of freedom"
    )
    assert [r["state"] for r in replies] == [
        "Initial",
        "Ready",
        "HardwareReady",
        "TestRunning",
        "TestRunning",
        "TestRunning",
        "TestRunning",
        "Initial",
    ]


def test_a_request_over_the_line_limit_is_refused_client_side(server: Server) -> None:
    """Nothing is sent, and the connection and the controller's state survive."""
    with server.controller() as ctl:
        ctl.loadConfiguration(MNEES)
        with pytest.raises(CsiException, match=r"setStationName: the request would be 1800\d+ "
                           r"bytes, more than the CSI protocol's 1048576-byte line limit"):
            ctl.setStationName("é" * 300_000)  # 6 bytes each as a \u escape
        with pytest.raises(CsiException, match="station name must be a string, not int"):
            ctl.setStationName(5)  # type: ignore[arg-type]
        assert ctl.getState() == S.CsiCtlrReady  # same connection, configuration kept
        assert ctl.getConfiguration().degreesOfFreedom()
        assert server.control("deferred") == ["0"]
