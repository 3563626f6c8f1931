"""NaN in a script -> INVALID outputs -> INVALID active feedback -> interlock (M793 pp.313, 357).

The station: a P loop through the pressure-gated ideal valve ("True Pos"); the control
feedback "Pos" comes from a conditioner script that passes "True Pos" through while its gate
(the channel's own command) is >= 0 and takes sqrt of the gate (NaN: a run-time fault) while it
is negative.  So the operator causes and removes the fault with the setpoint.
"""

from __future__ import annotations

import math

import pytest
from station_helpers import INVALID_FEEDBACK_793, header, runtime_from_text, trace

from vcontroller.station.control import StationError


def station(tmp_path, scripts, sets=None):
    text = header(1000, startup="high") + f"""
[[signals]]
name = "Gate"
value = 1.0

[[channels]]
name = "Ch"
  [[channels.modes]]
  name = "Displacement"
  feedback = "Pos"
  P = 20.0

[[calculated]]
name = "Valve"
script = "{scripts['valve']}"
params = {{ kv = 10.0 }}
bind = {{ "Valve" = "Ch Output", "Position" = "True Pos", "Pressure" = "HSM Pressure" }}

[[calculated]]
name = "Conditioner"
script = "{scripts['gate']}"
bind = {{ "In" = "True Pos", "Gate" = "%s", "Out" = "Pos" }}
"""
    return text


def test_nan_interlocks_in_the_same_tick_and_reset_re_trips_until_the_cause_is_gone(
        tmp_path, scripts):
    rt = runtime_from_text(tmp_path, station(tmp_path, scripts) % "Ch Command")
    rt.start()
    rt.set_setpoint("Ch", 0.2)
    rt.run(200)
    assert rt.hsm_state() == "high" and rt.signal_status("Pos") == "ok"
    assert rt.value("Pos") == pytest.approx(0.2, abs=1e-6)

    rt.set_setpoint("Ch", -0.1)  # the conditioner's next run takes sqrt(-0.1)
    tick = rt.tick
    rt.run(1)
    # the script's output is INVALID (NaN) ...
    assert math.isnan(rt.value("Pos")) and rt.signal_status("Pos") == "invalid"
    assert rt.faults and rt.faults[-1].unit == "Conditioner" and rt.faults[-1].tick == tick
    assert "gate.calc:" in rt.faults[-1].message  # FILE:LINE:COL of the fault
    # ... it is the active feedback, so the station interlocked in that tick
    assert rt.value("Interlock") == 1.0 and rt.hsm_state() == "off"
    assert rt.value("HSM Pressure") == 0.0 and rt.program_state() == "stop"
    assert any("INVALID" in c and '"Pos"' in c for c in rt.interlocks())
    # the plant's own signal is fine: only the calculation's outputs are INVALID
    assert rt.signal_status("True Pos") == "ok"
    with pytest.raises(StationError, match="Cannot turn on hydraulic power"):
        rt.request_hsm("low")

    # Interlock Reset restarts the calculation; the feedback is still INVALID, and power is
    # refused with the 793's message
    rt.reset_interlocks()
    with pytest.raises(StationError) as refused:
        rt.request_hsm("high")
    assert INVALID_FEEDBACK_793 in str(refused.value)
    # the fault persists: the next tick faults and interlocks again
    rt.run(1)
    assert math.isnan(rt.value("Pos")) and rt.value("Interlock") == 1.0
    assert rt.interlocks() and rt.hsm_state() == "off"
    assert rt.faults[-1].tick == rt.tick - 1

    # the cause gone (setpoint back to >= 0), reset clears it and hydraulics start again
    rt.set_setpoint("Ch", 0.1)
    rt.run(5)  # the stopped calculation does not run until reset: still INVALID
    assert math.isnan(rt.value("Pos"))
    rt.reset_interlocks()
    rt.run(1)
    assert rt.signal_status("Pos") == "ok" and rt.interlocks() == []
    assert rt.value("Interlock") == 0.0
    rt.request_hsm("high")
    rt.run(1)
    assert rt.hsm_state() == "high"
    x = trace(rt, 500, ["Pos"])[:, 0]
    assert x[-1] == pytest.approx(0.1, abs=1e-6)  # and the loop controls again


def test_invalid_from_the_start_refuses_power_then_a_set_override_fixes_it(tmp_path, scripts):
    """The gate is a constant signal: --set makes it negative (INVALID from tick 0, start-up
    hydraulics refused) or leaves it positive (the station runs)."""
    text = station(tmp_path, scripts) % "Gate"
    bad = runtime_from_text(tmp_path, text, ["signals[0].value=-1.0"])
    bad.run(1)  # the first tick computes the feedback: NaN, interlock
    assert bad.signal_status("Pos") == "invalid" and bad.value("Interlock") == 1.0
    bad.start()  # start-up hydraulics "high": refused, logged
    bad.run(10)
    assert bad.hsm_state() == "off"
    assert any("Cannot turn on hydraulic power" in m for m in bad.log)
    bad.reset_interlocks()
    with pytest.raises(StationError) as refused:
        bad.request_hsm("low")
    assert INVALID_FEEDBACK_793 in str(refused.value)

    good = runtime_from_text(tmp_path, text, ["signals[0].value=1.0"])
    good.start()
    good.run(10)
    assert good.hsm_state() == "high" and good.signal_status("Pos") == "ok"
    assert good.interlocks() == [] and good.faults == []


def test_nan_in_a_signal_no_mode_uses_does_not_interlock(tmp_path, scripts):
    """A faulting calculation whose output is not an active feedback: INVALID, no interlock."""
    text = station(tmp_path, scripts) % "Ch Command" + f"""
[[calculated]]
name = "Spare"
script = "{scripts['gate']}"
bind = {{ "In" = "True Pos", "Gate" = "Gate", "Out" = "Spare Out" }}
"""
    rt = runtime_from_text(tmp_path, text, ["signals[0].value=-1.0"])
    rt.start()
    rt.run(50)
    assert rt.signal_status("Spare Out") == "invalid"
    assert rt.faults and rt.faults[0].unit == "Spare"
    assert rt.interlocks() == [] and rt.hsm_state() == "high"
    assert rt.signal_status("Pos") == "ok"
