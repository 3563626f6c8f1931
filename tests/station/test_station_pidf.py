"""The PIDF servo loop (flextest-793.md §2.3) against closed forms.

The plant is an ideal valve: the position integrates kv·Output (station_helpers "valve").  The
loop's tick order is command -> PIDF on the feedback of the tick before -> Output -> plant, so
with P alone the position after k ticks is exactly x_k = r(1 − (1 − P·kv·dt)^k).  With PI the
continuous closed loop is x'' + kv·P·x' + kv·I·x = kv·I·r, checked within a discretisation
tolerance.  F is on the command rate, D on the feedback rate, the forward-loop filter is a
first-order low-pass with corner fc (step response 1 − e^(−2π·fc·t)), I stops integrating at
the ±10 V saturation, polarity multiplies and balance adds to the valve drive.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from station_helpers import header, runtime_from_text, trace, valve_loop


def test_p_step_is_the_exact_discrete_first_order_response(tmp_path, scripts):
    rate, P, kv, r = 1000, 2.0, 10.0, 1.5
    rt = runtime_from_text(tmp_path, header(rate) + valve_loop(scripts, P=P, kv=kv))
    rt.set_setpoint("Ch", r)
    n = 600
    x = trace(rt, n, ["Pos"])[:, 0]
    k = np.arange(1, n + 1)
    exact = r * (1.0 - (1.0 - P * kv / rate) ** k)
    np.testing.assert_allclose(x, exact, rtol=0, atol=1e-12)
    # and the continuous first order r(1 - exp(-P kv t)) within the discretisation error
    cont = r * (1.0 - np.exp(-P * kv * k / rate))
    assert np.max(np.abs(x - cont)) < 0.01 * r


@pytest.mark.parametrize(("P", "I"), [(2.0, 100.0), (4.0, 30.0)])
def test_pi_step_is_the_second_order_closed_loop(tmp_path, scripts, P, I):
    rate, kv, r = 4096, 10.0, 1.0
    rt = runtime_from_text(tmp_path, header(rate, startup="high")
                           + valve_loop(scripts, P=P, I=I, kv=kv))
    rt.start()
    rt.set_setpoint("Ch", r)
    n = rate  # 1 s
    x = trace(rt, n, ["Pos"])[:, 0]
    t = np.arange(1, n + 1) / rate
    # X/R = kv(P s + I) / (s^2 + kv P s + kv I): the standard second-order step response
    # (w^2 = kv I, 2 z w = kv P) plus kv P times the impulse response of 1/(s^2 + 2 z w s + w^2)
    w = math.sqrt(kv * I)
    z = kv * P / (2.0 * w)
    if z < 1.0:
        wd = w * math.sqrt(1.0 - z * z)
        decay = np.exp(-z * w * t)
        step = 1.0 - decay * (np.cos(wd * t) + z * w / wd * np.sin(wd * t))
        impulse = decay * np.sin(wd * t) / wd
    else:
        s1 = -w * (z - math.sqrt(z * z - 1.0))
        s2 = -w * (z + math.sqrt(z * z - 1.0))
        step = 1.0 + (s2 * np.exp(s1 * t) - s1 * np.exp(s2 * t)) / (s1 - s2)
        impulse = (np.exp(s1 * t) - np.exp(s2 * t)) / (s1 - s2)
    cont = r * (step + kv * P * impulse)
    # the discrete loop (x_k is the position after tick k) is within a fraction of a per cent
    assert np.max(np.abs(x - cont)) < 0.005 * r
    assert abs(x[-1] - r) < 1e-3 * r  # I removes the static error
    assert abs(x.max() - cont.max()) < 0.005 * r  # the overshoot


def test_i_does_not_integrate_without_hydraulic_pressure(tmp_path, scripts):
    rt = runtime_from_text(tmp_path, header(1000) + valve_loop(scripts, P=0.0, I=50.0,
                                                               pressure="HSM Pressure"))
    rt.set_setpoint("Ch", 1.0)
    out = trace(rt, 50, ["Ch Output"])[:, 0]
    assert np.all(out == 0.0)


def test_f_feed_forward_is_the_command_rate(tmp_path, scripts):
    rate, F, target, T = 1000, 0.05, 2.0, 0.5  # ramp rate 4 /s
    cmd = f'  type = "ramp"\n  target = {target}\n  time = {T}\n'
    rt = runtime_from_text(tmp_path, header(rate) + valve_loop(scripts, F=F, command=cmd))
    out, c = trace(rt, 600, ["Ch Output", "Ch Command"]).T
    rate_cmd = target / T
    # first tick: no previous command, no rate; then F * rate while ramping, 0 after
    assert out[0] == 0.0
    np.testing.assert_allclose(out[1:500], F * rate_cmd, rtol=1e-9)
    np.testing.assert_allclose(out[501:], 0.0, atol=1e-12)
    assert c[499] == target


def test_d_is_on_the_feedback_rate_not_the_command(tmp_path, scripts):
    """Feedback = 3·Time (a ramp of 3 /s from a calc): Output = −D·3 once it moves; a command
    step adds nothing through D."""
    rate, D, slope = 1000, 0.2, 3.0
    text = header(rate) + f"""
