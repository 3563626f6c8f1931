"""CsiService against the simulated station, in process: states, units, deferrals, errors."""

from __future__ import annotations

import json
import math
import re
import sys
from itertools import count
from pathlib import Path
from typing import Any

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from csi_sim_station import SimStation

from vcontroller.csi import protocol
from vcontroller.csi.config import Configuration, DimensionUnit, load
from vcontroller.ports.base import ProtocolError
from vcontroller.ports.csi import CsiService, CsiSession

EXAMPLES = Path(__file__).resolve().parents[2] / "examples" / "csi"
MNEES = load(EXAMPLES / "OpenFresco_mNEES.mtscs").toDict()
TWO_DOF = load(EXAMPLES / "TwoActuators_2DOF.mtscs").toDict()
IN = 25.4
KIP = 4.4482216152605


class Rig:
    """Drives a CsiService the way a port server does, with a simulated clock."""

    def __init__(self, station: SimStation | None = None, dt: float = 0.001) -> None:
        self.station = station or SimStation()
        self.service = CsiService(self.station)
        self.dt = dt
        self.ids = count(1)
        self.inbox: list[tuple[Any, dict[str, Any]]] = []

    def send(self, conn: Any, op: str, **params: Any) -> tuple[int, dict[str, Any] | None]:
        rid = next(self.ids)
        (req,) = CsiSession().feed(protocol.encode_request(rid, op, **params))
        out = self.service.handle(conn, req)
        return rid, (json.loads(out) if out is not None else None)

    def step(self, n: int = 1) -> None:
        for _ in range(n):
            self.station.tick(self.dt)
            for conn, data in self.service.poll():
                assert data.endswith(b"\n")
                self.inbox.append((conn, json.loads(data)))

    def take(self, conn: Any, rid: int) -> dict[str, Any] | None:
        for i, (c, msg) in enumerate(self.inbox):
            if c == conn and msg.get("id") == rid:
                del self.inbox[i]
                return msg
        return None

    def events(self, conn: Any) -> list[dict[str, Any]]:
        evs = [m for c, m in self.inbox if c == conn and "event" in m]
        self.inbox = [(c, m) for c, m in self.inbox if not (c == conn and "event" in m)]
        return evs

    def call(self, conn: Any, op: str, max_steps: int = 5000, **params: Any) -> dict[str, Any]:
        rid, reply = self.send(conn, op, **params)
        steps = 0
        while reply is None:
            assert steps < max_steps, f"no reply to {op}"
            self.step()
            steps += 1
            reply = self.take(conn, rid)
        assert reply["id"] == rid
        return reply

    def ok(self, conn: Any, op: str, **params: Any) -> dict[str, Any]:
        reply = self.call(conn, op, **params)
        assert reply["ok"], reply
        return reply

    def error(self, conn: Any, op: str, **params: Any) -> str:
        reply = self.call(conn, op, **params)
        assert not reply["ok"], reply
        return reply["error"]

    def running(self, conn: Any, cfg: dict[str, Any] = MNEES) -> None:
        self.ok(conn, "loadConfiguration", configuration=cfg)
        self.ok(conn, "startHardware")
        assert self.ok(conn, "startTest")["state"] == "TestRunning"


def _cfg(cfg: dict[str, Any], **changes: Any) -> dict[str, Any]:
    out = json.loads(json.dumps(cfg))
    for path, value in changes.items():
        *keys, last = path.split("__")
        node: Any = out
        for k in keys:
            node = node[int(k)] if k.isdigit() else node[k]
        node[int(last) if last.isdigit() else last] = value
    return out


# ------------------------------------------------------------------ the OpenFresco sequence


