"""``Integrator.stepper`` is ``Integrator.step`` to the bit (docs/rehearsal.md, "In process,
over TCP").

A rehearsal steps its model with ``stepper`` (scalar stores around the same matrix-vector
product); a Python genericClient over TCP steps the same model with ``step``.  Both are the
project's own float64 arithmetic on the same numbers, so they must agree exactly: every
scheme, one and several experimental DOFs (in and out of the model's order), with and
without ground motion, past the end of the record, with a nonlinear measured force.
"""

from __future__ import annotations

import numpy as np
import pytest

from vcontroller.hybrid.integrators import INTEGRATOR_TYPES, Integrator

N = 4
MASS = np.diag([2.0, 1.5, 1.0, 0.5])
STIFF = np.array([[300.0, -120.0, 0.0, 0.0], [-120.0, 260.0, -140.0, 0.0],
                  [0.0, -140.0, 240.0, -100.0], [0.0, 0.0, -100.0, 100.0]])
DAMP = 0.02 * MASS + 0.001 * STIFF
DT = 0.01
STEPS = 400


def spring(u: np.ndarray, dofs: list[int]) -> np.ndarray:
    """A hardening spring at ``dofs`` (the measured force is not linear in the trial)."""
    f = np.zeros(N)
    for j, i in enumerate(dofs):
        f[i] = (80.0 + 10.0 * j) * u[i] + 5.0 * u[i] ** 3
    return f


def make(kind: str, dofs: list[int], motion: bool) -> Integrator:
    ke = np.zeros((N, N))
    for j, i in enumerate(dofs):
        ke[i, i] = 80.0 + 10.0 * j
    accel = 3.0 * np.sin(np.arange(STEPS // 2) * DT * 7.0) if motion else None
    return Integrator(kind, MASS, DAMP, STIFF, ke, DT, accel, np.ones(N),
                      np.array([0.1, -0.2, 0.3, 0.0]), np.array([0.0, 1.0, 0.0, -0.5]),
                      alpha=0.8, rho_inf=0.6)


@pytest.mark.parametrize("motion", [False, True])
@pytest.mark.parametrize("dofs", [[0], [2], [3, 1], [0, 1, 2]])
@pytest.mark.parametrize("kind", [k for k in INTEGRATOR_TYPES if k != "newmark"])
def test_stepper_equals_step_bit_for_bit(kind: str, dofs: list[int], motion: bool) -> None:
    plain, fast = make(kind, dofs, motion), make(kind, dofs, motion)
    seen_plain: list[tuple[float, ...]] = []
    seen_fast: list[tuple[float, ...]] = []

    def measure(u: np.ndarray) -> np.ndarray:
        s = plain.s
        seen_plain.append(tuple(float(x) for x in (*u[dofs], *s[N:2 * N][dofs],
                                                     *s[2 * N:3 * N][dofs])))
        return spring(u, dofs)

    def measure_at(values: tuple[float, ...]) -> list[float]:
        seen_fast.append(values)
        u = np.zeros(N)
        u[dofs] = values[:len(dofs)]
        return spring(u, dofs)[dofs].tolist()

    plain.start(lambda u: spring(u, dofs))
    fast.start(lambda u: spring(u, dofs))
    step = fast.stepper(dofs, measure_at)
    assert step is not None
    for _ in range(STEPS):
        plain.step(measure)
        state = step()
        assert np.array_equal(np.array(state[:N]), plain.d)
    assert seen_fast == seen_plain  # the same trials, velocities and accelerations
    assert np.array_equal(fast.s, plain.s) and np.array_equal(fast.trial, plain.trial)
    assert np.array_equal(fast.force, plain.force)
    assert fast.step_count == plain.step_count == STEPS and fast.t == plain.t
    assert np.max(np.abs(plain.d)) > 1e-3  # it moved


def test_newmark_has_no_stepper() -> None:
    """Its passes per step go through ``step``."""
    assert make("newmark", [0], False).stepper([0], lambda values: [0.0]) is None
