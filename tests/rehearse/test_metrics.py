"""J1-J9, the FEI and the energy error on synthetic signals with known answers, and the
reference response against closed-form solutions (docs/model-file.md, "Metrics")."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from vcontroller.hybrid.integrators import make_integrator
from vcontroller.hybrid.metrics import (
    benchmark_j,
    energy_error,
    energy_series,
    fei,
    input_energy,
    tracking_delay,
)
from vcontroller.hybrid.model import load_model
from vcontroller.hybrid.reference import reference_response, state_space_response

REPO = Path(__file__).resolve().parents[2]
DT = 1 / 4096


def broadband(n: int, seed: int = 1) -> np.ndarray:
    """A smooth random signal (sum of sines 0.5-10 Hz): one sharp correlation peak."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * DT
    return sum(rng.normal() * np.sin(2 * math.pi * f * t + rng.uniform(0, 6.28))
               for f in rng.uniform(0.5, 10.0, 12))


@pytest.mark.parametrize("delay", [0, 1, 20, 48])
def test_j1_is_the_delay_to_one_sample(delay: int) -> None:
    x = broadband(20000 + delay)
    x_t, x_m = x[delay:], x[: len(x) - delay]  # x_m lags x_t by `delay` samples
    j = benchmark_j(DT, x_t, x_m)
    assert j["J1"] == pytest.approx(1000 * delay * DT, abs=1000 * DT)


def test_j1_saturates_at_49_samples_unless_the_window_is_wider() -> None:
    delay = 80
    x = broadband(20000 + delay)
    x_t, x_m = x[delay:], x[: len(x) - delay]
    assert benchmark_j(DT, x_t, x_m)["J1"] == pytest.approx(1000 * 49 * DT)  # 11.96 ms
    assert benchmark_j(DT, x_t, x_m, window=100)["J1"] == pytest.approx(1000 * 80 * DT,
                                                                      abs=1000 * DT)
    assert tracking_delay(DT, x_t, x_m, window=100) == pytest.approx(80 * DT, abs=DT)


def test_j2_j3_hand_values() -> None:
    t = np.arange(4096) * DT
    x_t = np.sin(2 * math.pi * 2 * t)
    # 10 % too large everywhere: RMS and peak error both 10 %
    j = benchmark_j(DT, x_t, 1.1 * x_t)
    assert j["J2"] == pytest.approx(10.0, rel=1e-9) and j["J3"] == pytest.approx(10, rel=1e-9)
    # a constant offset of 0.05: no spread (J2 = 0), peak error 0.05 / max|x_t| = 5 %
    j = benchmark_j(DT, x_t, x_t + 0.05)
    assert j["J2"] == pytest.approx(0.0, abs=1e-9)
    assert j["J3"] == pytest.approx(100 * 0.05 / np.max(np.abs(x_t)), rel=1e-9)
    assert all(j[f"J{i}"] is None for i in range(4, 10))


def test_j4_to_j9_against_a_reference() -> None:
    t = np.arange(4096) * DT
    ref1 = np.sin(2 * math.pi * 2 * t)
    ref_num = np.column_stack([2 * ref1, 3 * ref1])
    num = np.column_stack([2 * ref1 * 1.02, 3 * ref1 * 0.97])
    j = benchmark_j(DT, ref1, ref1 * 1.05, x_ref1=ref1, x_num=num, x_ref_num=ref_num)
    assert j["J4"] == pytest.approx(5.0, rel=1e-9) and j["J5"] == pytest.approx(5, rel=1e-9)
    assert j["J6"] == pytest.approx(2.0, rel=1e-9) and j["J8"] == pytest.approx(2, rel=1e-9)
    assert j["J7"] == pytest.approx(3.0, rel=1e-9) and j["J9"] == pytest.approx(3, rel=1e-9)


def test_fei_of_a_delayed_scaled_tone() -> None:
    """A tone on an FFT bin, measured at amplitude 0.9 and 12 ms late: the FEI is exactly
    0.9 exp(-i w tau), at that frequency."""
    n, f, tau = 8192, 4.0, 0.012  # 8192 samples at 4096 Hz: 2 s, 4 Hz is bin 8
    t = np.arange(n) * DT
    x_t = np.sin(2 * math.pi * f * t)
    x_m = 0.9 * np.sin(2 * math.pi * f * (t - tau))
    out = fei(DT, x_t, x_m)
    # one spectral line: exact up to FFT rounding (1e-12 relative on these sizes)
    assert out["amplitude"] == pytest.approx(0.9, rel=1e-9)
    assert out["frequency_hz"] == pytest.approx(f, rel=1e-9)
    assert out["delay_ms"] == pytest.approx(12.0, rel=1e-9)
    assert fei(DT, np.zeros(10), np.zeros(10))["delay_ms"] is None


def test_energy_error_of_a_lagging_spring() -> None:
    """x_m = x_c(t - tau) on a spring r = k x_m: over N whole cycles the loop injects
    pi k A^2 N sin(w tau) (the work -sum r dx_c, since sum r dx_m closes to zero)."""
    k, amp, f, tau, cycles = 2.0, 0.01, 2.0, 0.01, 5
    n = int(cycles / f / DT)
    t = np.arange(n + 1) * DT
    w = 2 * math.pi * f
    x_c = amp * np.sin(w * t)
    x_m = amp * np.sin(w * (t - tau))
    r = k * x_m
    out = energy_error(r, x_c, x_m, e_input=1.0)
    expected = math.pi * k * amp**2 * cycles * math.sin(w * tau)
    # the trapezoidal sums of smooth periodic integrands over whole periods: error ~ (w dt)^2
    assert out["error_J"] == pytest.approx(expected, rel=1e-4)
    assert out["measured_J"] == pytest.approx(0.0, abs=1e-6 * expected)
    assert out["percent"] == pytest.approx(100 * expected, rel=1e-4)
    assert energy_series(r, x_c, x_m)[-1] == pytest.approx(out["error_J"], rel=1e-12)
    assert energy_error(r, x_c, x_c)["error_J"] == 0.0
    assert energy_error(r, x_c, x_m)["percent"] is None