def test_openfresco_sequence_with_unit_conversion() -> None:
    rig = Rig()
    assert rig.ok("c", "getState")["state"] == "Initial"
    hello = rig.ok("c", "hello", protocol="vcontroller-csi", version=1)
    assert hello["station"] == "Virtual Frame" and hello["systemRate"] == 1024
    reply = rig.ok("c", "loadConfiguration", configuration=MNEES)
    assert (reply["state"], reply["degreesOfFreedom"], reply["feedbackSignals"]) == ("Ready", 1, 2)
    assert rig.ok("c", "startHardware")["state"] == "HardwareReady"
    assert rig.station.hsm_state() == "high"
    assert [c for c in rig.station.calls if c[0] == "request_hsm"] == [
        ("request_hsm", "low"),
        ("request_hsm", "high"),
    ]
    assert rig.ok("c", "startTest")["state"] == "TestRunning"
    assert rig.ok("c", "acquireFeedback", rampId=-1)["values"] == [0.0, 0.0]
    k = rig.station.k["Ch 1"]
    ids = []
    for i in range(10):
        target = 0.01 * (i + 1)  # inches
        reply = rig.ok("c", "runRamp", rampTime=0.01, values=[target], wait=True)
        assert reply["done"] is True
        ids.append(reply["rampId"])
        # the station got mm over 0.01 s
        assert rig.station.calls[-1] == ("ramp", ({"Ch 1": target * IN}, 0.01))
        disp, force = reply["values"]
        assert disp == pytest.approx(target, rel=1e-12)
        assert force == pytest.approx(k * target * IN / KIP, rel=1e-12)
        fb = rig.ok("c", "acquireFeedback", rampId=reply["rampId"])
        assert fb["values"] == reply["values"]
    assert ids == sorted(ids) and len(set(ids)) == 10
    # old ramps keep the feedback captured when they completed
    assert rig.ok("c", "acquireFeedback", rampId=ids[0])["values"][0] == pytest.approx(0.01)
    current = rig.ok("c", "acquireFeedback", rampId=-1)["values"]
    assert current[0] == pytest.approx(0.1)
    assert rig.ok("c", "stopTest")["state"] == "HardwareReady"
    assert rig.ok("c", "stopHardware")["state"] == "Ready"
    assert rig.station.hsm_state() == "off"
    assert rig.ok("c", "reset")["state"] == "Initial"
    assert "no configuration" in rig.error("c", "getConfiguration")


def test_two_dof_modes_units_and_order() -> None:
    rig = Rig()
    rig.running("c", TWO_DOF)
    # Ch 2 is in force control per the configuration; startTest switched it
    assert ("set_control_mode", ("Ch 2", "Force")) in rig.station.calls
    assert rig.station.mode == {"Ch 1": "Displacement", "Ch 2": "Force"}
    reply = rig.ok("c", "runRamp", rampTime=0.02, values=[0.003, 1500.0], wait=True)
    # targets: 0.003 m -> 3 mm; 1500 N -> 1.5 kN
    targets, t = rig.station.calls[-1][1]
    assert targets == pytest.approx({"Ch 1": 3.0, "Ch 2": 1.5}) and t == 0.02
    d1, f1, d2, f2 = reply["values"]
    k1, k2 = rig.station.k["Ch 1"], rig.station.k["Ch 2"]
    assert d1 == pytest.approx(0.003)
    assert f1 == pytest.approx(k1 * 3.0 * 1000.0)  # N
    assert f2 == pytest.approx(1500.0)
    assert d2 == pytest.approx(1.5 / k2 / 1000.0)  # m


def test_ramp_moves_linearly_and_reply_waits_for_completion() -> None:
    rig = Rig()
    rig.running("c")
    rid, reply = rig.send("c", "runRamp", rampTime=0.05, values=[1.0], wait=True)
    assert reply is None
    rig.step(25)
    assert rig.take("c", rid) is None
    assert rig.station.disp["Ch 1"] == pytest.approx(IN / 2, rel=0.05)
    rig.step(30)
    reply = rig.take("c", rid)
    assert reply is not None and reply["ok"] and reply["values"][0] == pytest.approx(1.0)


def test_replies_keep_request_order_on_a_connection() -> None:
    rig = Rig()
    rig.running("c")
    r1, first = rig.send("c", "runRamp", rampTime=0.02, values=[0.5], wait=True)
    r2, second = rig.send("c", "getState")
    r3, third = rig.send("c", "acquireFeedback", rampId=-1)
    assert first is second is third is None  # queued behind the waiting ramp
    # another connection is not held up
    assert rig.send("other", "getState")[1] is not None
    rig.step(40)
    got = [m["id"] for c, m in rig.inbox if c == "c"]
    assert got == [r1, r2, r3]
    replies = {m["id"]: m for c, m in rig.inbox if c == "c"}
    assert replies[r3]["values"][0] == pytest.approx(0.5)


