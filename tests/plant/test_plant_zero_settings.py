"""Zero is a legitimate setting of many calculation parameters (no friction, no damping, no
noise, no delay, no stiffness): every plant script must then give its physical limit, finite,
never the 0/0 = NaN that faults the calculation (docs/calc-language.md, run-time faults)."""

from __future__ import annotations

import numpy as np
import pytest
from plant_helpers import run

RATE = 1024
# a velocity that rests, reverses and passes exactly through 0 (mm/s)
V = np.concatenate([[0.0, 0.0], 20.0 * np.sin(2 * np.pi * 2.0 * np.arange(512) / RATE), [0.0]])


def finite(out: dict) -> None:
    for name, col in out.items():
        assert np.all(np.isfinite(col)), name


@pytest.mark.parametrize("script", ["friction_lugre", "friction_coulomb"])
def test_zero_friction_is_no_friction(script):
    out = run(script, RATE, len(V), {"Velocity": V}, fc=0.0, fs=0.0, sigma2=0.0)
    finite(out)
    assert np.all(out["Friction Force"] == 0.0)


@pytest.mark.parametrize("script", ["friction_lugre", "friction_coulomb"])
def test_zero_dry_friction_leaves_the_viscous_part(script):
    out = run(script, RATE, len(V), {"Velocity": V}, fc=0.0, fs=0.0, sigma2=0.005)
    assert np.allclose(out["Friction Force"], 0.005 * V, rtol=1e-12, atol=0.0)


def test_lugre_zero_bristle_stiffness_is_a_damper():
    """sigma0 -> 0: lambda -> 0, z' = v and sigma0 z carries nothing: F = (sigma1 + sigma2) v."""
    out = run("friction_lugre", RATE, len(V), {"Velocity": V}, sigma0=0.0)
    finite(out)
    assert np.allclose(out["Friction Force"], (0.3873 + 0.005) * V, rtol=1e-12, atol=0.0)


def test_lugre_zero_stribeck_velocity():
    """vs -> 0: g = fs at rest, fc in motion; steady sliding gives fc + sigma2 v."""
    v = np.concatenate([[0.0] * 4, [5.0] * 400])
    out = run("friction_lugre", RATE, len(v), {"Velocity": v}, vs=0.0)["Friction Force"]
    assert np.all(np.isfinite(out))
    assert np.all(out[:4] == 0.0)  # at rest from z = 0
    assert out[-1] == pytest.approx(2.5 + 0.005 * 5.0, rel=1e-9)


def test_lugre_zero_damping():
    out = run("friction_lugre", RATE, len(V), {"Velocity": V}, sigma1=0.0, sigma2=0.0)
    finite(out)
    assert np.max(np.abs(out["Friction Force"])) <= 3.75 * (1 + 1e-12)  # sigma0 z <= fs


@pytest.mark.parametrize(("vs", "veps"), [(0.0, 0.1), (5.0, 0.0), (0.0, 0.0)])
def test_coulomb_ideal_sign_and_sudden_stribeck_drop(vs, veps):
    out = run("friction_coulomb", RATE, len(V), {"Velocity": V}, vs=vs, veps=veps, sigma2=0.0)
    f = out["Friction Force"]
    assert np.all(np.isfinite(f))
    assert np.all(f[V == 0.0] == 0.0)
    moving = V != 0.0
    if veps == 0.0:  # sign(v) exactly
        g = 2.5 + 1.25 * (0.0 if vs == 0.0 else np.exp(-((V[moving] / vs) ** 2)))
        assert np.allclose(f[moving], np.sign(V[moving]) * g, rtol=1e-12, atol=0.0)
    else:  # vs = 0: the kinetic level as soon as it moves
        assert np.allclose(f[moving], 2.5 * np.tanh(V[moving] / veps), rtol=1e-12, atol=0.0)


def test_servovalve_zero_time_constant_follows_the_command():
    cmd = np.array([0.0, 4.0, 4.0, -2.0, 11.0])
    out = run("servovalve", RATE, len(cmd), {"Valve Command": cmd, "Supply Pressure": 1.0,
                                             "Load Pressure": 0.0}, order=1, tau=0.0)
    # s += 1 * (c - s) rounds once or twice: an ulp or two of the opening
    eps = np.finfo(float).eps
    assert np.allclose(out["Spool"], np.clip(cmd / 10.0, -1.0, 1.0), rtol=0, atol=4 * eps)
    finite(out)


def test_servovalve_zero_natural_frequency_does_not_move():
    out = run("servovalve", RATE, 200, {"Valve Command": 5.0, "Supply Pressure": 1.0,
                                        "Load Pressure": 0.0}, fn=0.0)
    finite(out)
    assert np.all(out["Spool"] == 0.0) and np.all(out["Flow"] == 0.0)


