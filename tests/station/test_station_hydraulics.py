"""Hydraulics (HSM): off -> low -> high, each step ramping the pressure over the turn-on time;
the "HSM On", "HSM High" and "HSM Pressure" signals; any interlock forces it off
(flextest-793.md §2.7)."""

from __future__ import annotations

import numpy as np
import pytest
from station_helpers import header, runtime_from_text, trace, valve_loop

from vcontroller.station.control import StationError

HSM = ["HSM Pressure", "HSM On", "HSM High"]


@pytest.mark.parametrize(("rate", "turn_on", "low"), [(1000, 0.5, 0.3), (2048, 0.25, 0.4)])
def test_off_low_high_ramps_over_the_turn_on_time(tmp_path, scripts, rate, turn_on, low):
    text = header(rate, turn_on_time=turn_on, low_pressure=low) + valve_loop(scripts, P=1.0)
    rt = runtime_from_text(tmp_path, text)
    n = round(turn_on * rate)
    rt.run(10)
    assert rt.hsm_state() == "off" and list(rt.read(HSM)) == [0.0, 0.0, 0.0]

    rt.request_hsm("low")
    tr = trace(rt, n + 20, HSM)
    k = np.arange(1, n + 21)
    # the pressure rises linearly from 0 to the low pressure in the turn-on time, then stays
    np.testing.assert_allclose(tr[:, 0], np.minimum(low * k / n, low), rtol=1e-9, atol=1e-12)
    on = np.flatnonzero(tr[:, 1])[0] + 1  # ticks until HSM On
    assert abs(on - n) <= 1
    assert np.all(tr[on - 1 :, 1] == 1.0) and np.all(tr[: on - 1, 1] == 0.0)
    assert np.all(tr[:, 2] == 0.0)
    assert rt.hsm_state() == "low"

    rt.request_hsm("high")
    tr = trace(rt, n + 20, HSM)
    np.testing.assert_allclose(tr[:, 0], np.minimum(low + (1 - low) * k / n, 1.0), rtol=1e-9)
    high = np.flatnonzero(tr[:, 2])[0] + 1
    assert abs(high - n) <= 1
    assert np.all(tr[:, 1] == 1.0)
    assert np.all(tr[high - 1 :, 2] == 1.0) and np.all(tr[: high - 1, 2] == 0.0)
    assert rt.hsm_state() == "high"

    # down: high -> low and -> off at once
    rt.request_hsm("low")
    rt.run(1)
    assert rt.hsm_state() == "low" and list(rt.read(HSM)) == [low, 1.0, 0.0]
    rt.request_hsm("off")
    rt.run(1)
    assert rt.hsm_state() == "off" and list(rt.read(HSM)) == [0.0, 0.0, 0.0]


def test_zero_turn_on_time_is_immediate(tmp_path, scripts):
    rt = runtime_from_text(tmp_path, header(1000, turn_on_time=0.0) + valve_loop(scripts, P=1.0))
    rt.request_hsm("low")
    rt.run(1)
    assert rt.hsm_state() == "low"
    rt.request_hsm("high")
    rt.run(1)
    assert rt.hsm_state() == "high" and list(rt.read(HSM)) == [1.0, 1.0, 1.0]


def test_startup_state_from_the_station_file(tmp_path, scripts):
    for startup, state in (("off", "off"), ("low", "low"), ("high", "high")):
        text = header(1000, startup=startup, turn_on_time=0.0) + valve_loop(scripts, P=1.0)
        rt = runtime_from_text(tmp_path, text)
        rt.start()
        rt.run(2)
        assert rt.hsm_state() == state


def test_hsm_state_is_the_state_reached_not_the_one_requested(tmp_path, scripts):
    rt = runtime_from_text(tmp_path, header(1000, turn_on_time=1.0) + valve_loop(scripts, P=1.0))
    rt.request_hsm("low")
    rt.run(500)
    assert rt.hsm_state() == "off" and rt.value("HSM Pressure") == pytest.approx(0.15)
    assert rt.pending_ticks() in (500, 501)  # what the fast clock still has to run


def test_an_interlock_forces_hsm_off_and_refuses_it_until_reset(tmp_path, scripts):
    """A limit with action interlock trips while HSM is high: pressure 0 in that tick; a
    trip during the turn-on ramp stops the ramp."""
    text = header(1000, turn_on_time=0.2) + valve_loop(scripts, P=1.0) + """
[[limits]]
signal = "Ch Command"
upper = 1.0
action = "interlock"
"""
    rt = runtime_from_text(tmp_path, text)
    rt.request_hsm("low")
    rt.run(200)
    rt.request_hsm("high")
    rt.run(100)  # half way up
    assert 0.3 < rt.value("HSM Pressure") < 1.0
    rt.set_setpoint("Ch", 2.0)
    rt.run(1)
    assert list(rt.read(HSM)) == [0.0, 0.0, 0.0] and rt.hsm_state() == "off"
    assert rt.value("Interlock") == 1.0
    rt.run(300)
    assert rt.value("HSM Pressure") == 0.0  # the ramp does not resume by itself
    with pytest.raises(StationError):
        rt.request_hsm("low")
    rt.set_setpoint("Ch", 0.0)
    rt.run(1)  # the command is back below the limit
    assert rt.reset_interlocks() == []
    rt.request_hsm("low")
    rt.run(200)
    assert rt.hsm_state() == "low"


def test_bad_requests_are_refused(tmp_path, scripts):
    rt = runtime_from_text(tmp_path, header(1000) + valve_loop(scripts, P=1.0))
    with pytest.raises(StationError):
        rt.request_hsm("medium")