def test_acquire_feedback_of_a_running_ramp_waits() -> None:
    rig = Rig()
    rig.running("c")
    reply = rig.ok("c", "runRamp", rampTime=0.03, values=[0.2])
    assert reply["done"] is False
    rid = reply["rampId"]
    assert rig.ok("c", "rampStatus", rampId=rid)["done"] is False
    fb = rig.ok("c", "acquireFeedback", rampId=rid)
    assert fb["values"][0] == pytest.approx(0.2)
    assert rig.ok("c", "rampStatus", rampId=rid)["done"] is True


def test_events_only_for_clients_that_asked() -> None:
    rig = Rig()
    rig.running("quiet")
    rig.ok("quiet", "runRamp", rampTime=0.01, values=[0.1])
    rig.step(30)
    assert rig.events("quiet") == []
    rig.ok("quiet", "stopTest")
    rig.ok("loud", "hello", events=True)
    rig.ok("loud", "loadConfiguration", configuration=MNEES)
    rig.ok("loud", "startHardware")
    rig.ok("loud", "startTest")
    rid = rig.ok("loud", "runRamp", rampTime=0.01, values=[0.1])["rampId"]
    rig.step(30)
    (ev,) = rig.events("loud")
    assert ev["event"] == "rampComplete" and ev["rampId"] == rid and ev["done"] is True
    assert ev["values"][0] == pytest.approx(0.1)
    # a waited ramp carries its values in the reply, not in an event
    rig.ok("loud", "runRamp", rampTime=0.01, values=[0.2], wait=True)
    rig.step(5)
    assert rig.events("loud") == []


def test_superseded_ramp() -> None:
    rig = Rig()
    rig.running("c")
    first = rig.ok("c", "runRamp", rampTime=1.0, values=[1.0])["rampId"]
    second = rig.ok("c", "runRamp", rampTime=0.01, values=[0.0], wait=True)["rampId"]
    msg = rig.error("c", "acquireFeedback", rampId=first)
    assert msg == f"ramp {first} was superseded by ramp {second}"
    assert rig.ok("c", "rampStatus", rampId=first)["failed"] == msg


def test_profile_runs_points_in_sequence() -> None:
    rig = Rig()
    rig.running("c")
    points = [[0.1], [0.3], [0.2]]
    reply = rig.ok("c", "runProfile", deltaT=0.01, points=points, wait=True)
    assert reply["profileId"] >= 1 and reply["done"] is True
    ramps = [c[1] for c in rig.station.calls if c[0] == "ramp"]
    assert ramps == [({"Ch 1": pytest.approx(p[0] * IN)}, 0.01) for p in points]
    assert reply["values"][0] == pytest.approx(0.2)
    assert rig.ok("c", "acquireFeedback", rampId=reply["profileId"])["values"] == reply["values"]
    assert "has 2 channels" in rig.error("c", "runProfile", deltaT=0.01, points=[[1.0, 2.0]])
    assert "deltaT must be positive" in rig.error("c", "runProfile", deltaT=0.0, points=[[1.0]])
    assert "no points" in rig.error("c", "runProfile", deltaT=0.01, points=[])


def test_feedback_units_with_offsets_voltage_and_invalid_signals() -> None:
    rig = Rig()
    cfg = _cfg(MNEES)
    cfg["controlPoints"][0]["feedbackSignals"] += [
        {"name": "oil", "mts793Signal": "Oil Temperature"},
        {"name": "out", "mts793Signal": "Ch 1 Output"},
        {"name": "gauge", "mts793Signal": "Broken Gauge"},
    ]
    rig.ok("c", "loadConfiguration", configuration=cfg)
    values = rig.ok("c", "acquireFeedback", rampId=-1)["values"]
    assert values[2] == pytest.approx(104.0)  # 40 °C in deg_F
    assert values[3] == 0.0
    assert values[4] is None  # NaN travels as null


