"""The stability verdict of a rehearsal, decided online (docs/rehearsal.md, "The verdict").

Three signs of an unstable hybrid test, each with the model time it was first seen:

* a **growing oscillation**: the station loop's own growth watch (vcontroller.loop.watch,
  the one ``vcontroller run`` logs with) on the control channels the experimental DOFs
  drive: a delay-induced instability shows as a tracking error swinging wider and wider;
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

__all__ = ["Verdict"]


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
