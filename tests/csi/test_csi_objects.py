"""The client object model without a station: factory, ramps, profiles, checks, addresses."""

from __future__ import annotations

import socket
from pathlib import Path

import pytest

from vcontroller import csi
from vcontroller.csi import (
    Configuration,
    CsiController,
    CsiControllerState,
    CsiException,
    CsiFactory,
    CsiIndexError,
    CsiProfileDataType,
    Profile,
    Ramp,
)

EXAMPLES = Path(__file__).resolve().parents[2] / "examples" / "csi"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_factory_makes_every_object() -> None:
    assert isinstance(CsiFactory.newController(port=1), CsiController)
    assert isinstance(CsiFactory.newRamp(), Ramp)
    assert isinstance(CsiFactory.newProfile(), Profile)
    assert isinstance(CsiFactory.newConfiguration(), Configuration)
    assert isinstance(CsiFactory.newControlPoint(), csi.ControlPoint)
    assert isinstance(CsiFactory.newDegreeOfFreedom(), csi.DegreeOfFreedom)
    assert isinstance(CsiFactory.newFeedbackSignal(), csi.FeedbackSignal)
    assert isinstance(CsiFactory.newDimensionUnit(), csi.DimensionUnit)


def test_state_enum_matches_cpp_names() -> None:
    assert [s.name for s in CsiControllerState] == [
        "CsiCtlrInitial",
        "CsiCtlrReady",
        "CsiCtlrHardwareReady",
        "CsiCtlrTestRunning",
    ]
    assert csi.CsiCtlrTestRunning is CsiControllerState.CsiCtlrTestRunning
    assert CsiControllerState.fromWire("HardwareReady") is csi.CsiCtlrHardwareReady
    with pytest.raises(CsiException, match="unknown CSI state 'Running'"):
        CsiControllerState.fromWire("Running")
    assert csi.CsiProfileData_CSVwithTime is CsiProfileDataType.CsiProfileData_CSVwithTime


def test_exception_what() -> None:
    exc = CsiException("boom")
    assert exc.what() == "boom" and str(exc) == "boom"
    assert issubclass(CsiIndexError, IndexError)


def test_ramp() -> None:
    ramp = CsiFactory.newRamp()
    assert ramp.getChannelCount() == 0 and not ramp.getWaitUntilCompletion()
    ramp.setChannelCount(3)
    ramp[0], ramp[2] = 1.5, -2
    assert ramp.values() == [1.5, 0.0, -2.0]
    ramp.setChannelCount(2)
    assert ramp.values() == [1.5, 0.0]
    ramp.setChannelCount(4)
    assert ramp.values() == [1.5, 0.0, 0.0, 0.0] and len(ramp) == 4
    ramp.setRampTime(0.01)
    ramp.setWaitUntilCompletion(True)
    assert ramp.getRampTime() == 0.01 and ramp.getWaitUntilCompletion()
    with pytest.raises(CsiIndexError, match="channel 4 out of range"):
        ramp[4] = 1.0
    with pytest.raises(IndexError):
        ramp[-1]
    with pytest.raises(CsiException, match="finite"):
        ramp[0] = float("nan")
    with pytest.raises(CsiException, match="negative"):
        ramp.setRampTime(-1.0)
    with pytest.raises(CsiException, match="non-negative int"):
        ramp.setChannelCount(-1)
    with pytest.raises(CsiException, match="must be a number"):
        ramp[0] = "1"  # type: ignore[assignment]
    ramp.setValues([1, 2])
    assert ramp.getChannelCount() == 2


def test_profile_points_and_resizing() -> None:
    prof = CsiFactory.newProfile()
    prof.setChannelCount(2)
    prof.setPointCount(3)
    prof.setPoint(1, 2, 5.0)
    prof[0, 1] = -1.0
    assert prof.point(1, 2) == 5.0 and prof[0, 1] == -1.0
    assert prof.points() == [[0.0, 0.0], [-1.0, 0.0], [0.0, 5.0]]
    prof.setChannelCount(1)
    assert prof.points() == [[0.0], [-1.0], [0.0]]
    with pytest.raises(CsiIndexError, match="channel 1 out of range"):
        prof.point(1, 0)
    with pytest.raises(CsiIndexError, match="point 3 out of range"):
        prof.point(0, 3)
    with pytest.raises(CsiException, match="positive"):
        prof.setDeltaT(0.0)
    prof.setWaitUntilCompletion(True)
    assert prof.WaitUntilCompletion and prof.getWaitUntilCompletion()
    prof.clear()
    assert prof.getPointCount() == 0 and prof.getChannelCount() == 1
    with pytest.raises(CsiException, match="different lengths"):
        prof.setPoints([[1.0], [1.0, 2.0]])