def test_servovalve_zero_damping_and_zero_dead_time():
    """zeta = 0: the undamped spool swings between 0 and twice the command (clamped at 1)."""
    out = run("servovalve", RATE, RATE, {"Valve Command": 3.0, "Supply Pressure": 1.0,
                                         "Load Pressure": 0.0}, zeta=0.0, td=0.0)
    finite(out)
    s = out["Spool"]
    t = np.arange(1, RATE + 1) / RATE
    assert np.allclose(s, 0.3 * (1 - np.cos(2 * np.pi * 50.3 * t)), rtol=0, atol=1e-9)


def test_servovalve_hydraulics_off_and_zero_load():
    out = run("servovalve", RATE, 100, {"Valve Command": 5.0, "Supply Pressure": 0.0,
                                        "Load Pressure": 0.0})
    finite(out)
    assert np.all(out["Flow"] == 0.0)


def test_actuator_without_damping_leakage_or_load():
    """zeta_h = ctp = ks = cs = 0: a lossless oil column; a flow pulse leaves it ringing."""
    q = np.zeros(2048)
    q[:10] = 1.0e5
    out = run("actuator", RATE, len(q), {"Flow": q, "Specimen Force": 0.0}, zeta_h=0.0, ctp=0.0,
              ks=0.0, cs=0.0)
    finite(out)
    v = out["Velocity"]
    assert np.max(np.abs(v[-200:])) > 0.5 * np.max(np.abs(v[20:220]))  # no decay


def test_rths_plant_without_specimen_damping_or_stiffness():
    out = run("rths_benchmark_plant", 4096, 4096, {"Valve Command": 0.1}, zeta_e=0.0, ke=0.0)
    finite(out)
    assert np.max(np.abs(out["Displacement"])) > 0.0


def test_rths_plant_zero_force_limit_is_no_force():
    out = run("rths_benchmark_plant", 4096, 500, {"Valve Command": 1.0}, fmax=0.0)
    finite(out)
    assert np.all(out["Actuator Force"] == 0.0) and np.all(out["Displacement"] == 0.0)


def test_sensor_zero_noise_zero_lsb_and_no_bits():
    x = np.linspace(-3.0, 3.0, 101)
    out = run("sensor", RATE, len(x), {"True": x}, sigma=0.0, lsb=0.0, bits=0.0)
    assert np.array_equal(out["Measured"], x)


def test_sensor_zero_span_reads_its_one_value():
    x = np.linspace(-3.0, 3.0, 101)
    out = run("sensor", RATE, len(x), {"True": x}, sigma=0.0, lo=1.0, hi=1.0)
    assert np.all(out["Measured"] == 1.0)


BOUCWEN_ZERO = [{"A": 0.0}, {"xy": 0.0}, {"alpha": 1.0}, {"k": 0.0}, {"alpha": 0.0},
                {"beta": 0.0, "gamma": 0.0}]


@pytest.mark.parametrize("params", BOUCWEN_ZERO, ids=[str(p) for p in BOUCWEN_ZERO])
def test_boucwen_degenerate_settings(params):
    x = 3.0 * np.sin(2 * np.pi * np.arange(400) / 200.0)
    f = run("specimen_boucwen", RATE, len(x), {"Displacement": x}, **params)["Specimen Force"]
    assert np.all(np.isfinite(f))
    k, alpha = params.get("k", 1.19), params.get("alpha", 0.1)
    if params.get("A") == 0.0 or params.get("xy") == 0.0:  # no hysteretic part: the post-yield
        assert np.allclose(f, alpha * k * x, rtol=1e-12, atol=0.0)  # spring alone
    if alpha == 1.0 or k == 0.0 or "gamma" in params:  # gamma = beta = 0: z = x / xy, linear
        assert np.allclose(f, k * x, rtol=1e-9, atol=1e-12)


def test_delay_filter_without_delay_and_springs_without_stiffness():
    x = np.linspace(-1.0, 1.0, 50)
    out = run("delay_filter", RATE, len(x), {"Command": x}, b=[1.0], a=[1.0], n=0)
    assert np.array_equal(out["Displacement"], x)
    out = run("specimen_spring", RATE, len(x), {"Displacement": x, "Velocity": x}, k=0.0, c=0.0)
    assert np.all(out["Specimen Force"] == 0.0)
    k0 = [0.0] * 36
    out = run("specimen_linear", RATE, len(x), {f"Disp {i}": x for i in range(1, 7)}, K=k0)
    assert np.all(out["Force 1"] == 0.0)


def test_zero_velocity_everywhere_is_zero_friction_at_any_setting():
    """0/0 at rest would be NaN: rest gives 0 in both friction laws for every parameter set."""
    for fc, fs, vs in [(0.0, 0.0, 0.0), (2.5, 3.75, 0.0), (0.0, 1.0, 5.0)]:
        for script in ("friction_lugre", "friction_coulomb"):
            f = run(script, RATE, 20, {"Velocity": 0.0}, fc=fc, fs=fs, vs=vs)["Friction Force"]
            assert np.all(f == 0.0), (script, fc, fs, vs)
