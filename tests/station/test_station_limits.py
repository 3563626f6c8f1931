"""Limit detectors and the 793 action table (flextest-793.md §2.6), checked on the tick of the
crossing.

The station: a P loop through the pressure-gated ideal valve ramps its command 0 -> 1 mm over
1 s; a limit on the position at 0.5 mm.  The crossing tick is found from the position itself
(the first tick whose position is beyond the limit); the detector runs after the plant in the
same tick, so its action must show in that very tick:

=================  ===========  ============  ==============  ==========
action             actuator     command       station power   test state
=================  ===========  ============  ==============  ==========
indicate           unaffected   unaffected    unchanged       run
program hold       holds        holds         unchanged       hold
program stop       holds        holds         unchanged       stop
station power off  holds        holds         off             stop
interlock          holds        holds         off (latched)   stop
=================  ===========  ============  ==============  ==========
"""

from __future__ import annotations

import numpy as np
import pytest
from station_helpers import STATIONS, header, make_runtime, runtime_from_text, trace, valve_loop

from vcontroller.station.control import StationError

LIMIT = 0.5
NAMES = ["Pos", "Ch Command", "HSM Pressure", "HSM On", "HSM High", "Interlock", "Hold"]


def station(tmp_path, scripts, action: str, side: str = "upper"):
    sign = 1.0 if side == "upper" else -1.0
    cmd = f'  type = "ramp"\n  target = {sign}\n  time = 1.0\n'
    text = header(1000, startup="high") + valve_loop(
        scripts, P=20.0, kv=10.0, pressure="HSM Pressure", command=cmd) + f"""
[[limits]]
signal = "Pos"
{side} = {sign * LIMIT}
action = "{action}"
"""
    rt = runtime_from_text(tmp_path, text)
    rt.start()
    return rt, sign


def run_to_crossing(rt, sign: float, max_ticks: int = 1500):
    """Step until the position is beyond the limit; the states after the tick before and after
    the crossing tick, and the crossing tick."""
    before = None
    for k in range(max_ticks):
        program_before = rt.program_state()
        rt.run(1)
        row = dict(zip(NAMES, rt.read(NAMES), strict=True))
        row["program"] = rt.program_state()
        row["hsm"] = rt.hsm_state()
        if sign * row["Pos"] > LIMIT:
            assert program_before == "run" and before is not None
            return k, before, row
        before = row
    raise AssertionError("the limit was never crossed")


@pytest.mark.parametrize("side", ["upper", "lower"])
def test_indicate_changes_nothing(tmp_path, scripts, side):
    rt, sign = station(tmp_path, scripts, "indicate", side)
    k, before, at = run_to_crossing(rt, sign)
    assert before["program"] == "run"
    assert at["program"] == "run" and at["hsm"] == "high" and at["Interlock"] == 0.0
    assert rt.limits()[0].tripped
    assert any("indicate" in m and f"tick {k}" in m for m in rt.log)
    after = trace(rt, 5, ["Ch Command", "Pos"])
    # the command keeps ramping at 1 mm/s, the actuator keeps following
    np.testing.assert_allclose(np.diff(np.r_[at["Ch Command"], after[:, 0]]), sign * 1e-3,
                               rtol=1e-9)
    assert sign * after[-1, 1] > sign * at["Pos"]


@pytest.mark.parametrize("side", ["upper", "lower"])
@pytest.mark.parametrize(("action", "state"), [("program hold", "hold"),
                                               ("program stop", "stop")])
def test_program_hold_and_stop_hold_the_command_power_stays(tmp_path, scripts, action,
                                                            state, side):
    rt, sign = station(tmp_path, scripts, action, side)
    k, before, at = run_to_crossing(rt, sign)
    assert before["program"] == "run"
    assert at["program"] == state  # in the crossing tick
    assert any(f"-> {action} at tick {k} " in m for m in rt.log)
    assert at["Hold"] == (1.0 if state == "hold" else 0.0)
    assert at["hsm"] == "high" and at["HSM Pressure"] == 1.0 and at["Interlock"] == 0.0
    after = trace(rt, 200, ["Ch Command", "HSM On", "HSM High"])
    assert np.all(after[:, 0] == at["Ch Command"])  # holds where tripped
    assert np.all(after[:, 1:] == 1.0)  # power stays
    assert rt.interlocks() == []
    rt.request_hsm("high")  # nothing to refuse
    # the actuator holds the command: the P loop settles on it (with power on)
    assert abs(rt.value("Pos") - at["Ch Command"]) < 1e-6
    rt.set_program_state("run")  # resumes from where it held
    rt.run(1)
    assert rt.value("Ch Command") == pytest.approx(at["Ch Command"] + sign * 1e-3, abs=1e-12)


