"""sensor.calc: quantisation levels, clipping and the noise standard deviation."""

from __future__ import annotations

import numpy as np
import pytest
from plant_helpers import RATES, run

LSB16 = 500.0 / 2**16  # 16-bit over +-250 mm (plant-models.md §4.3: 7.63 um)


def test_default_lsb_is_16_bit_over_500_mm():
    assert abs(LSB16 / 7.63e-3 - 1.0) < 1e-3
    x = np.linspace(-3.0, 3.0, 2001)
    out = run("sensor", 1024, len(x), {"True": x}, sigma=0.0)["Measured"]
    codes = out / LSB16
    assert np.array_equal(codes, np.round(codes))  # every value is a level
    assert np.array_equal(out, np.round(x / LSB16) * LSB16)  # nearest level (ties to even)
    assert np.max(np.abs(out - x)) <= LSB16 / 2


def test_ties_go_to_even():
    x = np.array([0.5, 1.5, 2.5, -0.5, -1.5]) * LSB16
    out = run("sensor", 1024, len(x), {"True": x}, sigma=0.0)["Measured"]
    assert np.array_equal(out / LSB16, [0.0, 2.0, 2.0, -0.0, -2.0])


def test_clipping_to_the_range():
    x = np.array([-1000.0, -250.0, -249.999, 0.0, 249.999, 250.0, 1e9])
    out = run("sensor", 1024, len(x), {"True": x}, sigma=0.0)["Measured"]
    assert out[0] == -250.0 and out[1] == -250.0 and out[5] == 250.0 and out[6] == 250.0
    assert np.all((out >= -250.0) & (out <= 250.0))


def test_explicit_lsb_and_no_quantisation():
    x = np.linspace(-1.0, 1.0, 101) + 0.00123
    out = run("sensor", 2048, len(x), {"True": x}, sigma=0.0, lsb=0.01)["Measured"]
    assert np.allclose(out, np.round(x / 0.01) * 0.01, rtol=0, atol=1e-15)
    raw = run("sensor", 2048, len(x), {"True": x}, sigma=0.0, bits=0)["Measured"]
    assert np.array_equal(raw, x)
    coarse = run("sensor", 2048, len(x), {"True": x}, sigma=0.0, lo=-10.0, hi=10.0, bits=8)[
        "Measured"
    ]
    assert np.array_equal(coarse, np.round(x / (20.0 / 256)) * (20.0 / 256))


@pytest.mark.parametrize("rate", RATES)
def test_noise_sigma(rate):
    n = 40000
    sigma, true = 0.05, 1.234
    out = run("sensor", rate, n, {"True": true}, sigma=sigma, seed=11)["Measured"]
    # quantisation adds LSB^2/12 to the variance
    expect = np.sqrt(sigma**2 + LSB16**2 / 12)
    assert np.std(out) == pytest.approx(expect, rel=0.02)
    assert abs(np.mean(out) - true) < 4 * sigma / np.sqrt(n)
    assert np.array_equal(out / LSB16, np.round(out / LSB16))


def test_noise_is_seeded():
    a = run("sensor", 1024, 500, {"True": 0.0}, seed=1)["Measured"]
    b = run("sensor", 1024, 500, {"True": 0.0}, seed=1)["Measured"]
    c = run("sensor", 1024, 500, {"True": 0.0}, seed=2)["Measured"]
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
    assert np.std(a) == pytest.approx(np.sqrt(0.005**2 + LSB16**2 / 12), rel=0.15)
