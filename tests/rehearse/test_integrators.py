"""The hybrid integrators against their closed forms (plant-models.md §5.1, docs/model-file.md).

Two views of each scheme: its one-step amplification matrix on a free SDOF (spectral radius
and the discrete frequency of its complex pair, against the closed forms), and a free
vibration stepped through ``Integrator.step`` with a linear spring as the measured
experimental force (period from zero crossings against the closed form).
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from vcontroller.hybrid.integrators import (
    INTEGRATOR_TYPES,
    Integrator,
    amplification,
    make_integrator,
)
from vcontroller.hybrid.model import load_model_text


def principal(amp: np.ndarray) -> tuple[float, float]:
    """(spectral radius, |angle| of the complex pair) of an amplification matrix."""
    lam = np.linalg.eigvals(amp)
    radius = float(np.max(np.abs(lam)))
    pair = lam[np.abs(lam.imag) > 1e-12]
    angle = float(np.max(np.abs(np.angle(pair)))) if len(pair) else math.pi
    return radius, angle


def cd_angle(omega: float) -> float:
    """Central difference: cos(Om_bar) = 1 - Om^2/2, i.e. Om_bar = 2 asin(Om/2)."""
    return 2 * math.asin(omega / 2)


def trapezoid_angle(omega: float) -> float:
    """Average acceleration / trapezoidal rule: Om_bar = 2 atan(Om/2), radius 1."""
    return 2 * math.atan(omega / 2)


# Both sides come from double-precision arithmetic on O(1) numbers (an eigenvalue solve of a
# 3x3 or 4x4 matrix); 1e-9 is far above its rounding and far below any scheme difference.
TOL = 1e-9


@pytest.mark.parametrize("omega", [0.1, 0.5, 1.0, 1.9])
def test_central_difference_period_and_radius(omega: float) -> None:
    radius, angle = principal(amplification("central-difference", omega))
    assert radius == pytest.approx(1.0, abs=TOL)
    assert angle == pytest.approx(cd_angle(omega), abs=TOL)


def test_central_difference_characteristic_polynomial() -> None:
    """The nonzero eigenvalues are the roots of l^2 - 2 (1 - Om^2/2) l + 1."""
    omega = 0.7
    lam = np.linalg.eigvals(amplification("central-difference", omega))
    lam = lam[np.abs(lam) > 1e-9]
    assert len(lam) == 2
    assert float(np.real(lam.sum())) == pytest.approx(2 * (1 - omega**2 / 2), abs=TOL)
    assert float(np.real(np.prod(lam))) == pytest.approx(1.0, abs=TOL)


def test_central_difference_stability_limit_is_omega_2() -> None:
    """Stable up to Om = 2; beyond, |l| = |1 - Om^2/2 - sqrt((1 - Om^2/2)^2 - 1)| > 1."""
    assert principal(amplification("central-difference", 1.999))[0] == pytest.approx(1, abs=TOL)
    for omega in (2.001, 2.1, 3.0):
        b = 1 - omega**2 / 2
        closed = abs(b - math.sqrt(b * b - 1))
        assert closed > 1
        assert principal(amplification("central-difference", omega))[0] == pytest.approx(
            closed, rel=TOL)


def test_central_difference_run_grows_just_above_the_limit() -> None:
    """Through step(): Om = 1.95 stays bounded, Om = 2.05 grows by the closed-form factor."""
    for omega, grows in ((1.95, False), (2.05, True)):
        peak = free_vibration("central-difference", omega, steps=400)[1]
        if grows:
            b = 1 - omega**2 / 2
            rate = abs(b - math.sqrt(b * b - 1))
            assert peak > 0.5 * rate**400  # grows at the closed-form rate (within its phase)
        else:
            # the displacement amplitude of a stable CD oscillator is 1/sqrt(1 - Om^2/4)
            assert peak <= 1.0 / math.sqrt(1 - omega**2 / 4) + 1e-9


@pytest.mark.parametrize("kind", ["chen-ricles", "newmark", "kr-alpha"])
@pytest.mark.parametrize("omega", [0.1, 1.0, 10.0, 1000.0])
def test_exact_stiffness_gives_the_trapezoidal_rule(kind: str, omega: float) -> None:
    """CR, Newmark (any iterations) and KR-alpha with rho_inf = 1 and the exact k_e: the
    trapezoidal rule's radius 1 and discrete frequency at every Om."""
    radius, angle = principal(amplification(kind, omega, rho_inf=1.0, iterations=2))
    assert radius == pytest.approx(1.0, abs=TOL)
    assert angle == pytest.approx(trapezoid_angle(omega), abs=TOL)


