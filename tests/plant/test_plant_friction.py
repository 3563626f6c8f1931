"""friction_coulomb.calc against the tanh/Stribeck law, and friction_lugre.calc against its
steady-state Stribeck curve, its presliding stiffness and a stiff ODE solver."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.integrate
from plant_helpers import RATES, run

# preset B defaults (plant-models.md §7.2), system units (kN, mm, s)
FC, FS, VS, S2, VEPS = 2.5, 3.75, 5.0, 0.005, 0.1
S0, S1 = 125.0, 0.3873


def coulomb(v, fc=FC, fs=FS, vs=VS, delta=2.0, veps=VEPS, s2=S2):
    return (fc + (fs - fc) * np.exp(-(np.abs(v / vs) ** delta))) * np.tanh(v / veps) + s2 * v


@pytest.mark.parametrize("delta", [2.0, 1.0, 1.5])
def test_coulomb_stribeck_law(delta):
    v = np.concatenate([np.linspace(-60, 60, 1201), [0.0, 1e-9, -1e-9, 0.05, 300.0]])
    out = run("friction_coulomb", 1024, len(v), {"Velocity": v}, delta=delta)
    # numpy's (SIMD) exp/tanh/power and the interpreter's libm may differ by a few ulp per call,
    # and an ulp of |v/vs|^delta becomes |v/vs|^delta ulp of the Stribeck term: 1e-12 relative
    # to the largest force term, with no cancellation between them.
    scale = FS * np.abs(np.tanh(v / VEPS)) + S2 * np.abs(v)
    assert np.all(np.abs(out["Friction Force"] - coulomb(v, delta=delta)) <= 1e-12 * scale)


def test_pure_coulomb_limits():
    v = np.array([-100.0, -2.0, -0.5, 0.0, 0.5, 2.0, 100.0])
    out = run("friction_coulomb", 2048, len(v), {"Velocity": v}, fs=2.5, sigma2=0.0)
    out = out["Friction Force"]
    assert out[3] == 0.0
    assert np.allclose(out[[0, 1, 5, 6]], [-2.5, -2.5, 2.5, 2.5], rtol=1e-12)  # tanh(20) = 1
    assert out[4] == pytest.approx(2.5 * math.tanh(5.0), rel=1e-14)  # same libm tanh, fs = fc


def g(v):
    return FC + (FS - FC) * np.exp(-((v / VS) ** 2))


@pytest.mark.parametrize("rate", RATES)
@pytest.mark.parametrize("v", [-40.0, -5.0, -0.3, 0.3, 2.0, 5.0, 100.0])
def test_lugre_steady_state_is_the_stribeck_curve(rate, v):
    ticks = int(rate * 25.0 * g(v) / (S0 * abs(v))) + 8  # lambda t = 25: settled to 1e-11
    out = run("friction_lugre", rate, ticks, {"Velocity": v})["Friction Force"]
    assert out[-1] == pytest.approx(math.copysign(g(v), v) + S2 * v, rel=1e-10)
    # the exact update never overshoots the steady state, however stiff (lambda h up to 4.9)
    ss = math.copysign(g(v), v) + S2 * v
    assert np.all(np.abs(out) <= abs(ss) * (1 + 1e-12) + S1 * abs(v))


@pytest.mark.parametrize("rate", RATES)
def test_lugre_presliding_stiffness(rate):
    """From rest at constant v: z = z_ss (1 - exp(-lambda t)); for small motion F ~ sigma0 x."""
    v = 1e-4  # mm/s: x stays below 20 nm, << g / sigma0 = 30 um
    n = 200
    out = run("friction_lugre", rate, n, {"Velocity": v})["Friction Force"]
    t = np.arange(1, n + 1) / rate
    lam = S0 * v / g(v)
    zss = g(v) / S0
    z = zss * (1 - np.exp(-lam * t))
    expect = S0 * z + S1 * (v - lam * z) + S2 * v
    assert np.allclose(out, expect, rtol=1e-9)
    x = v * t
    stiffness = np.diff(out) / np.diff(x)
    assert np.allclose(stiffness, S0, rtol=1e-3)


def test_lugre_against_stiff_solver_with_reversals():
    """Sinusoidal velocity held over each tick; Radau on each tick interval is the reference."""
    rate = 1024
    n = 256
    v = 20.0 * np.sin(2 * np.pi * 8.0 * np.arange(n) / rate)
    out = run("friction_lugre", rate, n, {"Velocity": v})["Friction Force"]
    z = 0.0
    ref = np.empty(n)
    for k in range(n):
        vk = v[k]

        def rhs(_t, zz, vk=vk):
            return [vk - S0 * abs(vk) * zz[0] / g(vk)]

        sol = scipy.integrate.solve_ivp(
            rhs, (0.0, 1.0 / rate), [z], method="Radau", rtol=1e-12, atol=1e-15
        )
        z = sol.y[0, -1]
        ref[k] = S0 * z + S1 * rhs(0.0, [z])[0] + S2 * vk
    assert np.max(np.abs(out - ref)) < 1e-7 * np.max(np.abs(ref))
    # hysteresis: the force at a given velocity depends on the direction of travel
    assert np.max(np.abs(out)) > FC
