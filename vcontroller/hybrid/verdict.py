"""The stability verdict of a rehearsal, decided online (docs/rehearsal.md, "The verdict").

Three signs of an unstable hybrid test, each with the model time it was first seen:

* a **growing oscillation**: the station loop's own growth watch (vcontroller.loop.watch,
  the one ``vcontroller run`` logs with) on the control channels the experimental DOFs
  drive: a delay-induced instability shows as a tracking error swinging wider and wider;
* a **step oscillation**: a DOF's trials reversing every one or two model steps, swing
  after swing, each above a floor of its channel's full scale (``StepWatch``): the
  numerical integration itself has grown unstable (a stiffness the measured force shows
  beyond what the integrator and step can follow) and the loop holds it there, while the
  actuators follow the trials, so the tracking error does not grow;
* **divergence**: a trial or a measured force that is not finite, or a trial beyond the
  full scale of its channel's feedback (the station would refuse it);
* a **limit trip**: any limit detector tripping (an "indicate" one too: the benchmark
  station's actuator-capacity detector says the force pinned at its saturation);
* the **station acting**: a limit whose action stops or holds the test, an interlock, or
  the program held or stopped, so that the trial's ramp cannot finish: the rehearsal stops
  there, as an operator would.

A test that is merely inaccurate (large J's, a tracking error that does not grow) is
stable.  The rehearsal goes on after a growing oscillation is seen (its J's are of the
whole run) and stops at divergence or when the station acts.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

__all__ = ["STEP_FLOOR", "STEP_SWINGS", "StepWatch", "Verdict"]

STEP_FLOOR = 1e-4  # a step swing counts from this fraction of the DOF's full-scale bound
STEP_SWINGS = 16  # successive short swings that make a step oscillation
STEP_SHORT = 2  # a short swing lasts at most this many model steps (a period of <= 4)


@dataclass
class StepWatch:
    """Step oscillations of each DOF's trial, one call per model step (docs/rehearsal.md).

    A swing is the trial's travel between two reversals.  A stable mode that the explicit
    integrators integrate faithfully takes several steps per half period (central difference
    at omega dt = 0.4, the MAST model's stiffest mode, takes 8); a response that reverses
    every one or two steps is at the integrator's highest frequency, where nothing but the
    hybrid loop itself can sustain it.  ``floors`` (one per DOF, inf: not watched) keeps
    sensor noise out: it is a fraction ``STEP_FLOOR`` of the DOF's trial bound.
    """

    floors: Sequence[float]
    swings: int = STEP_SWINGS
    last: list[float] = field(default_factory=list)
    direction: list[int] = field(default_factory=list)
    pivot: list[float] = field(default_factory=list)
    since: list[int] = field(default_factory=list)  # steps since the last reversal
    count: list[int] = field(default_factory=list)  # successive short swings above the floor

    def __post_init__(self) -> None:
        n = len(self.floors)
        self.last, self.pivot = [math.nan] * n, [math.nan] * n
        self.direction, self.since, self.count = [0] * n, [0] * n, [0] * n

    def step(self, trial: Sequence[float]) -> list[int]:
        """The DOFs (indices) whose run of short swings reached ``swings`` at this step."""
        hit = []
        for j, (x, floor) in enumerate(zip(trial, self.floors, strict=True)):
            prev = self.last[j]
            self.last[j] = x
            if not (floor < math.inf and x == x and prev == prev) or x == prev:
                continue
            d = 1 if x > prev else -1
            self.since[j] += 1
            if d != self.direction[j]:
                if self.direction[j] and self.pivot[j] == self.pivot[j]:
                    short = self.since[j] - 1 <= STEP_SHORT
                    if short and abs(prev - self.pivot[j]) >= floor:
                        self.count[j] += 1
                        if self.count[j] == self.swings:
                            hit.append(j)
                    else:
                        self.count[j] = 0
                self.direction[j], self.pivot[j], self.since[j] = d, prev, 1
        return hit


@dataclass
class Verdict:
    """What the rehearsal found; ``note_*`` are called as it runs, first sign first.

    ``channels`` are the control channels of the experimental DOFs, in DOF order, and
    ``names`` the names the summary gives those DOFs (their channels' names).
    """

    channels: Sequence[str]
    stable: bool = True
    onset_s: float | None = None
    reason: str = ""
    unstable_dofs: list[str] = field(default_factory=list)
    signs: list[str] = field(default_factory=list)  # every sign seen, in order
    stop: bool = False  # the rehearsal must end now
    steps: StepWatch | None = None  # set by ``watch_steps``

    def watch_steps(self, bounds: Sequence[float]) -> None:
        """Watch the trials for step oscillations; ``bounds``: each DOF's trial bound (a
        non-finite or huge one, a channel without a full scale: not watched)."""
        self.steps = StepWatch([STEP_FLOOR * b if 0.0 < b < math.inf else math.inf
                                for b in bounds])

    def note_step(self, t: float, trial: Sequence[float]) -> None:
        """One model step's trials (experimental DOFs, in order)."""
        if self.steps is None:
            return
        hit = [self.channels[j] for j in self.steps.step(trial)]
        new = [c for c in hit if c not in self.unstable_dofs]
        if new:
            which = ", ".join(f'"{c}"' for c in new)
            self.unstable(t, f"step oscillation: the trial of {which} reverses every one or "
                          f"two model steps for {self.steps.swings} swings (the numerical "
                          "integration is unstable against the measured force)", new)

    def unstable(self, t: float, sign: str, dofs: Sequence[str]) -> None:
        if self.stable:
            self.stable = False
            self.onset_s = t
            self.reason = sign
        self.signs.append(f"t = {t:.4f} s: {sign}")
        for d in dofs:
            if d not in self.unstable_dofs:
                self.unstable_dofs.append(d)

    def note_growth(self, t: float, watch) -> bool:
        """The growth watch logged a growing oscillation on one of our channels."""
        grew = [c.name for c in watch.channels if c.episodes and c.name in self.channels]
        new = [c for c in grew if c not in self.unstable_dofs]
        if not new:
            return False
        self.unstable(t, "growing oscillation of the tracking error on "
                       + ", ".join(f'"{c}"' for c in new), new)
        return True

    def check_trial(self, t: float, trial: Sequence[float], bounds: Sequence[float]) -> bool:
        """False (and the rehearsal stops) when a trial is not finite or beyond its bound."""
        for name, x, b in zip(self.channels, trial, bounds, strict=True):
            if not -b <= x <= b:  # NaN fails too
                what = "not finite" if not math.isfinite(x) else f"beyond the bound {b:g}"
                self.unstable(t, f'diverged: trial {x:g} for "{name}" is {what}', [name])
                self.stop = True
        return not self.stop

    def check_force(self, t: float, force: Sequence[float]) -> bool:
        """False (and the rehearsal stops) when a measured force is not finite."""
        for name, f in zip(self.channels, force, strict=True):
            if not math.isfinite(f):
                self.unstable(t, f'diverged: measured force of "{name}" is not finite', [name])
                self.stop = True
        return not self.stop

    def note_trips(self, t: float, trips: Sequence[str], dofs: Sequence[str]) -> None:
        """Limit detectors tripped (``trips``: their descriptions); ``dofs``: the DOFs they
        concern."""
        self.unstable(t, "limit tripped: " + "; ".join(trips), dofs)

    def station_stopped(self, t: float, why: str) -> None:
        """The station stopped or held the test (limit action, interlock, program state)."""
        self.unstable(t, why, [])
        self.stop = True

    def summary(self) -> dict:
        return {"stable": self.stable, "onset_s": self.onset_s, "unstable_dofs":
                list(self.unstable_dofs), "instability": self.reason or None}