@pytest.mark.parametrize("omega", [0.1, 1.0, 100.0])
def test_alpha_os_with_alpha_1_is_the_trapezoidal_rule(omega: float) -> None:
    radius, angle = principal(amplification("alpha-os", omega, alpha=1.0))
    assert radius == pytest.approx(1.0, abs=TOL)
    assert angle == pytest.approx(trapezoid_angle(omega), abs=TOL)


@pytest.mark.parametrize("alpha", [2 / 3, 0.8, 0.9])
def test_alpha_os_high_frequency_radius(alpha: float) -> None:
    """alpha-OS with the exact initial stiffness is HHT-alpha (alpha_HHT = alpha - 1):
    rho_inf = alpha / (2 - alpha); radius <= 1 at every Om (unconditionally stable)."""
    # at Om = 1e5 the radius is within O(1/Om^2) = 1e-10 of its limit, except at
    # alpha = 2/3 where the roots at infinity coalesce and it converges like Om^(-2/3)
    # (5e-4 at 1e5, seen in the eigenvalues: 0.49928 and 0.50036)
    tol = 1e-3 if alpha == 2 / 3 else 1e-6
    assert principal(amplification("alpha-os", 1e5, alpha=alpha))[0] == pytest.approx(
        alpha / (2 - alpha), abs=tol)
    for omega in np.geomspace(1e-2, 1e4, 25):
        assert principal(amplification("alpha-os", float(omega), alpha=alpha))[0] <= 1 + TOL


@pytest.mark.parametrize("rho", [0.0, 0.5, 0.8, 1.0])
def test_kr_alpha_high_frequency_radius_is_rho_inf(rho: float) -> None:
    # rho_inf = 0 annihilates slowly (coalescing roots, 4.6e-4 left at Om = 1e5)
    tol = 1e-3 if rho == 0 else 1e-4
    assert principal(amplification("kr-alpha", 1e5, rho_inf=rho))[0] == pytest.approx(
        rho, abs=tol)
    for omega in np.geomspace(1e-2, 1e4, 25):
        # the matrix holds Om^2 up to 1e8 beside O(1) entries and, at rho_inf = 1, a
        # near-double spurious root: its eigenvalues carry ~sqrt(eps) = 1.5e-8 relative error
        assert principal(amplification("kr-alpha", float(omega), rho_inf=rho))[0] <= 1 + 1e-6


def test_model_based_schemes_without_a_stiffness_estimate_are_conditionally_stable() -> None:
    """CR with K0 = 0 (no estimate of the experimental stiffness) is no longer
    unconditionally stable: what the model-based gain buys."""
    assert principal(amplification("chen-ricles", 1.0, estimate=0.0))[0] <= 1 + TOL
    assert principal(amplification("chen-ricles", 10.0, estimate=0.0))[0] > 1.5


def test_newmark_iterations_converge_to_average_acceleration() -> None:
    """With k_e estimated at half its value each pass is a fixed-point iteration whose
    error shrinks; the eigenvalues approach the trapezoidal ones as iterations grow."""
    omega = 1.0
    exact = np.exp(1j * trapezoid_angle(omega))
    errors = []
    for it in (1, 2, 4, 8, 16):
        lam = np.linalg.eigvals(amplification("newmark", omega, estimate=0.5, iterations=it))
        errors.append(float(np.min(np.abs(lam - exact))))
    # each pass contracts the error by dt^2/4 (k - k_est) / (m + dt^2/4 k_est) = 1/9 here:
    # 1/9^15 ~ 5e-15 after 16 passes, so 1e-9 is reached with margin above rounding
    assert all(b < a for a, b in itertools.pairwise(errors[:-1]))
    assert errors[-1] < 1e-9