[[channels]]
name = "Ch"
  [[channels.modes]]
  name = "M"
  feedback = "Fb"
  D = {D}

[[calculated]]
name = "Ramp"
script = "{scripts['linear']}"
params = {{ k = {slope} }}
bind = {{ "In" = "Time", "Out" = "Fb" }}
"""
    rt = runtime_from_text(tmp_path, text)
    out = trace(rt, 100, ["Ch Output"])[:, 0]
    assert out[0] == 0.0 and out[1] == 0.0  # the feedback is 0 at ticks 0 and 1 (one tick late)
    np.testing.assert_allclose(out[2:], -D * slope, rtol=1e-9)
    rt.set_setpoint("Ch", 5.0)  # a command step: no derivative kick through D
    out = trace(rt, 3, ["Ch Output"])[:, 0]
    np.testing.assert_allclose(out, -D * slope, rtol=1e-9)


def test_integrator_anti_windup_at_plus_minus_10_volts(tmp_path, scripts):
    """No plant (feedback held at 0), I only: the integrator climbs I·e·dt per tick to 10 V and
    stops there; when the error reverses the drive leaves 10 V at once."""
    rate, I = 1000, 100.0
    text = header(rate, startup="high") + f"""
[[signals]]
name = "Fb"

[[channels]]
name = "Ch"
  [[channels.modes]]
  name = "M"
  feedback = "Fb"
  I = {I}
"""
    rt = runtime_from_text(tmp_path, text)
    rt.start()
    rt.set_setpoint("Ch", 1.0)
    out = trace(rt, 1000, ["Ch Output"])[:, 0]
    k = np.arange(1, 1001)
    np.testing.assert_allclose(out[:99], I * 1.0 * k[:99] / rate, rtol=1e-9)
    assert np.all(out[99:] <= 10.0) and out[-1] == pytest.approx(10.0, abs=0.1)
    rt.set_setpoint("Ch", -1.0)
    back = trace(rt, 50, ["Ch Output"])[:, 0]
    # without anti-windup the integral would be 100 V and the drive would stay at +10 V
    held = out[-1]
    np.testing.assert_allclose(back, held - I * np.arange(1, 51) / rate, atol=1e-9)
    rt.set_setpoint("Ch", 1.0)  # the lower side: wind down to -10 V and come back at once
    rt.set_setpoint("Ch", -1.0)
    low = trace(rt, 1000, ["Ch Output"])[:, 0]
    assert low.min() >= -10.0 and low[-1] == pytest.approx(-10.0, abs=0.1)
    rt.set_setpoint("Ch", 1.0)
    up = trace(rt, 5, ["Ch Output"])[:, 0]
    np.testing.assert_allclose(up, low[-1] + I * np.arange(1, 6) / rate, atol=1e-9)


def test_anti_windup_with_p_and_a_balance(tmp_path, scripts):
    """Drive = P·e + i + balance saturates at +10 V: i stops at 10 − balance − P·e."""
    rate, P, I, bal = 1000, 1.0, 200.0, 2.0
    text = header(rate, startup="high") + f"""
[[signals]]
name = "Fb"

[[channels]]
name = "Ch"
balance = {bal}
  [[channels.modes]]
  name = "M"
  feedback = "Fb"
  P = {P}
  I = {I}
"""
    rt = runtime_from_text(tmp_path, text)
    rt.start()
    rt.set_setpoint("Ch", 1.0)
    out = trace(rt, 500, ["Ch Output"])[:, 0]
    assert out.max() <= 10.0 and out[-1] > 9.7
    i_held = out[-1] - bal - P * 1.0
    rt.set_setpoint("Ch", 0.0)  # e = 0: the drive drops to i + balance at once
    nxt = trace(rt, 1, ["Ch Output"])[0, 0]
    assert nxt == pytest.approx(i_held + bal, abs=1e-9)
    assert i_held <= 10.0 - bal - P + 0.2 + 1e-9  # one integration step of I·e·dt beyond


def test_forward_loop_lowpass_step(tmp_path, scripts):
    """A constant error through the low-pass: Output_k = P·e·(1 − e^(−2π·fc·(k+1)/rate))."""
    rate, P, fc = 1000, 2.0, 10.0
    text = header(rate) + f"""
[[signals]]
name = "Fb"

[[channels]]
name = "Ch"
  [[channels.modes]]
  name = "M"
  feedback = "Fb"
  P = {P}
  lowpass = {fc}
