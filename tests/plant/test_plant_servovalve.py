"""servovalve.calc: spool step responses against the 1st/2nd-order formulas, saturation, dead
time, and the square-root and linear flow laws."""

from __future__ import annotations

import math

import numpy as np
import pytest
from plant_helpers import RATES, run

NAME = "servovalve"
ON = {"Supply Pressure": 1.0, "Load Pressure": 0.0}
# documented defaults (plant-models.md §2.3, §2.4, §7.2), typed in independently of the script
QR, DPR, PS, PR = 5.68e6, 6.9, 20.68, 0.345


def step_2nd(t: np.ndarray, fn: float, zeta: float) -> np.ndarray:
    """Unit step response of wn^2 / (s^2 + 2 zeta wn s + wn^2)."""
    wn = 2 * math.pi * fn
    sg = zeta * wn
    if zeta < 1.0:
        wd = wn * math.sqrt(1 - zeta * zeta)
        return 1 - np.exp(-sg * t) * (np.cos(wd * t) + sg / wd * np.sin(wd * t))
    if zeta == 1.0:
        return 1 - np.exp(-wn * t) * (1 + wn * t)
    wd = wn * math.sqrt(zeta * zeta - 1)
    return 1 - np.exp(-sg * t) * (np.cosh(wd * t) + sg / wd * np.sinh(wd * t))


@pytest.mark.parametrize("rate", RATES)
def test_first_order_step(rate):
    n = rate // 10
    out = run(NAME, rate, n, {"Valve Command": 4.0, **ON}, order=1, tau=0.004)
    t = np.arange(1, n + 1) / rate  # the value after tick k is the spool at t_{k+1}
    # the script's exact recursion rounds once or twice a tick, numpy's exp is good to a few ulp:
    # the difference grows at most by ~eps of the 0.4 amplitude per tick, 8x that bound
    atol = 8 * n * np.finfo(float).eps * 0.4
    assert np.allclose(out["Spool"], 0.4 * (1 - np.exp(-t / 0.004)), rtol=0, atol=atol)


@pytest.mark.parametrize("rate", RATES)
@pytest.mark.parametrize(("fn", "zeta"), [(50.3, 0.672), (30.0, 0.2), (40.0, 1.0), (60.0, 1.7)])
def test_second_order_step(rate, fn, zeta):
    n = rate // 5
    out = run(NAME, rate, n, {"Valve Command": 3.0, **ON}, fn=fn, zeta=zeta)
    t = np.arange(1, n + 1) / rate
    assert np.allclose(out["Spool"], 0.3 * step_2nd(t, fn, zeta), rtol=0, atol=1e-12)


def test_default_is_the_benchmark_valve():
    rate = 4096
    n = rate // 5
    out = run(NAME, rate, n, {"Valve Command": -2.0, **ON})
    t = np.arange(1, n + 1) / rate
    assert np.allclose(out["Spool"], -0.2 * step_2nd(t, 50.3, 0.672), rtol=0, atol=1e-12)


@pytest.mark.parametrize("order", [1, 2])
def test_spool_saturates_at_full_opening(order):
    rate = 2048
    out = run(NAME, rate, rate // 4, {"Valve Command": 12.0, **ON}, order=order, zeta=0.3)
    s = out["Spool"]
    assert np.max(s) <= 1.0
    assert s[-1] == pytest.approx(1.0, abs=1e-9)
    if order == 2:  # 37 % overshoot without the stop: the stop holds it at exactly 1
        assert np.count_nonzero(s == 1.0) > 10


def test_dead_time_shifts_the_response():
    rate = 1024
    base = run(NAME, rate, 200, {"Valve Command": 5.0, **ON})
    late = run(NAME, rate, 200, {"Valve Command": 5.0, **ON}, td=3.0 / rate)
    assert np.all(late["Spool"][:3] == 0.0)
    assert np.array_equal(late["Spool"][3:], base["Spool"][:-3])


@pytest.mark.parametrize(
    ("volts", "pl", "supply"),
    [(5.0, 5.0, 1.0), (-5.0, 5.0, 1.0), (8.0, -3.0, 0.7), (-2.0, 12.0, 0.5)],
)
def test_square_root_law(volts, pl, supply):
    rate = 1024
    out = run(
        NAME, rate, rate, {"Valve Command": volts, "Supply Pressure": supply, "Load Pressure": pl}
    )
    s = volts / 10.0
    assert out["Spool"][-1] == pytest.approx(s, abs=1e-12)
    dp = supply * (PS - PR) - math.copysign(1.0, s) * pl
    assert out["Flow"][-1] == pytest.approx(QR * s * math.sqrt(max(dp, 0.0) / DPR), rel=1e-9)


def test_no_load_velocity_matches_reference():
    """Full opening, no load: 9.75 L/s, i.e. 0.40 m/s on a 0.02458 m^2 piston (§2.6)."""
    out = run(NAME, 1024, 1024, {"Valve Command": 10.0, **ON})
    assert out["Flow"][-1] == pytest.approx(9.75e6, rel=2e-3)
    assert out["Flow"][-1] / 24580.0 == pytest.approx(397.0, rel=2e-3)


def test_hydraulics_off_gives_no_flow():
    n = 300
    cmd = 6.0 * np.sin(np.arange(n) / 20.0)
    for law in (0, 1):
        out = run(
            NAME,
            2048,
            n,
            {"Valve Command": cmd, "Supply Pressure": 0.0, "Load Pressure": 0.0},
            law=law,
        )
        assert np.all(out["Flow"] == 0.0)
        assert np.max(np.abs(out["Spool"])) > 0.5  # the spool still moves


def test_load_pressure_above_supply_stops_flow():
    out = run(
        NAME, 1024, 500, {"Valve Command": 5.0, "Supply Pressure": 1.0, "Load Pressure": 25.0}
    )
    assert np.all(out["Flow"] == 0.0)


def test_linear_law():
    rate = 1024
    n = rate
    cmd = 7.0 * np.sin(2 * np.pi * 2.0 * np.arange(n) / rate)
    out = run(
        NAME, rate, n, {"Valve Command": cmd, "Supply Pressure": 0.6, "Load Pressure": 15.0}, law=0
    )
    qnl = QR * math.sqrt((PS - PR) / DPR)
    assert np.allclose(out["Flow"], qnl * 0.6 * out["Spool"], rtol=1e-12, atol=1e-6)