def test_newmark_one_iteration_equals_alpha_os_with_alpha_1() -> None:
    """One trial per step is the Newmark operator-splitting method (alpha-OS at alpha = 1)."""
    for estimate in (0.0, 0.5, 1.3):
        a = amplification("newmark", 0.8, zeta=0.05, estimate=estimate, iterations=1)
        b = amplification("alpha-os", 0.8, zeta=0.05, estimate=estimate, alpha=1.0)
        assert np.sort_complex(np.linalg.eigvals(a))[-2:] == pytest.approx(
            np.sort_complex(np.linalg.eigvals(b))[-2:], abs=TOL)


def test_damping_makes_every_scheme_decay() -> None:
    for kind in INTEGRATOR_TYPES:
        assert principal(amplification(kind, 0.5, zeta=0.05, alpha=0.9, rho_inf=0.9))[0] < 1


# ------------------------------------------------------------------ through step()
def free_vibration(kind: str, omega: float, steps: int, **params: float
                   ) -> tuple[np.ndarray, float]:
    """Free SDOF (m = 1, dt = 1, k = Om^2 all experimental, d0 = 1): the displacements."""
    k = omega**2
    integ = Integrator(kind, np.eye(1), np.zeros((1, 1)), np.zeros((1, 1)),
                       np.array([[k * params.pop("estimate", 1.0)]]), 1.0, None, np.ones(1),
                       np.ones(1), np.zeros(1), **params)
    calls = []

    def spring(u: np.ndarray) -> np.ndarray:
        calls.append(float(u[0]))
        return k * u

    integ.start(spring)
    out = [integ.d[0]]
    for _ in range(steps):
        integ.step(spring)
        out.append(integ.d[0])
    d = np.array(out)
    return d, float(np.max(np.abs(d)))


def measured_period(d: np.ndarray) -> float:
    """Mean period (in steps) from the first to the last upward zero crossing."""
    idx = np.nonzero((d[:-1] < 0) & (d[1:] >= 0))[0]
    crossings = idx + (-d[idx]) / (d[idx + 1] - d[idx])  # linear interpolation
    return float((crossings[-1] - crossings[0]) / (len(crossings) - 1))


# Om = 0.2 gives ~31 samples a period and period errors of 0.17 % (CD) and 0.33 %
# (trapezoid).  Over 50 periods the linear interpolation of a zero crossing of a sampled
# sinusoid is off by at most ~Om^3/48 = 2e-4 of a step, i.e. 1e-7 of the measured period:
# a relative tolerance of 1e-5 checks the closed form 100 times finer than its effect.
OMEGA = 0.2
PERIODS = 50


@pytest.mark.parametrize(("kind", "params", "angle"), [
    ("central-difference", {}, cd_angle(OMEGA)),
    ("chen-ricles", {}, trapezoid_angle(OMEGA)),
    ("alpha-os", {"alpha": 1.0}, trapezoid_angle(OMEGA)),
    ("kr-alpha", {"rho_inf": 1.0}, trapezoid_angle(OMEGA)),
    ("kr-alpha", {"rho_inf": 0.6}, None),
    ("newmark", {"iterations": 3}, trapezoid_angle(OMEGA)),
])
def test_free_vibration_period_through_step(kind: str, params: dict, angle: float | None
                                            ) -> None:
    steps = int(PERIODS * 2 * math.pi / OMEGA)
    d, _ = free_vibration(kind, OMEGA, steps, **params)
    if angle is None:  # no closed form printed: the amplification matrix's own angle
        angle = principal(amplification(kind, OMEGA, **params))[1]
    assert measured_period(d) == pytest.approx(2 * math.pi / angle, rel=1e-5)
    assert 2 * math.pi / angle != pytest.approx(2 * math.pi / OMEGA, rel=1e-3)  # it shows


def test_free_vibration_of_the_trapezoidal_schemes_keeps_its_amplitude() -> None:
    """No numerical damping at rho_inf = 1 / alpha = 1: the last period's peak equals the
    first's (to the sampling of the peak, 1 - cos(Om/2) ~ 0.5 %)."""
    steps = int(PERIODS * 2 * math.pi / OMEGA)
    for kind in ("chen-ricles", "alpha-os", "newmark"):
        d, _ = free_vibration(kind, OMEGA, steps)
        period = int(2 * math.pi / OMEGA)
        assert np.max(np.abs(d[-period:])) == pytest.approx(np.max(np.abs(d[:period])),
                                                            rel=0.006)