def test_reset_time() -> None:
    rig = Rig()
    rig.ok("c", "loadConfiguration", configuration=MNEES)
    rig.step(100)
    assert rig.ok("c", "acquireFeedback", rampId=-1)["time"] == pytest.approx(0.1)
    rig.ok("c", "resetTime")
    rig.step(10)
    assert rig.ok("c", "acquireFeedback", rampId=-1)["time"] == pytest.approx(0.01)


# ------------------------------------------------------------------ state rules


def test_state_rules() -> None:
    rig = Rig()
    assert rig.error("c", "runRamp", rampTime=0.01, values=[0.1]) == (
        "runRamp needs state TestRunning (state is Initial)"
    )
    assert "needs state Ready" in rig.error("c", "startHardware")
    assert "acquireFeedback needs state" in rig.error("c", "acquireFeedback", rampId=-1)
    rig.ok("c", "loadConfiguration", configuration=MNEES)
    assert "startTest needs state HardwareReady (state is Ready)" in rig.error("c", "startTest")
    assert "runRamp needs state TestRunning (state is Ready)" in rig.error(
        "c", "runRamp", rampTime=0.01, values=[0.1]
    )
    assert "stopTest needs state TestRunning" in rig.error("c", "stopTest")
    assert "stopHardware needs" in rig.error("c", "stopHardware")
    rig.ok("c", "startHardware")
    assert "runRamp needs state TestRunning (state is HardwareReady)" in rig.error(
        "c", "runRamp", rampTime=0.01, values=[0.1]
    )
    rig.ok("c", "startTest")
    assert "loadConfiguration needs state Initial or Ready" in rig.error(
        "c", "loadConfiguration", configuration=MNEES
    )
    # stopHardware from TestRunning stops the test too
    assert rig.ok("c", "stopHardware")["state"] == "Ready"


def test_wrong_channel_count() -> None:
    rig = Rig()
    rig.running("c")
    msg = rig.error("c", "runRamp", rampTime=0.01, values=[0.1, 0.2])
    assert msg == "ramp has 2 channels but the configuration has 1 degrees of freedom"
    assert "has 0 channels" in rig.error("c", "runRamp", rampTime=0.01, values=[])
    assert "negative" in rig.error("c", "runRamp", rampTime=-0.01, values=[0.1])


def test_unknown_ramp_ids() -> None:
    rig = Rig()
    rig.running("c")
    assert rig.error("c", "acquireFeedback", rampId=99) == "unknown ramp id 99"
    assert rig.error("c", "rampStatus", rampId=0) == "unknown ramp id 0"


def test_one_test_at_a_time() -> None:
    rig = Rig()
    rig.running("a")
    rig.ok("b", "loadConfiguration", configuration=MNEES)
    rig.ok("b", "startHardware")  # HSM is already high: at once
    assert "another CSI client" in rig.error("b", "startTest")
    rig.service.drop("a")
    rig.ok("b", "startTest")


def test_station_name() -> None:
    rig = Rig()
    assert rig.ok("c", "getStations")["stations"] == ["Virtual Frame"]
    assert rig.ok("c", "getStationName")["name"] == "Virtual Frame"
    assert "unknown station 'Other'" in rig.error("c", "setStationName", name="Other")
    rig.ok("c", "setStationName", name="Virtual Frame")


def test_station_queries() -> None:
    rig = Rig()
    channels = rig.ok("c", "getControlChannels")["channels"]
    assert channels[0] == {
        "name": "Ch 1",
        "modes": [
            {"name": "Displacement", "feedbackSignal": "Ch 1 Displacement"},
            {"name": "Force", "feedbackSignal": "Ch 1 Force"},
        ],
        "activeMode": "Displacement",
    }
    signals = {s["name"]: s for s in rig.ok("c", "getSignals")["signals"]}
    assert signals["Ch 2 Force"] == {"name": "Ch 2 Force", "dimension": "Force", "unit": "kN"}
    dims = {d["name"]: d for d in rig.ok("c", "getDimensions")["dimensions"]}
    assert dims["Length"]["defaultUnit"] == "mm" and "in" in dims["Length"]["units"]