def test_input_energy_of_a_constant_force() -> None:
    d = np.linspace(0.0, 0.3, 11)[:, None]
    assert input_energy(np.full((11, 1), 5.0), d, initial=1.0) == pytest.approx(2.5)


# ------------------------------------------------------------------ the reference response
def test_reference_response_closed_forms() -> None:
    """SDOF: free vibration cos(w t), a constant force -(1 - cos w t)/w^2, a ramp of force
    -(t - sin(w t)/w)/w^2: the FOH state-space solution is exact at the steps."""
    w = 2 * math.pi * 3.6
    m, c, k = np.eye(1), np.zeros((1, 1)), np.array([[w * w]])
    n = 4000
    t = np.arange(n + 1) * DT
    # exact up to expm and the recurrence's rounding: ~1e-13 of the amplitude over 4000 steps
    free = state_space_response(m, c, k, DT, n, None, np.ones(1), np.zeros(1))
    assert free["displacement"][:, 0] == pytest.approx(np.cos(w * t), abs=1e-10)
    assert free["velocity"][:, 0] == pytest.approx(-w * np.sin(w * t), abs=1e-10 * w)
    step = state_space_response(m, c, k, DT, n, -np.ones((n + 1, 1)), np.zeros(1), np.zeros(1))
    assert step["displacement"][:, 0] * w * w == pytest.approx(-(1 - np.cos(w * t)), abs=1e-10)
    ramp = state_space_response(m, c, k, DT, n, -t[:, None], np.zeros(1), np.zeros(1))
    assert ramp["displacement"][:, 0] * w * w == pytest.approx(-(t - np.sin(w * t) / w),
                                                               abs=1e-10)


def test_reference_response_mdof_modal_superposition() -> None:
    """A damped 3-DOF free vibration: the sum of its modes' closed-form decays."""
    mass = np.diag([2.0, 1.0, 1.0])
    k = np.array([[300.0, -100.0, 0.0], [-100.0, 200.0, -100.0], [0.0, -100.0, 100.0]])
    lam, phi = np.linalg.eigh(np.linalg.inv(np.sqrt(mass)) @ k @ np.linalg.inv(np.sqrt(mass)))
    modes = np.linalg.inv(np.sqrt(mass)) @ phi  # mass-normalised
    w = np.sqrt(lam)
    zeta = 0.03
    c = mass @ modes @ np.diag(2 * zeta * w) @ modes.T @ mass
    d0 = np.array([0.01, 0.02, 0.03])
    n = 2000
    out = state_space_response(mass, c, k, 0.001, n, None, d0, np.zeros(3))
    t = np.arange(n + 1) * 0.001
    q0 = modes.T @ mass @ d0
    wd = w * math.sqrt(1 - zeta**2)
    q = q0 * np.exp(-np.outer(t, zeta * w)) * (np.cos(np.outer(t, wd))
                                               + zeta / math.sqrt(1 - zeta**2)
                                               * np.sin(np.outer(t, wd)))
    # eigen-solutions on both sides (numpy's eigh, the code's expm/eig): 1e-9 of 0.03 m
    assert out["displacement"] == pytest.approx(q @ modes.T, abs=3e-11)


def test_the_integrators_on_the_benchmark_case_approach_the_reference() -> None:
    """Case 1 with an exact experimental spring/damper/mass (numerical here) over 5 s: CR
    and Newmark at dt = 1/4096 follow the exact reference (the full structure) to well
    under 1 % of the peak: their period error at 38 Hz is Om^2/12 = 3e-4 and the specimen's
    backward-difference velocity lags half a step (seen: 1e-4 to 5e-4 of the peak)."""
    m = load_model(REPO / "examples/rths-benchmark/case1.toml", ["excitation.duration=5.0"])
    ref = reference_response(m)
    assert ref is not None
    me, ce, ke = m.reference.mass[0, 0], m.reference.damping[0, 0], m.reference.stiffness[0, 0]
    peak = np.max(np.abs(ref["displacement"]), axis=0)
    for kind in ("chen-ricles", "newmark"):
        model = load_model(REPO / "examples/rths-benchmark/case1.toml",
                           ["excitation.duration=5.0", f'integrator.type="{kind}"'])
        kexp = np.zeros((3, 3))
        kexp[0, 0] = ke
        integ = make_integrator(model, kexp)
        specimen = Specimen(me, ce, ke, model.integrator.dt)
        integ.start(specimen)
        out = [integ.d.copy()]
        for _ in range(model.nsteps):
            integ.step(specimen)
            out.append(integ.d.copy())
        err = np.max(np.abs(np.array(out) - ref["displacement"]), axis=0) / peak
        assert np.all(err < 0.01), (kind, err)


class Specimen:
    """me x'' + ce x' + ke x at model DOF 0 from the trials by backward differences (as the
    benchmark's derivative blocks compute the fed-back force)."""

    def __init__(self, me: float, ce: float, ke: float, dt: float) -> None:
        self.me, self.ce, self.ke, self.dt = me, ce, ke, dt
        self.d = 0.0
        self.v = 0.0

    def __call__(self, u: np.ndarray) -> np.ndarray:
        v = (u[0] - self.d) / self.dt
        a = (v - self.v) / self.dt
        self.d, self.v = float(u[0]), v
        return np.array([self.me * a + self.ce * v + self.ke * u[0], 0.0, 0.0])
