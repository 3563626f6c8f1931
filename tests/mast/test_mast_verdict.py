"""The verdict's step oscillation (docs/rehearsal.md, "The verdict"): a DOF's trials reversing
every one or two model steps, swing after swing, above a floor of its full scale, is the
numerical integration gone unstable; a smooth response, however large or fast-growing, and
sensor noise under the floor are not."""

from __future__ import annotations

import math

import numpy as np

from vcontroller.hybrid.verdict import STEP_FLOOR, STEP_SWINGS, StepWatch, Verdict

BOUND = 0.1  # rad: the MAST's RX full scale


def run(watch: StepWatch, trials: np.ndarray) -> list[tuple[int, int]]:
    """(step, DOF) of every hit."""
    return [(n, j) for n, row in enumerate(trials) for j in watch.step(list(row))]


def test_alternating_growth_is_a_step_oscillation() -> None:
    """The MAST's start at friction.level=1: RX alternating in sign and growing about three
    times a step from 1e-7 rad, then held at a few 1e-5 rad by the friction's sliding: hit
    once, at the 16th short swing above the floor (1e-5 rad), not before."""
    amp = np.minimum(1e-7 * 3.0 ** np.arange(60), 3e-5)
    x = amp * (-1.0) ** np.arange(60)
    w = StepWatch([STEP_FLOOR * BOUND])
    hits = run(w, x[:, None])
    above = int(np.argmax(amp >= STEP_FLOOR * BOUND / 2))  # the first swing >= the floor
    assert len(hits) == 1 and hits[0][1] == 0
    assert above + STEP_SWINGS - 1 <= hits[0][0] <= above + STEP_SWINGS + 2, (hits, above)


def test_period_three_chatter_counts_too() -> None:
    """A ++- pattern (reversals one and two steps apart) is as much the integrator's highest
    frequency as a clean alternation."""
    x = np.cumsum(np.tile([3e-5, 3e-5, -6e-5], 40))
    assert run(StepWatch([STEP_FLOOR * BOUND]), x[:, None])


def test_a_smooth_response_is_not_one() -> None:
    """An earthquake response growing fast (its swings double every half period) at 1 Hz with
    dt = 0.005 (100 steps a half period), and a lightly damped 12.9 Hz mode at omega dt = 0.4
    (8 steps a half period, the MAST model's stiffest): never a step oscillation, even
    far above the floor."""
    t = np.arange(600) * 0.005
    quake = 0.05 * np.exp(1.4 * t) * np.sin(2 * math.pi * t)
    mode = 1e-2 * np.sin(2 * math.pi * 12.9 * t)
    w = StepWatch([STEP_FLOOR * BOUND] * 2)
    assert run(w, np.column_stack([quake, mode])) == []


def test_noise_under_the_floor_is_not_one() -> None:
    """Sensor noise on a still DOF reverses at half the steps, at 1e-6 rad (the LVDTs' 5 um
    on a 2 m arm, more than the frictionless MAST's RZ shows): under the floor."""
    rng = np.random.default_rng(1)
    x = 1e-6 * rng.standard_normal(2000)
    assert run(StepWatch([STEP_FLOOR * BOUND]), x[:, None]) == []


def test_verdict_names_the_dof_and_a_dof_without_full_scale_is_not_watched() -> None:
    """The verdict takes the DOF's name into ``unstable_dofs`` once, with the step's model time
    as the onset; a DOF whose channel has no full scale (an infinite bound) is not watched."""
    v = Verdict(["X", "RX"])
    v.watch_steps([math.inf, BOUND])
    x = 3e-5 * (-1.0) ** np.arange(100)
    for n, xn in enumerate(x):
        v.note_step(n * 0.005, [float(xn), float(xn)])
    assert not v.stable and v.unstable_dofs == ["RX"], v.summary()
    assert v.reason.startswith('step oscillation: the trial of "RX"')
    assert 0.0 < v.onset_s < 0.2 and len(v.signs) == 1