def test_hello_version_mismatch() -> None:
    rig = Rig()
    assert "version 2 is not supported" in rig.error("c", "hello", version=2)
    assert "not 'other'" in rig.error("c", "hello", protocol="other")


# ------------------------------------------------------------------ configuration errors


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        (
            {"controlPoints__0__degreesOfFreedom__0__mts793ControlChannel": "Ch 9"},
            "DOF 'Actuator DOF #1' names control channel 'Ch 9', which station 'Virtual Frame' "
            "does not have (channels: Ch 1, Ch 2)",
        ),
        (
            {"controlPoints__0__degreesOfFreedom__0__mts793ControlMode": "Strain"},
            "asks for control mode 'Strain', which channel 'Ch 1' does not have "
            "(modes: Displacement, Force)",
        ),
        (
            {"controlPoints__0__feedbackSignals__1__mts793Signal": "Ch 1 Forse"},
            "feedback signal 'Ch 1 Force' names 793 signal 'Ch 1 Forse', which station",
        ),
        ({"controlPoints": []}, "has no control points"),
        ({"controlPoints__0__feedbackSignals": []}, "has no feedback signals"),
        ({"controlPoints__0__degreesOfFreedom": []}, "has no degrees of freedom"),
        (
            {"dimensionUnits": [{"dimension": "Force", "unit": "kip"}]},
            "no unit for dimension 'Length'",
        ),
        (
            {"dimensionUnits__0": {"dimension": "Length", "unit": "kip"}},
            "DimensionUnit 'Length': unit 'kip' is a Force unit",
        ),
        ({"name": 3}, "configuration.name must be a string"),
    ],
)
def test_configuration_errors(changes: dict[str, Any], message: str) -> None:
    rig = Rig()
    cfg = _cfg(MNEES, **changes)
    if "dimensionUnits__0" in changes:
        cfg["dimensionUnits"] = [changes["dimensionUnits__0"]] + [
            d for d in MNEES["dimensionUnits"] if d["dimension"] != "Length"
        ]
    reply = rig.call("c", "loadConfiguration", configuration=cfg)
    assert not reply["ok"]
    assert message in reply["error"]
    assert reply["state"] == "Initial"


def test_failed_reload_keeps_the_previous_configuration() -> None:
    rig = Rig()
    rig.ok("c", "loadConfiguration", configuration=MNEES)
    bad = _cfg(MNEES, controlPoints__0__degreesOfFreedom__0__mts793ControlChannel="Ch 9")
    rig.error("c", "loadConfiguration", configuration=bad)
    assert rig.ok("c", "getConfiguration")["configuration"] == MNEES
    assert rig.ok("c", "getState")["state"] == "Ready"


def test_two_dofs_on_one_channel() -> None:
    rig = Rig()
    cfg = _cfg(TWO_DOF, controlPoints__1__degreesOfFreedom__0__mts793ControlChannel="Ch 1")
    assert "both drive control channel 'Ch 1'" in rig.error(
        "c", "loadConfiguration", configuration=cfg
    )


def test_unknown_dimension_names_are_ignored_but_bad_units_are_not() -> None:
    rig = Rig()
    cfg = Configuration.fromDict(MNEES)
    cfg.dimensionUnits.add(DimensionUnit("WarpFactor", "furlongs"))
    rig.ok("c", "loadConfiguration", configuration=cfg.toDict())
    # a dimension the station knows, with a unit that is not one of it, is refused
    bad = Configuration.fromDict(MNEES)
    bad.dimensionUnits.find("Length").unit = "furlongs"
    msg = rig.error("c", "loadConfiguration", configuration=bad.toDict())
    assert msg.startswith("configuration: DimensionUnit 'Length': ")
    assert "furlongs" in msg
    bad = Configuration.fromDict(MNEES)
    bad.dimensionUnits.find("Force").unit = "in"  # a Length unit
    msg = rig.error("c", "loadConfiguration", configuration=bad.toDict())
    assert msg.startswith("configuration: DimensionUnit 'Force': ")
    assert "'in' is a Length unit, not a Force unit" in msg
    assert rig.ok("c", "getConfiguration")["configuration"] == cfg.toDict()  # kept the good one


