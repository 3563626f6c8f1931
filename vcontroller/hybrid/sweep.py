"""What-if sweeps: many rehearsals of one station and model, in parallel (docs/sweeps.md).

Each case is a full in-process rehearsal (hybrid/rehearsal.py) in the fast clock with the
case's values as ``--set`` overrides of the station and the model file, run by a worker
(hybrid/sweep_workers.py): a local process (forkserver, else spawn: no state shared with
this process) or, with ``--dask``, a worker of a Dask cluster.  A finished case is appended
to ``results.csv`` at once, one complete line in one ``os.write`` and fsynced, so an
interrupted sweep continues with the same command: the cases already written are not run
again and a partial last line is dropped.  Every case's station seed is fixed by its index
and ``--seed``, so the final (sorted) ``results.csv`` is the one an uninterrupted sweep
writes, its timing columns ``wall_s``/``cpu_s`` aside, wherever its cases ran.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import os
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vcontroller.hybrid.sweep_spec import (
    MODEL_PREFIX,
    SpecError,
    Vary,
    case_overrides,
    case_table,
    parse_vary,
)
from vcontroller.text import toml_value

__all__ = ["METRICS", "Study", "SweepError", "case_seed", "envelope_growth", "flatten_summary",
           "load_study", "one_line", "row_unstable",
           "run_case", "run_sweep", "write_plots"]

# results.csv's metric columns: the scalar entries of the rehearsal's summary
# (docs/rehearsal.md "The summary"); nested ones flattened with "_"
METRICS = ("stable", "onset_s", "instability", "J1", "J2", "J3", "J4", "J5", "J6", "J7", "J8",
           "J9", "fei_amplitude", "fei_frequency_hz", "fei_phase_rad", "fei_delay_ms",
           "peak_force", "rms_error", "peak_error", "energy_error_J", "energy_error_percent",
           "limit_trips", "late_ticks", "steps", "steps_done", "stopped_by", "exit_status",
           "growth_per_s", "wall_s", "cpu_s")
TIMING = ("wall_s", "cpu_s")  # the only columns that differ between two runs


class SweepError(ValueError):
    """Bad input or a study that does not match DIR's (exit status 1)."""


@dataclass
class Study:
    """A sweep's definition: what sweep.json holds and a resumed sweep must match."""

    station: str
    model: str
    sets: list[str]
    varies: list[Vary]
    design: str = "grid"
    samples: int | None = None
    seed: int = 0
    cases: list[tuple[Any, ...]] = field(default_factory=list)

    @property
    def keys(self) -> list[str]:
        return [v.key for v in self.varies]

    @property
    def columns(self) -> list[str]:
        return ["case", *self.keys, *METRICS, "status"]

    def definition(self) -> dict:
        return {
            "station": self.station, "station_sha256": _sha256(self.station),
            "model": self.model, "model_sha256": _sha256(self.model),
            "sets": list(self.sets),
            "vary": [{"key": v.key, "spec": v.spec} for v in self.varies],
            "design": self.design, "samples": self.samples, "seed": self.seed,
            "cases": [list(c) for c in self.cases],
        }

    def task(self, case: int) -> tuple:
        """What a worker needs to run one case (plain data: it is pickled)."""
        return self.task_for(case, self.keys, self.cases[case], case)

    def task_for(self, case: int, keys: list[str], values: tuple, seed_index: int) -> tuple:
        """A task with any values (a boundary search's trial): seeded by ``seed_index``."""
        st_sets, mo_sets = case_overrides(keys, values)
        fixed_st = [s for s in self.sets if not s.startswith(MODEL_PREFIX)]
        fixed_mo = [s[len(MODEL_PREFIX):] for s in self.sets if s.startswith(MODEL_PREFIX)]
        seeded = "station.seed" in keys or any(
            s.split("=", 1)[0].strip() == "station.seed" for s in fixed_st)
        seed = None if seeded else case_seed(self.seed, seed_index)
        return (case, self.station, fixed_st + st_sets, self.model, fixed_mo + mo_sets, seed)


def _sha256(path: str) -> str | None:
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError:
        return None


def case_seed(seed: int, case: int) -> int:
    """The station's noise seed of a case: fixed by the sweep's seed and the case index."""
    import numpy as np

    return int(np.random.SeedSequence([seed, case]).generate_state(1)[0] & 0x7FFFFFFF)


def load_study(station: str, model: str, sets: Sequence[str], vary: Sequence[str],
               design: str = "grid", samples: int | None = None, seed: int = 0,
               boundary: bool = False) -> Study:
    """Read the --vary specs and make the case table (SpecError naming the key); a boundary
    search may vary nothing else (one combination)."""
    if not vary and not boundary:
        raise SpecError("give at least one --vary KEY=SPEC")
    varies = [parse_vary(v) for v in vary]
    cases = case_table(varies, design, samples, seed)
    return Study(station, model, list(sets), varies, design, samples, seed, cases)


