"""Stability boundaries: ``vcontroller sweep ... --boundary KEY=LO:HI`` (docs/sweeps.md).

For every combination of the other ``--vary`` keys, the value of KEY at which the test turns
unstable, by rehearsals: the two ends of [LO, HI] must disagree (the bracket), then bisection
until the bracket is narrower than ``tol`` times its middle.  A trial counts as unstable when
the verdict says so or when its commands' envelope grows (``growth_per_s`` > 0,
hybrid/sweep.py): near the boundary the response grows too slowly for the growth watch.
The combinations' searches run side by side on the sweep's workers (local processes or a
Dask cluster, hybrid/sweep_workers.py); every trial of one combination has the same station
seed.
"""

from __future__ import annotations

import csv
import io
import math
import os
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vcontroller.hybrid.sweep import Study, _cell
from vcontroller.hybrid.sweep_spec import SpecError, split_key_value

__all__ = ["Boundary", "Search", "find_boundaries", "parse_boundary", "unstable"]

_NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"


@dataclass(frozen=True)
class Boundary:
    """``--boundary KEY=LO:HI`` and ``--tol``."""

    key: str
    lo: float
    hi: float
    tol: float = 0.01


def parse_boundary(text: str, tol: float = 0.01) -> Boundary:
    key, spec = split_key_value(text, "--boundary")
    m = re.fullmatch(rf"\s*({_NUM})\s*:\s*({_NUM})\s*", spec)
    if not m:
        raise SpecError(f"--boundary {key}={spec}: expected LO:HI (two numbers)")
    lo, hi = float(m[1]), float(m[2])
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise SpecError(f"--boundary {key}={spec}: needs finite LO < HI")
    if not 0 < tol < 1:
        raise SpecError(f"--tol {tol:g}: a relative tolerance between 0 and 1")
    return Boundary(key, lo, hi, tol)


def unstable(row: dict[str, Any]) -> bool | None:
    """A trial's side of the boundary (None: the trial failed)."""
    if row.get("status") != "ok":
        return None
    growth = row.get("growth_per_s")
    return row.get("stable") is False or (growth is not None and growth > 0)


@dataclass
class Search:
    """One combination's bracket and bisection."""

    index: int
    values: tuple
    b: Boundary
    lo: float = math.nan
    hi: float = math.nan
    lo_unstable: bool | None = None
    at: dict[float, bool] = field(default_factory=dict)
    status: str = ""
    trials: int = 0

    def next_values(self) -> list[float]:
        """The trials to run next ([] when done)."""
        if self.status:
            return []
        if not self.at:
            return [self.b.lo, self.b.hi]
        if math.isnan(self.lo):
            return []  # the other end's trial is still running
        return [0.5 * (self.lo + self.hi)]

    def note(self, x: float, row: dict[str, Any]) -> None:
        self.trials += 1
        if self.status:
            return  # the search ended (the other end's trial failed)
        side = unstable(row)
        if side is None:
            self.status = f"the trial at {x:g} failed: {row.get('status')}"
            return
        self.at[x] = side
        if len(self.at) < 2 and math.isnan(self.lo):
            return  # the other end is still running
        if math.isnan(self.lo):
            a, b = self.at[self.b.lo], self.at[self.b.hi]
            self.lo, self.hi, self.lo_unstable = self.b.lo, self.b.hi, a
            if a == b:
                self.status = f"{'unstable' if a else 'stable'} over [{self.b.lo:g}, " \
                              f"{self.b.hi:g}]: no boundary there"
                return
        elif side == self.lo_unstable:
            self.lo = x
        else:
            self.hi = x
        mid = 0.5 * (self.lo + self.hi)
        if self.hi - self.lo <= self.b.tol * abs(mid):
            self.status = "ok"

    @property
    def value(self) -> float | None:
        return 0.5 * (self.lo + self.hi) if self.status == "ok" else None


def find_boundaries(study: Study, b: Boundary, out_dir: str | Path, *, jobs: int | None = None,
                    timeout: float | None = None,
                    log: Callable[[str], None] | None = None,
                    dask: str | None = None) -> list[Search]:
    """Every combination's search (on the Dask scheduler at ``dask``, else in local
    processes); writes ``out_dir/boundary.csv``."""
    from vcontroller.hybrid.sweep_workers import open_workers

    keys = [*study.keys, b.key]
    searches = [Search(i, values, b) for i, values in enumerate(study.cases)]

    def task(s: Search, x: float) -> tuple:
        return study.task_for(s.index, keys, (*s.values, x), s.index)

    workers = open_workers(study, task(searches[0], b.lo),
                           min(jobs or os.cpu_count() or 1, 2 * len(searches)), timeout, dask)
    running: set[tuple[int, float]] = set()

    def submit(s: Search, x: float) -> None:
        if (s.index, x) not in running:
            running.add((s.index, x))
            workers.submit((s.index, x), task(s, x))

    try:
        for s in searches:
            for x in s.next_values():
                submit(s, x)
        while workers.pending:
            for (i, x), row in workers.results(0.1):
                running.discard((i, x))
                s = searches[i]
                s.note(x, row)
                if s.status and log is not None:
                    log(_line(s, study, b))
                for nx in s.next_values():
                    submit(s, nx)
        workers.close()
    except BaseException:
        workers.kill()
        raise
    _write(Path(out_dir) / "boundary.csv", study, b, searches)
    return searches


def _line(s: Search, study: Study, b: Boundary) -> str:
    where = ", ".join(f"{k}={_cell(v)}" for k, v in zip(study.keys, s.values, strict=True))
    where = f" at {where}" if where else ""
    if s.status != "ok":
        return f"boundary of {b.key}{where}: {s.status}"
    first = "unstable" if s.lo_unstable else "stable"
    last = "stable" if s.lo_unstable else "unstable"
    return (f"boundary of {b.key}{where}: {s.value:.6g} ({first} at {s.lo:.6g}, {last} at "
            f"{s.hi:.6g}; {s.trials} rehearsals)")


def _write(path: Path, study: Study, b: Boundary, searches: list[Search]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow([*study.keys, "key", "value", "lo", "hi"])
    for s in searches:
        w.writerow([*(_cell(v) for v in s.values), b.key, _cell(s.value),
                    _cell(s.lo if not math.isnan(s.lo) else None),
                    _cell(s.hi if not math.isnan(s.hi) else None)])
    tmp = path.with_suffix(".csv.tmp")
    tmp.write_text(buf.getvalue(), encoding="utf-8")
    os.replace(tmp, path)