# ------------------------------------------------------------------ hydraulics


def test_start_hardware_refused_when_interlocked() -> None:
    rig = Rig()
    rig.station.trip("E-stop")
    rig.ok("c", "loadConfiguration", configuration=MNEES)
    msg = rig.error("c", "startHardware")
    assert msg == "Cannot turn on hydraulic power: interlock set (E-stop)"
    assert rig.ok("c", "getState")["state"] == "Ready"
    rig.station.clear()
    rig.ok("c", "startHardware")


def test_start_hardware_waits_for_high_pressure() -> None:
    rig = Rig(SimStation(hsm_delay=0.1))
    rig.ok("c", "loadConfiguration", configuration=MNEES)
    rid, reply = rig.send("c", "startHardware")
    assert reply is None
    rig.step(150)
    assert rig.take("c", rid) is None and rig.station.hsm_state() == "low"
    rig.step(60)
    reply = rig.take("c", rid)
    assert reply is not None and reply["ok"] and reply["state"] == "HardwareReady"


def test_start_hardware_times_out() -> None:
    rig = Rig(SimStation(hsm_delay=100.0))
    rig.service.hsm_timeout = 0.05
    rig.ok("c", "loadConfiguration", configuration=MNEES)
    assert "HSM did not reach high within 0.05 s (it is off)" in rig.error("c", "startHardware")


def test_interlock_during_a_ramp() -> None:
    rig = Rig()
    rig.ok("c", "hello", events=True)
    rig.running("c")
    rid, reply = rig.send("c", "runRamp", rampTime=0.1, values=[1.0], wait=True)
    assert reply is None
    rig.step(20)
    rig.station.trip("Ch 1 Displacement upper limit")
    rig.step(1)
    reply = rig.take("c", rid)
    assert reply is not None and not reply["ok"]
    assert reply["error"] == (
        "ramp 1 did not complete: hydraulic power lost (Ch 1 Displacement upper limit)"
    )
    assert reply["state"] == "Ready"
    (ev,) = rig.events("c")
    assert ev == {
        "event": "error",
        "message": "hydraulic power lost (Ch 1 Displacement upper limit)",
        "state": "Ready",
    }
    assert "did not complete" in rig.error("c", "acquireFeedback", rampId=1)


def test_drop_forgets_the_connection_but_not_the_ramp() -> None:
    rig = Rig()
    rig.running("c")
    _, reply = rig.send("c", "runRamp", rampTime=0.02, values=[0.5], wait=True)
    assert reply is None
    rig.service.drop("c")
    rig.step(40)
    assert rig.inbox == []
    assert rig.station.disp["Ch 1"] == pytest.approx(0.5 * IN)  # the ramp ran to its target
    assert rig.station.hsm_state() == "high"
    assert rig.service.state_of("c") == "Initial"


def test_station_error_on_ramp_becomes_an_error_reply() -> None:
    rig = Rig()
    rig.running("c")
    rig.station.request_hsm("off")  # behind the CSI's back
    _, reply = rig.send("c", "runRamp", rampTime=0.01, values=[0.1])
    assert reply is not None and not reply["ok"]
    assert reply["error"] == "cannot ramp: hydraulics are not at high pressure"
    assert rig.service.state_of("c") == "TestRunning"  # until the next poll notices
    rig.step()
    assert rig.service.state_of("c") == "Ready"
    assert "unknown ramp id" in rig.error("c", "rampStatus", rampId=1)  # nothing was started


def test_station_bug_is_an_internal_error_reply() -> None:
    class Broken(SimStation):
        def read(self, names: Any) -> list[float]:
            raise KeyError("oops")

    rig = Rig(Broken())
    rig.ok("c", "loadConfiguration", configuration=MNEES)
    assert rig.error("c", "acquireFeedback", rampId=-1) == "internal error: KeyError: 'oops'"


