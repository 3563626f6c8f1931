"""The predictor-corrector's algebra (vcontroller.ports.predictor), tick by tick.

The generator is driven as the port drives it: ``target`` when a trial arrives, ``poll``
between ticks, ``done`` when the query asks; its commands are collected per tick.
"""

from __future__ import annotations

import itertools
import math

import pytest

from vcontroller.ports.predictor import MIN_SUBSTEPS, PredictorCorrector, lagrange

N = 16


class Rig:
    """The ticks: what the generator commanded for each tick, and the tick count."""

    def __init__(self, n: int = N) -> None:
        self.tick = 0
        self.cmd = [0.0]
        self.history: list[float] = []
        self.gen = PredictorCorrector(n, self.apply, lambda: list(self.cmd), [0.0])

    def apply(self, value: list[float]) -> None:
        self.cmd = list(value)

    def run(self, ticks: int) -> None:
        for _ in range(ticks):
            self.gen.poll(self.tick)
            self.tick += 1
            self.history.append(self.cmd[0])

    def step(self, target: float, wait: int = 0) -> int:
        """``wait`` ticks of the model computing, then the target; ticks until the reply."""
        self.run(wait)
        self.gen.target([target], self.tick)
        ticks = 0
        while not self.gen.done(self.tick):
            self.run(1)
            ticks += 1
            assert ticks < 10 * N
        self.gen.poll(self.tick)
        return ticks


def quadratic(x: float) -> float:
    return 2.0 + 3.0 * x - 0.7 * x * x


def test_lagrange_through_its_points() -> None:
    xs = [-1.0, 0.0, 1.0]
    ys = [(quadratic(x), -quadratic(x)) for x in xs]
    for x in (-1.0, 0.25, 0.5, 1.0, 1.75):
        got = lagrange(xs, ys, x)
        assert got[0] == pytest.approx(quadratic(x), rel=1e-12)
        assert got[1] == pytest.approx(-quadratic(x), rel=1e-12)


def test_extrapolation_exact_for_a_quadratic() -> None:
    """Three targets on a quadratic: the predicted commands lie on it (order 2)."""
    rig = Rig()
    for k in range(3):
        rig.step(quadratic(k))
    start = len(rig.history)
    rig.run(N)  # the model is slow: N substeps of prediction
    predicted = rig.history[start:]
    # substep 1 (the tick right after the reply) holds the target; then i/N for i = 2..N
    for i, value in enumerate(predicted[1:], start=2):
        assert value == pytest.approx(quadratic(2 + i / N), rel=1e-12)
    assert rig.gen.extrapolated == N - 1


def test_interpolation_reaches_the_target_exactly_at_the_steps_end() -> None:
    rig = Rig()
    for k in range(3):
        rig.step(quadratic(k))
    for wait in (0, 3, N // 2, N - 1):
        rig.run(wait)
        before = len(rig.history)
        target = quadratic(3) + 0.4  # off the extrapolated curve: a real correction
        ticks = rig.step(target)
        assert ticks == N - wait  # the step keeps its N substeps
        assert rig.history[-1] == target  # exactly, not to a tolerance
        assert len(rig.history) - before == N - wait
        rig.gen.targets.clear()  # the next round starts from this target alone
        rig.gen.targets.append((target,))


def test_on_a_quadratic_the_correction_stays_on_it() -> None:
    """Prediction exact -> the corrector's blend is zero and the path is the polynomial."""
    rig = Rig()
    for k in range(3):
        rig.step(quadratic(k))
    rig.run(5)
    start = len(rig.history)
    rig.step(quadratic(3))
    for j, value in enumerate(rig.history[start:], start=1):
        x = (5 + j) / N
        assert value == pytest.approx(quadratic(2 + x), rel=1e-12)
    assert rig.gen.deadline_misses == 0


def test_a_late_target_holds_then_corrects_without_a_jump() -> None:
    rig = Rig()
    for k in range(3):
        rig.step(quadratic(k))
    start = len(rig.history)
    rig.step(quadratic(3), wait=3 * N)  # three steps late
    path = rig.history[start:]
    assert rig.gen.deadline_misses == 1
    assert rig.gen.held == 3 * N - N  # past the step's N substeps the command holds
    held = path[N:3 * N]
    assert len(set(held)) == 1
    assert held[0] == pytest.approx(quadratic(3), rel=1e-12)  # the prediction's end
    assert path[-1] == quadratic(3)
    assert len(path) - 3 * N == math.ceil(N / 2)  # a late correction: half a step
    steps = [abs(b - a) for a, b in itertools.pairwise(path)]
    per_tick = max(abs(quadratic(k + 1) - quadratic(k)) for k in range(3)) / N
    assert max(steps) <= 2 * per_tick


def test_fewer_than_ten_substeps_refused() -> None:
    with pytest.raises(ValueError, match="at least 10"):
        PredictorCorrector(MIN_SUBSTEPS - 1, lambda v: None)


def test_on_the_ideal_station_each_reply_is_at_its_target() -> None:
    """Fast clock, a genericClient over a real socket: every step ends exactly on its target
    (the ideal station's force is K x displacement, K = 1), N interpolated substeps a step."""
    from hybrid_helpers import IDEAL, GcClient, Station

    with Station(IDEAL, sets=['ports[0].command="predictor-corrector"',
                              "ports[0].substeps=12"]) as st:
        client = GcClient(st.port, 1)
        for k in range(40):
            target = quadratic(k / 10)
            assert client.force([target]) == [target]
        client.die()
        client.close()
    summary = "\n".join(st.log_lines())
    assert "predictor-corrector, 12 substeps a step: 40 steps, 0 deadline misses, 0 " \
           "extrapolated and 480 interpolated substeps, held 0 ticks" in summary
