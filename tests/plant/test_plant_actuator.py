"""actuator.calc: oil-column natural frequency, steady velocity, hydraulic stiffness and the exact
discretisation, against Merritt's formulas (plant-models.md §2.1) and scipy's expm."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg
from plant_helpers import RATES, run

NAME = "actuator"
# preset B defaults (plant-models.md §7.2), typed in: SI first, then system units
A_SI, VT_SI, BETA_SI, M_SI = 0.02458, 0.0148, 689.5e6, 300.0
AREA, VT, BETA, CTP = 24580.0, 14.8e6, 689.5, 14.0  # mm^2, mm^3, MPa, mm^3/(s MPa)
KH = 4.0 * BETA * AREA**2 / VT * 1e-3  # kN/mm


def omega_h(mass_kg: float) -> float:
    return math.sqrt(4.0 * BETA_SI * A_SI**2 / (VT_SI * mass_kg))


def cos_omega_h(v: np.ndarray) -> float:
    """For a sampled sinusoid v[k+1] + v[k-1] = 2 cos(w h) v[k]; least-squares estimate."""
    mid = v[1:-1]
    return float(np.dot(mid, v[2:] + v[:-2]) / (2.0 * np.dot(mid, mid)))


def test_stiffness_of_the_defaults():
    """§2.6: k_h = 112.7 kN/mm and f_h = 97.5 Hz for 300 kg."""
    assert abs(KH / 112.7 - 1.0) < 1e-3
    assert omega_h(300.0) / (2 * math.pi) == pytest.approx(97.5, rel=1e-3)


@pytest.mark.parametrize("rate", RATES)
@pytest.mark.parametrize("mass", [3000.0, 300.0, 30.0])  # 30.8, 97.5 and 308 Hz
def test_free_vibration_at_the_oil_column_frequency(rate, mass):
    n = rate // 2
    flow = np.zeros(n)
    flow[0] = 1.0e6  # one tick of flow, then the column rings
    out = run(NAME, rate, n, {"Flow": flow, "Specimen Force": 0.0}, mass=mass, ctp=0.0, zeta_h=0.0)
    v = out["Velocity"][2:]
    w = math.acos(cos_omega_h(v)) * rate
    assert w == pytest.approx(omega_h(mass), rel=1e-9)
    # undamped: the oscillation neither grows nor decays (no numerical damping)
    first, last = np.max(np.abs(v[: rate // 8])), np.max(np.abs(v[-(rate // 8) :]))
    assert last == pytest.approx(first, rel=2e-3)


@pytest.mark.parametrize("rate", RATES)
def test_steady_velocity_is_flow_over_area(rate):
    q = 2.0e6
    out = run(NAME, rate, rate, {"Flow": q, "Specimen Force": 0.0}, ctp=0.0)
    assert out["Velocity"][-1] == pytest.approx(q / AREA, rel=1e-12)
    assert out["Displacement"][-1] > 0.9 * q / AREA * (rate - 1) / rate


@pytest.mark.parametrize("rate", RATES)
def test_steady_velocity_with_leakage_and_damping(rate):
    """Q = A v + Ctp PL and A PL = B v give v = Q / (A + Ctp B / A) (forces in kN)."""
    q, ctp, zeta = 2.0e6, 2.0e5, 0.06
    out = run(NAME, rate, rate, {"Flow": q, "Specimen Force": 0.0}, ctp=ctp, zeta_h=zeta)
    b = 2.0 * zeta * math.sqrt(KH * M_SI * 1e-6)  # kN s/mm
    v = q / (AREA + ctp * b / (AREA * 1e-3))
    assert out["Velocity"][-1] == pytest.approx(v, rel=1e-10)
    assert q / AREA / v - 1.0 > 5e-3  # the leakage term is visible
    pl = b * v / (AREA * 1e-3)
    assert out["Load Pressure"][-1] == pytest.approx(pl, rel=1e-9)
    assert out["Actuator Force"][-1] == pytest.approx(b * v, rel=1e-9)


@pytest.mark.parametrize("rate", RATES)
def test_hydraulic_stiffness_in_series_with_the_load(rate):
    """No flow, no leakage: the oil column is a spring k_h = 4 beta A^2 / Vt, in parallel with ks
    against the external force."""
    f0, ks = 100.0, 50.0
    out = run(NAME, rate, rate, {"Flow": 0.0, "Specimen Force": f0}, ctp=0.0, ks=ks)
    x = -f0 / (KH + ks)
    assert out["Displacement"][-1] == pytest.approx(x, rel=1e-10)
    assert out["Actuator Force"][-1] == pytest.approx(-KH * x, rel=1e-9)


def discrete_reference(rate: int, flow: np.ndarray, force: np.ndarray, **p) -> np.ndarray:
    """[PL, v, x] after each tick from scipy.linalg.expm of the augmented system."""
    area, vt, beta = p.get("area", AREA), p.get("vt", 14.8) * 1e6, p.get("beta", BETA)
    ctp, m = p.get("ctp", CTP), p.get("mass", 300.0) * 1e-6
    kh = 4 * beta * area**2 / vt * 1e-3
    b = 2 * p.get("zeta_h", 0.06) * math.sqrt(kh * m) + p.get("cs", 0.0)
    ks = p.get("ks", 0.0)
    eb = 4 * beta / vt
    z = np.zeros((5, 5))
    z[0, :] = [-eb * ctp, -eb * area, 0.0, eb, 0.0]
    z[1, :] = [area * 1e-3 / m, -b / m, -ks / m, 0.0, -1.0 / m]
    z[2, 1] = 1.0
    e = scipy.linalg.expm(z / rate)
    phi, gam = e[:3, :3], e[:3, 3:]
    s = np.zeros(3)
    out = np.empty((len(flow), 3))
    for k in range(len(flow)):
        s = phi @ s + gam @ np.array([flow[k], force[k]])
        out[k] = s
    return out


@pytest.mark.parametrize("rate", RATES)
@pytest.mark.parametrize("params", [{}, {"ks": 30.0, "cs": 0.05, "mass": 1000.0, "ctp": 500.0}])
def test_matches_exact_discretisation(rate, params):
    rng = np.random.default_rng(7)
    n = rate // 2
    flow = np.repeat(rng.normal(0.0, 2e6, n // 16 + 1), 16)[:n]
    force = np.repeat(rng.normal(0.0, 50.0, n // 32 + 1), 32)[:n]
    out = run(NAME, rate, n, {"Flow": flow, "Specimen Force": force}, **params)
    ref = discrete_reference(rate, flow, force, **params)
    for i, key in enumerate(["Load Pressure", "Velocity", "Displacement"]):
        scale = np.max(np.abs(ref[:, i]))
        assert np.max(np.abs(out[key] - ref[:, i])) < 1e-10 * scale, key
    assert np.allclose(
        out["Actuator Force"],
        AREA * 1e-3 * ref[:, 0],
        rtol=1e-10,
        atol=1e-10 * np.max(np.abs(AREA * 1e-3 * ref[:, 0])),
    )


def test_damping_ratio_of_the_column():
    """Free decay with the default 6 %: the logarithmic decrement gives zeta_h back."""
    rate = 4096
    n = rate // 4
    flow = np.zeros(n)
    flow[0] = 1.0e6
    out = run(NAME, rate, n, {"Flow": flow, "Specimen Force": 0.0}, ctp=0.0)
    v = out["Velocity"][1:]
    # v is a sampled damped sinusoid: fit the discrete pole pair from a 2-term recursion
    a = np.column_stack([v[1:-1], v[:-2]])
    (c1, c2), *_ = np.linalg.lstsq(a, v[2:], rcond=None)
    poles = np.roots([1.0, -c1, -c2])
    lam = np.log(poles[0]) * rate
    zeta = -lam.real / abs(lam)
    assert zeta == pytest.approx(0.06, rel=1e-6)
    assert abs(lam) == pytest.approx(omega_h(300.0), rel=1e-6)