def test_feedback_values_are_finite_or_null() -> None:
    """The feedback captured at a ramp's completion: an invalid signal's NaN is null."""
    rig = Rig()
    cfg = _cfg(MNEES)
    cfg["controlPoints"][0]["feedbackSignals"].append(
        {"name": "gauge", "mts793Signal": "Broken Gauge"}  # reads NaN
    )
    rig.running("c", cfg)
    values = rig.ok("c", "runRamp", rampTime=0.0, values=[1e-300], wait=True)["values"]
    assert all(v is None or math.isfinite(v) for v in values)
    assert len(values) == 3 and values[2] is None
    assert values[0] == 1e-300 and math.isfinite(values[1])  # the tiny target, in inches


def test_crlf_line_ends_on_request() -> None:
    rig = Rig()
    (req,) = CsiSession().feed(protocol.encode_request(1, "hello", crlf=True))
    out = rig.service.handle("lv", req)
    assert out is not None and out.endswith(b"}\r\n") and json.loads(out)["crlf"] is True
    rig.ok("lv", "loadConfiguration", configuration=MNEES)
    rig.ok("lv", "startHardware")
    rig.ok("lv", "startTest")
    (req,) = CsiSession().feed(
        protocol.encode_request(9, "runRamp", rampTime=0.01, values=[0.1], wait=True)
    )
    assert rig.service.handle("lv", req) is None
    for _ in range(30):
        rig.station.tick(0.001)
        for conn, data in rig.service.poll():
            assert conn == "lv" and data.endswith(b"}\r\n")
            assert json.loads(data)["id"] == 9
            return
    raise AssertionError("no deferred reply")


def test_queue_limit_is_a_protocol_error() -> None:
    rig = Rig()
    rig.running("c")
    rig.send("c", "runRamp", rampTime=10.0, values=[0.1], wait=True)
    (req,) = CsiSession().feed(protocol.encode_request(2, "getState"))
    for _ in range(1000):
        assert rig.service.handle("c", req) is None
    with pytest.raises(ProtocolError, match="queued behind a deferred reply"):
        rig.service.handle("c", req)


def _replay(requests: list[bytes], expect_events: list[int]) -> list[str]:
    """Run request lines as a client would; ``expect_events[i]`` events are awaited after i."""
    station = SimStation()
    service = CsiService(station)
    session = CsiSession()
    transcript: list[str] = []
    pending: list[bytes] = []

    def pump_until(pred: Any) -> None:
        for _ in range(10_000):
            if pred():
                return
            station.tick(0.001)
            pending.extend(data for _, data in service.poll())
            while pending:
                transcript.append("<- " + pending.pop(0).decode().rstrip("\r\n"))
        raise AssertionError("station never answered")

    for line, n_events in zip(requests, expect_events, strict=True):
        transcript.append("-> " + line.decode().rstrip("\n"))
        (req,) = session.feed(line)
        out = service.handle("doc", req)
        if out is not None:
            transcript.append("<- " + out.decode().rstrip("\r\n"))
        pump_until(lambda req=req: any(f'"id":{req.id},' in t for t in transcript if t[:2] == "<-"))
        before = sum(1 for t in transcript if t.startswith('<- {"event"'))
        pump_until(
            lambda before=before, n=n_events: (
                sum(1 for t in transcript if t.startswith('<- {"event"')) >= before + n
            )
        )
    return transcript


def test_the_session_in_the_protocol_document_is_what_the_service_does() -> None:
    doc = (Path(__file__).resolve().parents[2] / "docs" / "csi-protocol.md").read_text()
    section = doc.split("## 7. A complete session", 1)[1].split("```", 2)[1]
    lines = [ln for ln in section.splitlines() if ln.startswith(("->", "<-"))]
    requests = [ln[3:].encode() + b"\n" for ln in lines if ln.startswith("->")]
    # events follow the request after which they arrived
    events: list[int] = []
    for ln in lines:
        if ln.startswith("->"):
            events.append(0)
        elif ln.startswith('<- {"event"'):
            events[-1] += 1
    assert len(requests) >= 15

    def norm(ls: list[str]) -> list[str]:  # the document need not follow version bumps
        return [re.sub(r'"server":"vcontroller [^"]*"', '"server":"vcontroller"', ln) for ln in ls]

    assert norm(_replay(requests, events)) == norm(lines)