@pytest.mark.parametrize("side", ["upper", "lower"])
def test_station_power_off_turns_hsm_off_and_holds(tmp_path, scripts, side):
    rt, sign = station(tmp_path, scripts, "station power off", side)
    k, before, at = run_to_crossing(rt, sign)
    assert before["hsm"] == "high" and before["HSM Pressure"] == 1.0
    assert at["hsm"] == "off" and at["program"] == "stop"
    assert any(f"-> station power off at tick {k} " in m for m in rt.log)
    assert at["HSM Pressure"] == 0.0 and at["HSM On"] == 0.0 and at["HSM High"] == 0.0
    assert at["Interlock"] == 0.0 and rt.interlocks() == []
    after = trace(rt, 100, ["Ch Command", "Pos", "HSM Pressure"])
    assert np.all(after[:, 0] == at["Ch Command"])  # the command holds where tripped
    assert np.all(after[:, 1] == at["Pos"])  # no pressure: the actuator holds
    assert np.all(after[:, 2] == 0.0)
    # not latched: power may be applied again without a reset
    rt.request_hsm("high")
    rt.run(1)
    assert rt.hsm_state() == "high"


@pytest.mark.parametrize("side", ["upper", "lower"])
def test_interlock_turns_power_off_and_latches_until_reset(tmp_path, scripts, side):
    rt, sign = station(tmp_path, scripts, "interlock", side)
    k, before, at = run_to_crossing(rt, sign)
    assert before["Interlock"] == 0.0 and before["hsm"] == "high"
    assert at["Interlock"] == 1.0 and at["hsm"] == "off" and at["program"] == "stop"
    assert any(f"-> interlock at tick {k} " in m for m in rt.log)
    assert at["HSM Pressure"] == 0.0
    assert rt.interlocks() and "limits[0]" in rt.interlocks()[0]
    after = trace(rt, 100, ["Ch Command", "Pos", "Interlock"])
    assert np.all(after[:, 0] == at["Ch Command"]) and np.all(after[:, 1] == at["Pos"])
    assert np.all(after[:, 2] == 1.0)  # latched
    for state in ("low", "high"):
        with pytest.raises(StationError, match="interlock"):
            rt.request_hsm(state)
    with pytest.raises(StationError):
        rt.set_program_state("run")
    # reset while the position is still beyond the limit: the interlock stays
    remaining = rt.reset_interlocks()
    assert remaining and rt.interlocks()
    with pytest.raises(StationError):
        rt.request_hsm("low")
    # the cause gone (the operator moves the limit out), reset clears it; power comes back
    rt.set_limit("Pos", side, sign * 2.0)
    assert rt.reset_interlocks() == []
    assert rt.interlocks() == [] and rt.value("Interlock") == 0.0
    rt.request_hsm("high")
    rt.run(1)
    assert rt.hsm_state() == "high"
    rt.set_program_state("run")
    rt.run(10)
    assert sign * rt.value("Ch Command") > sign * at["Ch Command"]


def test_a_disabled_limit_does_nothing_and_limits_can_be_changed(tmp_path, scripts):
    rt, _ = station(tmp_path, scripts, "interlock")
    rt.set_limit("Pos", "upper", LIMIT, enabled=False)
    rt.run(1500)
    assert rt.interlocks() == [] and rt.hsm_state() == "high"
    info = rt.limits()[0]
    assert (info.kind, info.value, info.enabled, info.tripped) == ("upper", LIMIT, False, False)
    with pytest.raises(StationError):
        rt.set_limit("Pos", "lower", 0.0)  # there is no lower detector


def test_the_uniaxial_error_detector_holds_the_program():
    """stations/uniaxial.toml: a ramp faster than the actuator can follow trips the 5 mm error
    detector (program hold) on the tick the error first exceeds 5 mm; power stays on."""
    rt = make_runtime(STATIONS / "uniaxial.toml", ['channels[0].command={type="none"}'])
    rt.start()
    rt.run(3 * 1024)  # hydraulics up, at rest
    assert rt.hsm_state() == "high" and rt.program_state() == "run"
    rt.ramp({"Ch 1": 100.0}, 0.2)  # 500 mm/s: it lags ~ 500/K_v mm behind, more than 5 mm
    err = []
    for _ in range(1024):
        rt.run(1)
        err.append((rt.value("Ch 1 Error"), rt.program_state()))
        if err[-1][1] != "run":
            break
    assert err[-1][1] == "hold"
    assert abs(err[-1][0]) > 5.0
    assert all(abs(e) <= 5.0 for e, _ in err[:-1])
    assert rt.hsm_state() == "high"
    cmd = rt.value("Ch 1 Command")
    rt.run(100)
    assert rt.value("Ch 1 Command") == cmd