@pytest.mark.parametrize("kind", list(CsiProfileDataType))
def test_profile_csv_round_trip(kind: CsiProfileDataType, tmp_path: Path) -> None:
    prof = Profile(channelCount=2, pointCount=0, deltaT=0.02)
    prof.setPoints([[0.1, 1 / 3], [-2.5e-9, 7.0], [1e300, -0.0]])
    path = tmp_path / "p.csv"
    prof.save(kind, path)
    back = Profile(deltaT=0.5)
    back.load(kind, path)
    assert back.points() == prof.points()
    expected_dt = 0.02 if kind is CsiProfileDataType.CsiProfileData_CSVwithTime else 0.5
    assert back.getDeltaT() == pytest.approx(expected_dt)


def test_profile_csv_errors(tmp_path: Path) -> None:
    path = tmp_path / "p.csv"
    path.write_text("0.01,1\n0.02,2\n0.05,3\n")
    with pytest.raises(CsiException, match="not evenly spaced"):
        Profile().load(CsiProfileDataType.CsiProfileData_CSVwithTime, path)
    path.write_text("1,2\n3,x\n")
    with pytest.raises(CsiException, match=r"p\.csv:2: not a row of numbers"):
        Profile().load(CsiProfileDataType.CsiProfileData_CSV, path)
    path.write_text("1,2\n3\n")
    with pytest.raises(CsiException, match="1 channels, earlier rows have 2"):
        Profile().load(CsiProfileDataType.CsiProfileData_CSV, path)
    with pytest.raises(CsiException, match="cannot read profile"):
        Profile().load(CsiProfileDataType.CsiProfileData_CSV, tmp_path / "missing.csv")


def test_address_from_args_env_and_defaults(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("VCONTROLLER_CSI", raising=False)
    ctl = CsiController()
    assert (ctl.host, ctl.port) == ("127.0.0.1", 7930)
    monkeypatch.setenv("VCONTROLLER_CSI", "rig-pc.lab:6001")
    ctl = CsiFactory.newController()
    assert (ctl.host, ctl.port) == ("rig-pc.lab", 6001)
    ctl = CsiFactory.newController(host="10.0.0.2", port=5000)
    assert (ctl.host, ctl.port) == ("10.0.0.2", 5000)
    monkeypatch.setenv("VCONTROLLER_CSI", "[::1]:7000")
    assert CsiController().host == "::1"
    monkeypatch.setenv("VCONTROLLER_CSI", "nonsense")
    with pytest.raises(CsiException, match="VCONTROLLER_CSI='nonsense' is not host:port"):
        CsiController()
    monkeypatch.delenv("VCONTROLLER_CSI")
    with pytest.raises(CsiException, match=r"1\.\.65535"):
        CsiController(port=70000)


def test_no_station_gives_a_clear_error() -> None:
    port = _free_port()
    ctl = CsiController(port=port, timeout=2.0)
    assert ctl.getState() is CsiControllerState.CsiCtlrInitial
    ctl.reset()  # fine without a connection, as OpenFresco's destructor expects
    with pytest.raises(CsiException, match=f"cannot connect to the CSI port at 127.0.0.1:{port}"):
        ctl.loadConfiguration(EXAMPLES / "OpenFresco_mNEES.mtscs")
    assert ctl.getConfiguration().getControlPoints().count() == 0


def test_configuration_checks_run_before_contacting_the_station() -> None:
    ctl = CsiController(port=_free_port(), timeout=2.0)
    cfg = Configuration()
    cp = cfg.controlPoints.add(csi.ControlPoint("CP"))
    cp.degreesOfFreedom.add(csi.DegreeOfFreedom("D", "Ch 1", "Displacement"))
    with pytest.raises(CsiException, match="control point 'CP' has no feedback signals"):
        ctl.loadConfiguration(cfg)
    with pytest.raises(CsiException, match="cannot read configuration file"):
        ctl.loadConfiguration("/no/such/file.mtscs")


def test_ramp_needs_a_configuration() -> None:
    ctl = CsiController(port=_free_port())
    ramp = Ramp(channelCount=1)
    with pytest.raises(CsiException, match="no configuration is loaded"):
        ctl.runRamp(ramp)
    with pytest.raises(CsiException, match="needs a Ramp"):
        ctl.runRamp([1.0])  # type: ignore[arg-type]
    with pytest.raises(CsiException, match="needs a Profile"):
        ctl.runProfile(ramp)  # type: ignore[arg-type]


def test_event_handler_slot() -> None:
    ctl = CsiController(port=_free_port())
    assert ctl.getEventHandler() is None
    handler = csi.CsiCtlrEvents()
    ctl.setEventHandler(handler)
    assert ctl.getEventHandler() is handler
    assert ctl.processEvents() == 0  # nothing connected, nothing to deliver