def validate(study: Study, task: tuple | None = None,
             log: Callable[[str], None] | None = None) -> None:
    """Build the station and the model once with the first case's values (or ``task``'s):
    an unknown key or a bad value is found before any case runs (SweepError)."""
    from vcontroller.api import Station, StationBuildError, StationConfigError
    from vcontroller.hybrid.model import ModelError, load_model

    _, st_sets, model, mo_sets, seed = (task or study.task(0))[1:]
    problems = []
    try:
        load_model(model, mo_sets)
    except ModelError as exc:
        problems.append(str(exc))
    try:
        Station.from_file(study.station, st_sets, seed, log=log or (lambda line: None),
                          startup=False)
    except StationConfigError as exc:
        problems += exc.problems
    except StationBuildError as exc:
        problems += [p for p in exc.problems if not p.endswith("has errors")]
        if exc.rendered:
            problems.insert(0, exc.rendered)
    if problems:
        raise SweepError("\n".join(problems))


# ------------------------------------------------------------------ the worker's side
def flatten_summary(summary: dict) -> dict[str, Any]:
    """The summary's scalar metrics under METRICS' names."""
    out = {k: summary.get(k) for k in METRICS}
    for name, value in (summary.get("fei") or {}).items():
        if f"fei_{name}" in out:
            out[f"fei_{name}"] = value
    energy = summary.get("energy_error") or {}
    out["energy_error_J"] = energy.get("error_J")
    out["energy_error_percent"] = energy.get("percent")
    return out


