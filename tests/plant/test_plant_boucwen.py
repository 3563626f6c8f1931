"""specimen_boucwen.calc: elastic stiffness, closed-form loading curves (n = 1 and n = 2), yield
force, and cyclic loops against scipy's ODE solver (plant-models.md §4.2)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.integrate
from plant_helpers import RATES, run

NAME = "specimen_boucwen"
K, ALPHA, XY = 1.19, 0.1, 1.0  # documented defaults: kN/mm, -, mm


def force(x, z, k=K, alpha=ALPHA, xy=XY):
    return alpha * k * x + (1 - alpha) * k * xy * z


def reference_z(x: np.ndarray, a=1.0, beta=0.1, gamma=0.9, n=2.5, xy=XY) -> np.ndarray:
    """z after each tick for the piecewise-linear path 0 -> x[0] -> x[1] ...: dz/dx integrated
    with DOP853 over each monotone run of the path."""
    path = np.concatenate([[0.0], x])
    z = np.zeros(len(path))
    i = 0
    while i < len(path) - 1:
        direction = math.copysign(1.0, path[i + 1] - path[i])
        j = i + 1
        while j + 1 < len(path) and (path[j + 1] - path[j]) * direction > 0:
            j += 1

        def rhs(_x, zz, d=direction):
            s = math.copysign(1.0, d * zz[0]) if zz[0] != 0 else 1.0
            return [(a - abs(zz[0]) ** n * (beta * s + gamma)) / xy]

        if path[j] != path[i]:
            sol = scipy.integrate.solve_ivp(
                rhs,
                (path[i], path[j]),
                [z[i]],
                method="DOP853",
                rtol=1e-12,
                atol=1e-14,
                t_eval=path[i + 1 : j + 1],
            )
            z[i + 1 : j + 1] = sol.y[0]
        else:
            z[i + 1 : j + 1] = z[i]
        i = j
    return z[1:]


@pytest.mark.parametrize("rate", RATES)
def test_initial_stiffness_is_k(rate):
    x = 1e-5 * np.arange(1, 101)  # up to 1e-3 xy from the virgin state
    f = run(NAME, rate, len(x), {"Displacement": x})["Specimen Force"]
    assert np.allclose(f / x, K, rtol=2e-3)
    assert f[0] / x[0] == pytest.approx(K, rel=1e-8)


def test_loading_curve_n2_is_tanh():
    """A = 1, beta + gamma = 1, n = 2: dz/du = 1 - z^2 on loading, so z = tanh(x / xy)."""
    x = np.linspace(0.0, 4.0, 2001)[1:]
    f = run(NAME, 1024, len(x), {"Displacement": x}, n=2.0)["Specimen Force"]
    assert np.allclose(f, force(x, np.tanh(x / XY)), rtol=0, atol=1e-10 * K * XY)


def test_loading_and_unloading_n1_closed_form():
    """n = 1: dz/du = A - z (beta sgn(du z) + gamma) is linear in z on each branch."""
    a, beta, gamma, xy = 1.0, 0.3, 0.5, 2.0
    up = np.linspace(0.0, 6.0, 1201)[1:]
    down = np.linspace(6.0, 4.0, 401)[1:]  # z stays > 0 on this branch
    x = np.concatenate([up, down])
    f = run(NAME, 2048, len(x), {"Displacement": x}, n=1.0, A=a, beta=beta, gamma=gamma, xy=xy)[
        "Specimen Force"
    ]
    c1 = beta + gamma
    z_up = a / c1 * (1 - np.exp(-c1 * up / xy))
    z6 = z_up[-1]
    c2 = gamma - beta  # unloading with z > 0: sgn(du z) = -1
    z_down = a / c2 + (z6 - a / c2) * np.exp(-c2 * (down - 6.0) / xy)
    assert np.all(z_down > 0.0)
    expect = force(x, np.concatenate([z_up, z_down]), xy=xy)
    assert np.allclose(f, expect, rtol=0, atol=1e-11 * K * xy)


def test_yield_force_is_k_xy():
    """A = 1, beta + gamma = 1, large n: z saturates at 1, F -> alpha k x + (1 - alpha) k xy."""
    x = np.linspace(0.0, 5.0, 501)[1:]
    f = run(NAME, 1024, len(x), {"Displacement": x}, alpha=0.0, n=20.0)["Specimen Force"]
    assert f[-1] == pytest.approx(K * XY, rel=1e-6)
    assert np.all(f <= K * XY * (1 + 1e-12))
    assert f[len(x) // 5 - 1] == pytest.approx(K * XY, rel=5e-2)  # at x = xy, nearly yielded
    f = run(NAME, 1024, len(x), {"Displacement": x}, n=20.0)["Specimen Force"]
    assert f[-1] == pytest.approx(ALPHA * K * 5.0 + (1 - ALPHA) * K * XY, rel=1e-6)


@pytest.mark.parametrize("rate", RATES)
def test_cyclic_loops_match_ode_solver(rate):
    cycles, f_hz, amp = 3, 2.0, 3.0
    n = int(cycles * rate / f_hz)
    t = np.arange(1, n + 1) / rate
    x = amp * np.sin(2 * np.pi * f_hz * t)
    f = run(NAME, rate, n, {"Displacement": x})["Specimen Force"]
    ref = force(x, reference_z(x))
    assert np.max(np.abs(f - ref)) < 1e-7 * K * XY

    per = n // cycles
    last = slice(n - per - 1, n)
    energy = np.sum(0.5 * (f[last][1:] + f[last][:-1]) * np.diff(x[last]))  # kN mm = J
    ref_energy = np.sum(0.5 * (ref[last][1:] + ref[last][:-1]) * np.diff(x[last]))
    assert energy > 0.0
    assert energy == pytest.approx(ref_energy, rel=1e-6)
    # a hysteresis loop of this size dissipates about 4 F_y (x_max - x_y) at most
    assert 0.5 * 4 * (1 - ALPHA) * K * XY * (amp - XY) < energy < 4 * (1 - ALPHA) * K * XY * amp
    # the loop closes: the last two cycles coincide
    assert np.max(np.abs(f[n - per :] - f[n - 2 * per : n - per])) < 1e-6 * K * XY


def test_large_jumps_stay_bounded():
    x = np.array([500.0, -500.0, 0.0, 1e6, 3.0, 3.0])
    f = run(NAME, 1024, len(x), {"Displacement": x})["Specimen Force"]
    zu = (1.0 / (0.1 + 0.9)) ** (1 / 2.5)
    z = (f - ALPHA * K * x) / ((1 - ALPHA) * K * XY)
    assert np.all(np.abs(z) <= zu + 1e-12)
    # a 1000 xy jump: 64 sub-steps bring z to within 1e-3 of the envelope
    assert z[0] == pytest.approx(1.0, abs=1e-3) and z[1] == pytest.approx(-1.0, abs=1e-3)
    assert f[-1] == f[-2]  # no motion, no change
