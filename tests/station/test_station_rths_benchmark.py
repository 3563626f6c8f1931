"""stations/rths-benchmark-2020.toml against plant-models.md §1.2 and §8 (VC2).

A sine dwell through the station's own closed loop (its sample PI controller): the command is
a cyclic sine set by --set, the plant's input is the D/A output "Valve Drive" (V; the plant's
scale is 0.01 m/V, so u [mm] = 10·V) and its output "True Displacement" (mm).  Their ratio at
the dwell frequency, from least-squares sine fits after the start-up transient, is the plant
G_p, compared with the closed form

    G_p(s) = gain·a1β0 / {(s² + β1 s + β2)·[(s + a3)(me s² + ce s + ke) + a2 s] + a1β0}

and with the VC2 table (|G| 0.9155 / 0.6329, phase −30.84° / −68.44° at 3.61 / 10 Hz) within
2 % in magnitude and 1 ms in delay.  The closed loop (command -> measured displacement) must be
stable: its poles from the same plant and the PI (Output = P·e + I∫e, P = 0.2 V/mm,
I = 9.5 V/(mm s)) are in the left half plane, and the dwell's measured ratio matches
T = L/(1 + L), L = 10·G_p·(P + I/s).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from station_helpers import STATIONS, make_runtime, record, sine_phasor

STATION = STATIONS / "rths-benchmark-2020.toml"
RATE = 4096
# plant-models.md §1.2, SI units
GAIN, A1B0, A2, A3 = 1.0261, 2.1283e13, 4.2297e6, 3.3
B1, B2, ME, KE, ZETA_E = 425.0, 9.9976e4, 29.13, 1.19e6, 0.0097
CE = 2.0 * ZETA_E * math.sqrt(KE * ME)
P_GAIN, I_GAIN = 0.2, 9.5  # V/mm, V/(mm s): the station's PI
VC2 = {3.61: (0.9155, -30.84), 10.0: (0.6329, -68.44)}


def plant_polys() -> tuple[np.ndarray, np.ndarray]:
    valve = np.array([1.0, B1, B2])
    act = np.polyadd(np.polymul([1.0, A3], [ME, CE, KE]), [A2, 0.0])
    den = np.polyadd(np.polymul(valve, act), [A1B0])  # the inner loop feeds back x, not gain·x
    return np.array([GAIN * A1B0]), den


def g_plant(f: float) -> complex:
    num, den = plant_polys()
    s = 2j * math.pi * f
    return complex(np.polyval(num, s) / np.polyval(den, s))


def test_the_closed_form_reproduces_vc2():
    """The formula used below is the one §8 tabulates (guards the reading of the reference)."""
    num, den = plant_polys()
    assert np.polyval(num, 0) / np.polyval(den, 0) == pytest.approx(1.00751, abs=1e-5)
    for f, (mag, phase) in VC2.items():
        g = g_plant(f)
        assert abs(g) == pytest.approx(mag, rel=1e-3)
        assert math.degrees(math.atan2(g.imag, g.real)) == pytest.approx(phase, abs=0.02)
    poles = np.roots(den)
    assert np.all(poles.real < 0)
    assert min(abs(p.real) for p in poles if abs(p.imag) < 1e-6) == pytest.approx(48.21, rel=1e-3)


def dwell(f: float, amplitude: float = 2.0, seconds: float = 6.0, settle: float = 2.5):
    rt = make_runtime(STATION, [
        f'channels[0].command={{type="cyclic", shape="sine", amplitude={amplitude}, '
        f"frequency={f}}}"])
    rt.start()
    d = record(rt, round(seconds * RATE))
    assert rt.faults == [] and rt.interlocks() == [] and rt.hsm_state() == "high"
    keep = d["Time"] >= settle
    return {k: v[keep] for k, v in d.items()}


@pytest.mark.parametrize("f", sorted(VC2))
def test_plant_frequency_response_from_a_sine_dwell(f):
    d = dwell(f)
    t = d["Time"]
    u = sine_phasor(10.0 * d["Valve Drive"], t, f)  # mm
    x = sine_phasor(d["True Displacement"], t, f)
    g = x / u
    mag, phase = VC2[f]
    assert abs(g) == pytest.approx(mag, rel=0.02)
    measured = math.degrees(math.atan2(g.imag, g.real))
    delay_error_ms = (phase - measured) / 360.0 / f * 1e3
    assert abs(delay_error_ms) < 1.0, (measured, phase)
    # and against the closed form itself, tighter: RK4 with the drive held over each tick and
    # the output sampled at the tick's end differ from it by about half a tick (0.12 ms)
    exact = g_plant(f)
    assert abs(g) / abs(exact) == pytest.approx(1.0, abs=0.002)
    ratio = g / exact
    assert abs(math.atan2(ratio.imag, ratio.real) / (2 * math.pi * f)) < 0.25e-3
    # the force stayed inside the 8.9 kN capacity: the linear plant applies
    assert np.max(np.abs(d["Saturated Force"])) < 8.9


def test_closed_loop_is_stable():
    num, den = plant_polys()
    # 1 + L = 0 with L = 10 G (P + I/s): s·den + 10·num·(P s + I) = 0
    char = np.polyadd(np.polymul([1.0, 0.0], den), 10.0 * np.polymul(num, [P_GAIN, I_GAIN]))
    poles = np.roots(char)
    assert np.all(poles.real < 0), poles
    for f in (1.0, 10.0):
        d = dwell(f)
        t = d["Time"]
        cmd = sine_phasor(d["Actuator Command"], t, f)
        xm = sine_phasor(d["Actuator Displacement"], t, f)
        s = 2j * math.pi * f
        loop = 10.0 * g_plant(f) * (P_GAIN + I_GAIN / s)
        expected = loop / (1.0 + loop)
        measured = xm / cmd
        assert abs(measured) == pytest.approx(abs(expected), rel=0.02)
        dphi = math.atan2((measured / expected).imag, (measured / expected).real)
        assert abs(dphi / (2 * math.pi * f)) < 1e-3
        # bounded and settled: the error's envelope does not grow over the dwell
        err = np.abs(d["Actuator Command"] - d["Actuator Displacement"])
        half = len(err) // 2
        assert err[half:].max() < 1.2 * err[:half].max() + 0.05
    # a step: the PI loop settles on the command with no static error
    rt = make_runtime(STATION, ['channels[0].command={type="ramp", target=1.0, time=0.0}'])
    rt.start()
    d = record(rt, 3 * RATE)
    x = d["True Displacement"]
    assert np.all(np.isfinite(x)) and np.max(np.abs(x)) < 1.5
    assert np.mean(x[-RATE // 2 :]) == pytest.approx(1.0, abs=0.01)
