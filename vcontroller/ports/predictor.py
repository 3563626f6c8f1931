"""Predictor-corrector command generation for a hybrid port (docs/methods/predictor-corrector.md).

With ``[[ports]] command = "predictor-corrector"`` the model's steps and the station's ticks are
decoupled as in OpenFresco's predictor-corrector (plant-models.md §5.1): a model step lasts
``substeps`` ticks, and every tick's command comes from the model's targets.

* While the next target has not arrived the command is **extrapolated**: the Lagrange
  polynomial through the last three targets (fewer at the start), at step fractions
  x = i/N of the step after the last target.  Past x = 1 (the step's substeps have run out)
  the command **holds**: the test slows rather than jumps, and the step is a deadline miss.
* When the target arrives after i of N substeps the command is **interpolated** over the
  remaining m = N - i substeps (a late target: m = ceil(N/2)) through it: the Lagrange
  polynomial through the last two targets and the new one, plus a linear blend that starts at
  the present command and vanishes at x = 1, so the command is continuous and equals the
  target exactly at the step's end.  The reply (measured force) is read then, and the next
  step starts.

The generator only works between ticks (``poll``): no threads, nothing blocks.  The fast clock
never extrapolates: it runs ticks only when a client asks (the 1-tick command moves of a
correction), so its steps always start with the target already there.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Sequence

__all__ = ["MIN_SUBSTEPS", "PredictorCorrector", "lagrange", "port_figures", "status_text",
           "summary_lines"]

MIN_SUBSTEPS = 10  # OpenFresco's getNumSubSteps: at least 10 controller steps per model step


def lagrange(xs: Sequence[float], ys: Sequence[Sequence[float]], x: float) -> list[float]:
    """The Lagrange polynomial through (xs[k], ys[k]) at x, per component of the ys."""
    n = len(xs)
    out = [0.0] * len(ys[0])
    for k in range(n):
        w = 1.0
        xk = xs[k]
        for m in range(n):
            if m != k:
                w *= (x - xs[m]) / (xk - xs[m])
        if w:
            yk = ys[k]
            for j in range(len(out)):
                out[j] += w * yk[j]
    return out


class PredictorCorrector:
    """One client's command generator: targets in, a command per tick out (station units).

    ``apply(command)`` moves the channels' commands to ``command`` by the next tick;
    ``feedback()`` reads the displacement feedbacks the tracking error compares with.
    """

    def __init__(self, substeps: int, apply: Callable[[list[float]], None],
                 feedback: Callable[[], list[float]] | None = None,
                 command: Sequence[float] | None = None):
        if substeps < MIN_SUBSTEPS:
            raise ValueError(f"substeps must be at least {MIN_SUBSTEPS}, not {substeps}")
        self.n = substeps
        self.apply = apply
        self.feedback = feedback
        self.targets: deque[tuple[float, ...]] = deque(maxlen=3)
        self.cmd: list[float] | None = list(command) if command is not None else None
        self.step_start = -1  # tick the present step started at (-1: no step yet)
        self.arrived = -1  # tick the present step's target arrived (-1: not yet)
        self.m = 0  # correction substeps of the present step
        self.xc = 0.0  # step fraction the correction starts from
        self.poly: tuple[list[float], list[tuple[float, ...]]] | None = None
        self.offset: list[float] = []
        self.last_tick = -1
        self.issued_tick = -1
        self.reached = -1  # tick the present step's target was commanded at (-1: not yet)
        self.held_mark = -1  # held ticks are counted up to this tick
        self.moved_tick = -1  # the tick the command was last moved at
        # counters (docs/methods/predictor-corrector.md)
        self.steps = 0
        self.deadline_misses = 0
        self.extrapolated = 0
        self.interpolated = 0
        self.held = 0
        self.err_sq = 0.0
        self.err_n = 0
        self.err_peak = 0.0
        self.max_change = 0.0  # largest command change per tick

    # ----- the port's side
    @property
    def busy(self) -> bool:
        """A target is being corrected to: its query waits."""
        return self.arrived >= 0

    def target(self, values: Sequence[float], tick: int) -> None:
        """A new target arrived (before the tick ``tick + 1`` runs)."""
        values = tuple(float(v) for v in values)
        if self.arrived >= 0:  # a trial no query waited for: finish it at once
            self._finish(tick)
        if self.cmd is None:
            self.cmd = list(values)
        if self.step_start < 0:
            self.step_start = tick
        i = tick - self.step_start
        self._count_held(tick)
        if i < self.n:
            self.m = self.n - i
        else:
            self.deadline_misses += 1
            self.m = math.ceil(self.n / 2)
        self.xc = 1.0 - self.m / self.n
        known = list(self.targets)[-2:]
        xs = [float(k - len(known) + 1) for k in range(len(known))] + [1.0]
        ys = [*known, values]
        p_xc = lagrange(xs, ys, self.xc)
        self.poly = (xs, ys)
        self.offset = [c - p for c, p in zip(self.cmd, p_xc, strict=True)]
        self.targets.append(values)
        self.arrived = tick
        self.reached = -1
        self.issued_tick = -1

    def _count_held(self, tick: int) -> None:
        """Add the ticks run on hold (past the step's substeps) up to ``tick``."""
        start = max(self.held_mark, self.step_start + self.n)
        if tick > start:
            self.held += tick - start
            self.held_mark = tick

    def done(self, tick: int) -> bool:
        """Whether the present step's correction has reached its target (the reply may go)."""
        if self.arrived < 0:
            return True
        if 0 <= self.reached < tick:  # the target was commanded, and a tick ran on it
            self._finish(tick)
            return True
        return False

    def _finish(self, tick: int) -> None:
        self.steps += 1
        self.held_mark = -1
        self.arrived = -1
        self.step_start = tick
        self.issued_tick = tick  # nothing more at this tick: the command is at the target

    def poll(self, tick: int, running: bool = True) -> None:
        """Between ticks: the command for tick ``tick + 1``; counts what the last ticks did."""
        last, self.last_tick = self.last_tick, tick
        if self.step_start < 0:
            return
        if last >= 0 and tick > last:
            if not running:  # a program hold: the step's clock stops with the ramps
                self.step_start += tick - last
                if self.arrived >= 0:
                    self.arrived += tick - last
                return
            if self.feedback is not None and self.cmd is not None:
                for c, f in zip(self.cmd, self.feedback(), strict=False):
                    e = abs(c - f)
                    self.err_sq += e * e
                    self.err_n += 1
                    if e > self.err_peak:
                        self.err_peak = e
        if not running or tick == self.issued_tick:
            return
        if self.arrived >= 0:
            if self.reached >= 0:
                return
            j = min(tick - self.arrived + 1, self.m)  # ticks the loop caught up are skipped
            x = self.xc + j / self.n
            xs, ys = self.poly  # type: ignore[misc]
            blend = (1.0 - x) / (1.0 - self.xc)
            value = [p + o * blend for p, o in zip(lagrange(xs, ys, x), self.offset,
                                                   strict=True)]
            if j == self.m:
                value = list(ys[-1])  # exactly the target at the step's end
                self.reached = tick
            self.interpolated += 1
        else:
            if tick == self.step_start:  # the fast clock: no time passes while the model works
                return
            i = tick - self.step_start + 1
            if i > self.n:
                self._count_held(tick)
                self.issued_tick = self.moved_tick = tick  # held: a move of zero
                return
            known = list(self.targets)
            xs = [float(k - len(known) + 1) for k in range(len(known))]
            value = lagrange(xs, known, i / self.n)
            self.extrapolated += 1
        self._issue(value, tick)

    def _issue(self, value: list[float], tick: int) -> None:
        if self.cmd is not None:  # per tick since the last move: a late loop that catches up
            # runs several ticks on one command (its late ticks are in the run summary)
            ticks = max(1, tick - self.moved_tick) if self.moved_tick >= 0 else 1
            change = max(abs(a - b) for a, b in zip(value, self.cmd, strict=True)) / ticks
            if change > self.max_change:
                self.max_change = change
        self.cmd = value
        self.issued_tick = self.moved_tick = tick
        self.apply(value)

    def stop(self) -> None:
        """The client is gone: no more steps, the command holds where it is."""
        if self.arrived >= 0:
            self._finish(self.last_tick)
        self.step_start = -1

    def figures(self) -> dict:
        """The counters, as the run summary reports them."""
        rms = math.sqrt(self.err_sq / self.err_n) if self.err_n else 0.0
        return {"substeps": self.n, "steps": self.steps, "deadline_misses": self.deadline_misses,
                "extrapolated_substeps": self.extrapolated,
                "interpolated_substeps": self.interpolated, "held_ticks": self.held,
                "tracking_error_rms": rms, "tracking_error_peak": self.err_peak,
                "max_command_change": self.max_change}


def _merge(gens: Sequence[PredictorCorrector]) -> dict:
    out = {"substeps": gens[0].n, "steps": 0, "deadline_misses": 0, "extrapolated_substeps": 0,
           "interpolated_substeps": 0, "held_ticks": 0}
    sq = n = 0.0
    peak = change = 0.0
    for g in gens:
        f = g.figures()
        for k in ("steps", "deadline_misses", "extrapolated_substeps", "interpolated_substeps",
                  "held_ticks"):
            out[k] += f[k]
        sq += g.err_sq
        n += g.err_n
        peak = max(peak, g.err_peak)
        change = max(change, g.max_change)
    out["tracking_error_rms"] = math.sqrt(sq / n) if n else 0.0
    out["tracking_error_peak"] = peak
    out["max_command_change"] = change
    return out


def port_figures(ports: Sequence) -> list[dict]:
    """Per predictor-corrector port: its label and the counters of every client it served."""
    out = []
    for p in ports:
        gens = getattr(p, "generators", None)
        if gens is None:
            continue
        fig = _merge(gens) if gens else {"substeps": p.substeps, "steps": 0}
        out.append({"port": p.label, **fig})
    return out


def summary_lines(figures: Sequence[dict], rate: float) -> list[str]:
    """The run summary's lines (human), one per predictor-corrector port."""
    lines = []
    for f in figures:
        if not f.get("steps"):
            lines.append(f"  {f['port']}: predictor-corrector, {f['substeps']} substeps a step, "
                         "no steps")
            continue
        lines.append(
            f"  {f['port']}: predictor-corrector, {f['substeps']} substeps a step: "
            f"{f['steps']} steps, {f['deadline_misses']} deadline misses, "
            f"{f['extrapolated_substeps']} extrapolated and {f['interpolated_substeps']} "
            f"interpolated substeps, held {f['held_ticks']} ticks "
            f"({f['held_ticks'] / rate:.3f} s); tracking error rms "
            f"{f['tracking_error_rms']:.4g} peak {f['tracking_error_peak']:.4g}")
    return lines


def status_text(ports: Sequence) -> str:
    """The status line's part: misses, extrapolated/interpolated substeps, held ticks."""
    parts = []
    for f in port_figures(ports):
        if f.get("steps"):
            parts.append(f"pc miss {f['deadline_misses']} ext {f['extrapolated_substeps']} "
                         f"int {f['interpolated_substeps']} held {f['held_ticks']} "
                         f"err {f['tracking_error_rms']:.3g}")
    return "  ".join(parts)
