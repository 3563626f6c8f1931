"""specimen_linear.calc (K x, 1..6 DOFs, non-symmetric K), specimen_spring.calc and
ideal_actuator.calc."""

from __future__ import annotations

import numpy as np
import pytest
from plant_helpers import RATES, run

DISP = [f"Disp {i}" for i in range(1, 7)]
FORCE = [f"Force {i}" for i in range(1, 7)]


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5, 6])
def test_linear_specimen_k_times_x(n):
    rng = np.random.default_rng(n)
    k = rng.normal(0.0, 3.0, (6, 6))  # deliberately not symmetric
    assert not np.allclose(k, k.T)
    ticks = 50
    d = rng.normal(0.0, 10.0, (ticks, 6))
    out = run(
        "specimen_linear",
        1024,
        ticks,
        {DISP[j]: d[:, j] for j in range(6)},
        n=n,
        K=k.ravel().tolist(),
    )
    f = np.column_stack([out[name] for name in FORCE])
    expect = d[:, :n] @ k[:n, :n].T
    # BLAS sums the n products in its own order (and may fuse them): both sides are within
    # n eps sum|d_j k_ij| of the exact sum, whatever the build; 4x that bound.
    bound = 4 * n * np.finfo(float).eps * (np.abs(d[:, :n]) @ np.abs(k[:n, :n]).T)
    assert np.all(np.abs(f[:, :n] - expect) <= bound)
    assert np.all(f[:, n:] == 0.0)


def test_linear_specimen_default_is_the_benchmark_spring():
    x = np.linspace(-5, 5, 11)
    out = run("specimen_linear", 4096, len(x), {"Disp 1": x, **{d: 0.0 for d in DISP[1:]}})
    assert np.allclose(out["Force 1"], 1.19 * x, rtol=1e-15)


@pytest.mark.parametrize("rate", RATES)
def test_spring_and_damper(rate):
    rng = np.random.default_rng(5)
    x, v = rng.normal(size=100), rng.normal(0.0, 50.0, 100)
    out = run("specimen_spring", rate, 100, {"Displacement": x, "Velocity": v}, k=2.5, c=0.03)
    assert np.allclose(out["Specimen Force"], 2.5 * x + 0.03 * v, rtol=1e-14, atol=1e-15)
    # the defaults: ke = 1.19 kN/mm, ce = 2 zeta_e sqrt(ke me) = 114.2 N s/m
    ce = 2 * 0.0097 * np.sqrt(1.19e6 * 29.13) * 1e-6
    out = run("specimen_spring", rate, 100, {"Displacement": x, "Velocity": v})
    assert np.allclose(out["Specimen Force"], 1.19 * x + ce * v, rtol=1e-3, atol=1e-12)
    out = run("specimen_spring", rate, 100, {"Displacement": x, "Velocity": v}, c=0.0)
    assert np.array_equal(out["Specimen Force"], 1.19 * x)


@pytest.mark.parametrize("rate", RATES)
def test_ideal_actuator_is_exact(rate):
    rng = np.random.default_rng(rate)
    cmd = np.concatenate([rng.normal(0.0, 100.0, 500), [0.0, -0.0, 1e-300, 1e300, 5e-324]])
    out = run("ideal_actuator", rate, len(cmd), {"Command": cmd})["Displacement"]
    assert np.array_equal(out, cmd)