def envelope_growth(t: Any, x: Any) -> float | None:
    """ln(peak of the last quarter / peak of the second) per second of the commands: > 0
    when the response grows.  The verdict's growth watch needs 20 % a half cycle; a loop
    just past its stability boundary grows far slower (docs/sweeps.md "Boundaries")."""
    import numpy as np

    n = len(t)
    if n < 8:
        return None
    mag = np.max(np.abs(np.asarray(x, dtype=float)), axis=1) if np.ndim(x) == 2 else np.abs(x)
    a, b = float(np.max(mag[n // 4: n // 2])), float(np.max(mag[3 * n // 4:]))
    if not (a > 0 and math.isfinite(a) and math.isfinite(b)):
        return None
    span = float(t[3 * n // 4] - t[n // 4])
    return math.log(b / a) / span if b > 0 and span > 0 else None


def one_line(text: str) -> str:
    """An error as a results.csv status: one line, at most 500 characters."""
    return " ".join(text.split())[:500]


def run_case(task: tuple) -> dict[str, Any]:
    """One case, in a worker: build the station and the model, rehearse, flatten.

    Any exception becomes the case's status; ``timings`` says where the time went.
    """
    case, station_path, st_sets, model_path, mo_sets, seed = task
    t0 = time.perf_counter()
    timings: dict[str, float] = {}
    try:
        from vcontroller.api import Station, StationBuildError, StationConfigError
        from vcontroller.hybrid.model import load_model
        from vcontroller.hybrid.rehearsal import rehearse

        timings["import_s"] = time.perf_counter() - t0
        t1 = time.perf_counter()
        try:
            model = load_model(model_path, mo_sets)
            station = Station.from_file(station_path, st_sets, seed, log=lambda line: None,
                                        startup=False)
        except (StationConfigError, StationBuildError) as exc:
            raise ValueError("; ".join(p for p in exc.problems
                                       if not p.endswith("has errors"))) from None
        station.startup()
        t2 = time.perf_counter()
        timings["build_s"] = t2 - t1
        result = rehearse(station, model, clock="fast")
        timings["rehearsal_s"] = time.perf_counter() - t2
        row = flatten_summary(result.summary)
        row["growth_per_s"] = envelope_growth(result.history["time"], result.history["command"])
        row["status"] = "ok"
    except Exception as exc:  # a failed case never stops the sweep: its status says why
        row = {k: None for k in METRICS}
        row["status"] = one_line(f"error: {type(exc).__name__}: {exc}")
    row["case"] = case
    row["timings"] = timings
    return row


# ------------------------------------------------------------------ results.csv
def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else toml_value(value)
    if isinstance(value, int | str):
        return str(value)
    return toml_value(value)


def _csv_line(cells: Sequence[str]) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow(cells)
    return buf.getvalue()


def _row_line(study: Study, row: dict[str, Any]) -> str:
    values = study.cases[row["case"]]
    cells = [str(row["case"]), *(_cell(v) for v in values),
             *(_cell(row.get(k)) for k in METRICS), _cell(row["status"])]
    return _csv_line(cells)


def _append(fd: int, line: str) -> None:
    """One complete line in one write, on disk before the next case is counted."""
    data = line.encode("utf-8")
    n = os.write(fd, data)
    if n != len(data):  # a short write to a regular file: disk full
        raise OSError(28, "short write to results.csv (disk full?)")
    os.fsync(fd)


def _read_done(path: Path, header: str) -> dict[int, str]:
    """Case -> its line, of a results.csv from an earlier run (a partial last line is cut)."""
    data = path.read_bytes()
    end = data.rfind(b"\n") + 1
    if end != len(data):
        with open(path, "r+b") as f:  # the line a kill cut short: drop it
            f.truncate(end)
        data = data[:end]
    lines = data.decode("utf-8").splitlines(keepends=True)
    if not lines:
        return {}
    if lines[0] != header:
        raise SweepError(f"{path}: its columns are not this sweep's; use another --out")
    done: dict[int, str] = {}
    for line in lines[1:]:
        case = line.split(",", 1)[0]
        if case.isdigit():
            done.setdefault(int(case), line)
    return done


def _check_definition(path: Path, study: Study) -> None:
    want = json.loads(json.dumps(study.definition()))
    try:
        have = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise SweepError(f"{path}: cannot read it ({exc}); use another --out") from None
    for key in want:
        if have.get(key) != want[key]:
            what = "the case table" if key == "cases" else f"its {key!r}"
            raise SweepError(
                f"{path.parent}: holds a different sweep ({what} differs: "
                f"{json.dumps(have.get(key))[:120]} there, {json.dumps(want[key])[:120]} "
                "now); resume it with the same command, or use another --out")


# ------------------------------------------------------------------ progress
class _Progress:
    """Cases done, failures and ETA: a rich bar on a terminal, plain lines otherwise."""

    def __init__(self, total: int, already: int, stream: Any) -> None:
        self.total, self.done, self.failed = total, already, 0
        self.stream = stream
        self.t0 = time.monotonic()
        self.start_done = already
        self.bar = None
        if getattr(stream, "isatty", lambda: False)():
            from rich.console import Console
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                TextColumn,
                TimeRemainingColumn,
            )

            self.bar = Progress(TextColumn("sweep"), BarColumn(), MofNCompleteColumn(),
                                TextColumn("{task.fields[failed]} failed"),
                                TextColumn("ETA"), TimeRemainingColumn(),
                                console=Console(file=stream))
            self.task = self.bar.add_task("sweep", total=total, completed=already, failed=0)
            self.bar.start()

    def eta(self) -> str:
        ran = self.done - self.start_done
        if ran <= 0:
            return "?"
        left = (time.monotonic() - self.t0) / ran * (self.total - self.done)
        return f"{left:.0f} s"

    def case(self, case: int, status: str) -> None:
        self.done += 1
        self.failed += status != "ok"
        if self.bar is not None:
            self.bar.update(self.task, completed=self.done, failed=self.failed)
        else:
            self.stream.write(f"sweep: case {case} {status if status == 'ok' else 'failed'}: "
                              f"{self.done}/{self.total} done, {self.failed} failed, "
                              f"ETA {self.eta()}\n")
            self.stream.flush()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.stop()


def run_sweep(study: Study, out_dir: str | Path, *, jobs: int | None = None,
              timeout: float | None = None, stream: Any = None,
              on_row: Callable[[dict], None] | None = None,
              dask: str | None = None) -> list[dict[str, str]]:
    """Run every case not yet in ``out_dir/results.csv`` (on the Dask scheduler at ``dask``,
    else in ``jobs`` local processes); returns the sorted rows."""
    stream = stream if stream is not None else sys.stderr
    out = Path(out_dir)
    results, definition = out / "results.csv", out / "sweep.json"
    header = _csv_line(study.columns)
    if definition.exists():
        _check_definition(definition, study)
    elif results.exists() and results.stat().st_size:
        raise SweepError(f"{results} exists without sweep.json: not a sweep of this command; "
                         "use another --out")
    done = _read_done(results, header) if results.exists() else {}
    todo = [c for c in range(len(study.cases)) if c not in done]
    workers = None
    if todo:  # first: a scheduler that does not answer leaves nothing written
        from vcontroller.hybrid.sweep_workers import open_workers

        workers = open_workers(study, study.task(todo[0]),
                               min(jobs or os.cpu_count() or 1, len(todo)), timeout, dask,
                               stream)
    try:
        out.mkdir(parents=True, exist_ok=True)
        if not definition.exists():
            tmp = definition.with_suffix(".json.tmp")
            tmp.write_text(json.dumps(study.definition(), indent=1) + "\n", encoding="utf-8")
            os.replace(tmp, definition)
        fd = os.open(results, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    except BaseException:
        if workers is not None:
            workers.kill()
        raise
    try:
        if os.fstat(fd).st_size == 0:
            _append(fd, header)
        if workers is not None:
            _run_cases(study, todo, fd, workers,
                       _Progress(len(study.cases), len(done), stream), on_row)
    finally:
        os.close(fd)
    return _sort_results(results, header)


def _run_cases(study: Study, todo: list[int], fd: int, workers: Any, progress: _Progress,
               on_row: Callable[[dict], None] | None) -> None:
    try:
        for case in todo:
            workers.submit(case, study.task(case))
        while workers.pending:
            for _, row in workers.results(0.1):
                _record(study, fd, row, progress, on_row)
        workers.close()
    except BaseException:  # Ctrl-C or an error of the sweep's own: no case left running
        workers.kill()
        raise
    finally:
        progress.close()


def _record(study: Study, fd: int, row: dict, progress: _Progress,
            on_row: Callable[[dict], None] | None) -> None:
    t0 = time.perf_counter()
    _append(fd, _row_line(study, row))
    row.setdefault("timings", {})["write_s"] = time.perf_counter() - t0
    progress.case(row["case"], row["status"])
    if on_row is not None:
        on_row(row)


def _sort_results(path: Path, header: str) -> list[dict[str, str]]:
    """Rows sorted by case, the file rewritten so (atomically): the uninterrupted run's."""
    done = _read_done(path, header)
    text = header + "".join(done[c] for c in sorted(done))
    tmp = path.with_suffix(".csv.tmp")
    with open(tmp, "w", encoding="utf-8", newline="") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    return list(csv.DictReader(io.StringIO(text)))


# ------------------------------------------------------------------ plots
def _number(text: str) -> float | None:
    try:
        return float(text)
    except ValueError:
        return None


def _file_part(key: str) -> str:
    return "".join(c if c.isalnum() or c in "._-" else "_" for c in key).strip("_")


def row_unstable(row: dict[str, str]) -> bool:
    """A results.csv row's side: the verdict unstable, or its envelope growing (the rule of a
    boundary search, hybrid/sweep_boundary.py)."""
    growth = _number(row.get("growth_per_s") or "")
    return row.get("stable") == "false" or (growth is not None and growth > 0)


def write_plots(study: Study, rows: list[dict[str, str]], out_dir: str | Path,
                metric: str = "J2") -> list[Path]:
    """``METRIC-vs-KEY.png`` per numeric varied key and, with two or more, the stability map
    over the first two (``stability-map.png``); returns the files written."""
    numeric = [v.key for v in study.varies if v.numeric]
    if not numeric or not rows:
        return []
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    written = []
    ok = [r for r in rows if r["status"] == "ok"]
    stable = [not row_unstable(r) for r in ok]
    values = [_number(r[metric]) if r[metric] else math.nan for r in ok]
    for key in numeric:
        fig, ax = plt.subplots(figsize=(6, 4))
        xs = [_number(r[key]) for r in ok]
        for flag, marker, label in ((True, "o", "stable"), (False, "x", "unstable")):
            pts = [(x, y) for x, y, s in zip(xs, values, stable, strict=True) if s == flag]
            if pts:
                ax.plot(*zip(*sorted(pts), strict=True), marker, label=label)
        ax.set_xlabel(key)
        ax.set_ylabel(metric)
        if any(v.kind == "log" and v.key == key for v in study.varies):
            ax.set_xscale("log")
        if ax.get_legend_handles_labels()[0]:
            ax.legend()
        ax.grid(True, alpha=0.3)
        path = out / f"{_file_part(metric)}-vs-{_file_part(key)}.png"
        fig.savefig(path, dpi=90)
        plt.close(fig)
        written.append(path)
    if len(numeric) >= 2:
        kx, ky = numeric[:2]
        fig, ax = plt.subplots(figsize=(6, 5))
        xs = [_number(r[kx]) for r in ok]
        ys = [_number(r[ky]) for r in ok]
        finite = [v for v in values if math.isfinite(v)]
        lo, hi = (min(finite), max(finite)) if finite else (0.0, 1.0)
        sc = None
        for flag, marker, label in ((True, "o", "stable"), (False, "X", "unstable")):
            idx = [i for i, s in enumerate(stable) if s == flag]
            if idx:
                sc = ax.scatter([xs[i] for i in idx], [ys[i] for i in idx],
                                c=[values[i] for i in idx], marker=marker, vmin=lo, vmax=hi,
                                cmap="viridis", s=60, label=label, edgecolors="k")
        if sc is not None:
            fig.colorbar(sc, ax=ax, label=metric)
        ax.set_xlabel(kx)
        ax.set_ylabel(ky)
        ax.set_title(f"stability map ({metric} as colour)")
        if sc is not None:
            ax.legend()
        path = out / "stability-map.png"
        fig.savefig(path, dpi=90)
        plt.close(fig)
        written.append(path)
    return written
