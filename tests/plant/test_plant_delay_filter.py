"""delay_filter.calc: impulse and step responses against a hand-written IIR recursion and
scipy.signal.lfilter, shifted by n ticks."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.signal
from plant_helpers import RATES, compile_plant, run

NAME = "delay_filter"


def iir(b: list[float], a: list[float], x: np.ndarray) -> np.ndarray:
    """y[k] = (sum b[i] x[k-i] - sum_{i>0} a[i] y[k-i]) / a[0], written out."""
    y = np.zeros(len(x))
    for k in range(len(x)):
        acc = sum(b[i] * x[k - i] for i in range(len(b)) if k - i >= 0)
        acc -= sum(a[i] * y[k - i] for i in range(1, len(a)) if k - i >= 0)
        y[k] = acc / a[0]
    return y


def shifted(y: np.ndarray, n: int) -> np.ndarray:
    return np.concatenate([np.zeros(n), y[: len(y) - n]])


def test_defaults_are_the_documented_lag():
    """b, a = 20 Hz, zeta 0.7 lag discretised with ZOH at 1024 Hz; n = 4."""
    params = compile_plant(NAME, 1024).params
    wn = 2 * math.pi * 20.0
    bd, ad, _ = scipy.signal.cont2discrete(([wn * wn], [1.0, 1.4 * wn, wn * wn]), 1 / 1024, "zoh")
    # The defaults are scipy's coefficients printed to 17 digits; scipy's ZOH (a matrix
    # exponential through LAPACK) may differ by a few ulp between builds, and b[0] = 0 may come
    # out as a round-off residue: 1e-12 relative to the largest coefficient.
    bd, ad = bd.ravel(), np.ravel(ad)
    assert np.allclose(params["b"], bd, rtol=0, atol=1e-12 * np.max(np.abs(bd)))
    assert np.allclose(params["a"], ad, rtol=0, atol=1e-12 * np.max(np.abs(ad)))
    assert params["n"] == 4.0


@pytest.mark.parametrize("rate", RATES)
def test_default_impulse_response(rate):
    n = 300
    x = np.zeros(n)
    x[0] = 1.0
    out = run(NAME, rate, n, {"Command": x})["Displacement"]
    b = [0.0, 0.0071077631320166645, 0.006712038730983694]
    a = [1.0, -1.8283228589113554, 0.8421426607743555]
    expect = shifted(iir(b, a, x), 4)
    assert np.all(out[:5] == 0.0)  # 4 ticks of delay, and b[0] = 0 adds one more
    assert out[5] == b[1]
    assert np.allclose(out, expect, rtol=0, atol=1e-16)


def test_default_step_response_has_unit_dc_gain():
    out = run(NAME, 1024, 1024, {"Command": 1.0})["Displacement"]
    assert out[-1] == pytest.approx(1.0, abs=1e-12)


@pytest.mark.parametrize("n", [0, 1, 7])
def test_third_order_unnormalised_filter(n):
    """a[0] != 1 normalises; b longer than a; any delay."""
    b = [0.5, -0.2, 0.1, 0.05]
    a = [2.0, -1.2, 0.3]
    rng = np.random.default_rng(3)
    x = rng.normal(size=400)
    out = run(NAME, 2048, len(x), {"Command": x}, b=b, a=a, n=n)["Displacement"]
    expect = shifted(scipy.signal.lfilter(b, a, x), n)
    assert np.allclose(out, expect, rtol=1e-12, atol=1e-13)
    assert np.allclose(out, shifted(iir(b, a, x), n), rtol=1e-12, atol=1e-13)