def test_alpha_os_measures_at_the_alpha_point() -> None:
    """OpenSees AlphaOS imposes (1 - alpha) d~_n + alpha d~_{n+1}: the first trial after a
    start at rest from d0 is (1 - alpha) d0 + alpha (d0 + dt^2 (1/2 - beta) a0)."""
    alpha, omega = 0.8, 0.5
    beta = (2 - alpha) ** 2 / 4
    trials = []
    integ = Integrator("alpha-os", np.eye(1), np.zeros((1, 1)), np.zeros((1, 1)),
                       np.array([[omega**2]]), 1.0, None, np.ones(1), np.ones(1), np.zeros(1),
                       alpha=alpha)

    def spring(u: np.ndarray) -> np.ndarray:
        trials.append(float(u[0]))
        return omega**2 * u

    integ.start(spring)
    integ.step(spring)
    a0 = -(omega**2)
    assert trials[1] == pytest.approx((1 - alpha) + alpha * (1 + (0.5 - beta) * a0), abs=TOL)


def test_newmark_calls_measure_iterations_times_per_step() -> None:
    calls = []
    integ = Integrator("newmark", np.eye(1), np.zeros((1, 1)), np.zeros((1, 1)),
                       np.array([[1.0]]), 0.1, None, np.ones(1), np.ones(1), np.zeros(1),
                       iterations=4)

    def spring(u: np.ndarray) -> np.ndarray:
        calls.append(1)
        return 1.0 * u

    integ.start(spring)
    for _ in range(5):
        integ.step(spring)
    assert len(calls) == 1 + 5 * 4
    assert integ.step_count == 5 and integ.t == pytest.approx(0.5, abs=1e-15)


def test_ground_motion_matches_the_exact_solution_to_second_order() -> None:
    """A step of ground acceleration on an SDOF: d = -(1 - cos wt)/w^2.  Trapezoidal
    schemes are second order: halving dt divides the error by ~4."""
    w = 2 * math.pi * 2.0
    errors = []
    for dt in (0.01, 0.005):
        n = round(2.0 / dt)
        t = np.arange(n + 1) * dt
        integ = Integrator("newmark", np.eye(1), np.zeros((1, 1)), np.array([[w * w]]),
                           np.zeros((1, 1)), dt, np.ones(n + 1), np.ones(1), np.zeros(1),
                           np.zeros(1))
        integ.start(no_force)
        out = [integ.d[0]]
        for _ in range(n):
            integ.step(no_force)
            out.append(integ.d[0])
        errors.append(float(np.max(np.abs(np.array(out) + (1 - np.cos(w * t)) / w**2))))
    assert 3.5 < errors[0] / errors[1] < 4.5


def no_force(u: np.ndarray) -> np.ndarray:
    """A measure callback for a purely numerical model: no experimental force."""
    return np.zeros_like(u)


SINGULAR = """\
[model]
mass = 1.0
stiffness = 1.0
damping = -2.0
[integrator]
type = "central-difference"
dt = 1.0
[excitation]
duration = 1.0
[[experimental]]
dof = 0
port_dof = 0
"""


def test_make_integrator_refuses_what_it_cannot_step() -> None:
    """A singular step matrix (M + dt/2 C = 0 here) or a wrong stiffness estimate is a
    ValueError naming it, not a numpy error from deep inside."""
    model = load_model_text(SINGULAR)
    with pytest.raises(ValueError, match="central-difference: its step matrix is singular"):
        make_integrator(model)
    good = load_model_text(SINGULAR.replace("damping = -2.0", "damping = 0.1"))
    with pytest.raises(ValueError, match=r"k_experimental must be 1 x 1, got \(2, 2\)"):
        make_integrator(good, np.zeros((2, 2)))
    with pytest.raises(ValueError, match="k_experimental must be finite"):
        make_integrator(good, np.array([[np.nan]]))
    with pytest.raises(ValueError, match="unknown integrator 'leapfrog'"):
        amplification("leapfrog", 1.0)