"""
    rt = runtime_from_text(tmp_path, text)
    rt.set_setpoint("Ch", 1.0)
    out = trace(rt, 300, ["Ch Output"])[:, 0]
    t = np.arange(1, 301) / rate
    np.testing.assert_allclose(out, P * (1.0 - np.exp(-2.0 * math.pi * fc * t)), atol=1e-12)
    # at t = 1/(2 pi fc) the first order is at 1 - 1/e of its final value
    k = round(rate / (2 * math.pi * fc)) - 1
    assert out[k] / P == pytest.approx(1 - math.exp(-1), abs=0.01)


def test_feed_forward_goes_through_the_lowpass(tmp_path, scripts):
    """F is applied before the forward-loop filter (§2.3): a command ramp's F·rate rises with
    the filter's step response instead of stepping."""
    rate, F, fc = 1000, 0.1, 20.0
    cmd = '  type = "ramp"\n  target = 10.0\n  time = 1.0\n'
    text = header(rate) + f"""
[[signals]]
name = "Fb"

[[channels]]
name = "Ch"
  [[channels.modes]]
  name = "M"
  feedback = "Fb"
  F = {F}
  lowpass = {fc}
  [channels.command]
{cmd}"""
    rt = runtime_from_text(tmp_path, text)
    out = trace(rt, 200, ["Ch Output"])[:, 0]
    t = np.arange(1, 200) / rate  # the rate term starts on the second tick (k = 1)
    np.testing.assert_allclose(out[1:], F * 10.0 * (1.0 - np.exp(-2 * math.pi * fc * t)),
                               atol=1e-9)


def test_polarity_invert_negates_the_drive(tmp_path, scripts):
    rate, P = 1000, 2.0
    text = header(rate) + valve_loop(scripts, P=P, polarity="invert")
    rt = runtime_from_text(tmp_path, text)
    rt.set_setpoint("Ch", 1.0)
    assert trace(rt, 1, ["Ch Output"])[0, 0] == -P * 1.0
    # a valve plumbed the other way round (kv < 0) is stable with the drive inverted, and the
    # response is the normal one exactly
    rt = runtime_from_text(tmp_path, header(rate) + valve_loop(scripts, P=P, kv=-10.0,
                                                               polarity="invert"))
    rt.set_setpoint("Ch", 1.0)
    x = trace(rt, 300, ["Pos"])[:, 0]
    k = np.arange(1, 301)
    np.testing.assert_allclose(x, 1.0 - (1.0 - P * 10.0 / rate) ** k, atol=1e-12)


def test_invert_saturates_at_plus_minus_10_volts_too(tmp_path, scripts):
    text = header(1000) + valve_loop(scripts, P=100.0, polarity="invert", balance=1.0)
    rt = runtime_from_text(tmp_path, text)
    rt.set_setpoint("Ch", 1.0)
    assert trace(rt, 1, ["Ch Output"])[0, 0] == -10.0
    rt.set_setpoint("Ch", -1.0)
    assert trace(rt, 1, ["Ch Output"])[0, 0] == 10.0


def test_balance_cancels_the_valve_null_offset(tmp_path, scripts):
    """A valve with a null offset v0 drifts at zero command; balance = v0 holds it, and the
    P-loop response is the offset-free one exactly.  Without balance a P loop settles with the
    static error v0/P."""
    rate, P, kv, v0 = 1000, 2.0, 10.0, 0.3
    rt = runtime_from_text(tmp_path, header(rate) + valve_loop(scripts, kv=kv, v0=v0))
    x = trace(rt, 100, ["Pos"])[:, 0]  # P = 0, drive 0: it drifts at -kv v0
    np.testing.assert_allclose(x, -kv * v0 * np.arange(1, 101) / rate, atol=1e-12)
    rt = runtime_from_text(tmp_path, header(rate) + valve_loop(scripts, kv=kv, v0=v0,
                                                               balance=v0))
    assert np.max(np.abs(trace(rt, 100, ["Pos"])[:, 0])) < 1e-12
    rt = runtime_from_text(tmp_path, header(rate) + valve_loop(scripts, P=P, kv=kv, v0=v0,
                                                               balance=v0))
    rt.set_setpoint("Ch", 1.0)
    x = trace(rt, 400, ["Pos"])[:, 0]
    k = np.arange(1, 401)
    np.testing.assert_allclose(x, 1.0 - (1.0 - P * kv / rate) ** k, atol=1e-12)
    rt = runtime_from_text(tmp_path, header(rate) + valve_loop(scripts, P=P, kv=kv, v0=v0))
    rt.set_setpoint("Ch", 1.0)
    x = trace(rt, 2000, ["Pos"])[:, 0]
    assert x[-1] == pytest.approx(1.0 - v0 / P, abs=1e-9)


def test_set_gains_takes_effect_next_tick(tmp_path, scripts):
    rt = runtime_from_text(tmp_path, header(1000) + valve_loop(scripts, P=1.0))
    rt.set_setpoint("Ch", 1.0)
    rt.run(1)
    assert rt.value("Ch Output") == 1.0
    rt.set_gains("Ch", P=3.0)
    e = 1.0 - rt.value("Pos")
    rt.run(1)
    assert rt.value("Ch Output") == pytest.approx(3.0 * e, abs=1e-12)
    assert rt.value("Ch Error") == pytest.approx(e, abs=1e-12)
