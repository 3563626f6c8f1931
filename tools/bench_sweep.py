#!/usr/bin/env python3
"""Sweep benchmark: cases per hour of a short case with 1 and 2 worker processes; prints JSON.

The case is examples/models/storey-delay.toml on stations/ideal.toml (``--duration`` model
seconds at 1024 steps a second, one tick each) with ``actuator.delay`` varied over
``--cases`` values, run by ``run_sweep`` as ``vcontroller sweep`` runs it (docs/sweeps.md).
Per job count:

* ``cases_per_hour``: cases / the sweep's wall time, the pool's start-up included;
* ``per_case``: where a case's time goes, the mean over the cases: ``build_s`` (the station
  file read, its calculations compiled, the model file read), ``rehearsal_s`` (the rehearsal,
  its summary's reference response and metrics included) and ``write_s`` (its results.csv
  line written and fsynced);
* ``startup_s``: the rest of the wall time, wall - (sum of the cases' build, rehearsal
  and write) / jobs: the workers forked from the forkserver and the scheduling;
* ``first_sweep_s``: a one-case sweep run first, apart: it starts the forkserver that every
  worker of the process is forked from (its imports once), which the runs then share;
* ``scaling_efficiency``: cases/hour at 2 jobs over twice that at 1.

The machine may be shared (2 cores among several users): compare within one run.

    python tools/bench_sweep.py [--cases N] [--duration S]
"""

from __future__ import annotations

import argparse
import io
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def bench(jobs: int, cases: int, duration: float) -> dict:
    from vcontroller.hybrid.sweep import load_study, run_sweep

    delays = ",".join(f"{0.008 * i / max(1, cases - 1):.6g}" for i in range(cases))
    study = load_study(str(REPO / "stations/ideal.toml"),
                       str(REPO / "examples/models/storey-delay.toml"),
                       [f"model.excitation.duration={duration}"],
                       [f"actuator.delay={delays}"])
    timings: list[dict] = []
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        rows = run_sweep(study, out, jobs=jobs, stream=io.StringIO(),
                         on_row=lambda row: timings.append(row["timings"]))
        wall = time.perf_counter() - t0
    assert all(r["status"] == "ok" for r in rows), [r["status"] for r in rows]
    parts = {k: sum(t.get(k, 0.0) for t in timings) / len(timings)
             for k in ("build_s", "rehearsal_s", "write_s")}
    busy = sum(parts.values()) * len(timings) / jobs
    return {"jobs": jobs, "cases": len(rows), "wall_s": round(wall, 3),
            "cases_per_hour": round(len(rows) / wall * 3600),
            "per_case": {k: round(v, 4) for k, v in parts.items()},
            "startup_s": round(wall - busy, 3)}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cases", type=int, default=12)
    p.add_argument("--duration", type=float, default=0.25,
                   help="model seconds a case (default 0.25: 256 steps)")
    args = p.parse_args()
    t0 = time.perf_counter()
    bench(1, 1, args.duration)  # the forkserver started: once per sweep process
    first = time.perf_counter() - t0
    runs = [bench(jobs, args.cases, args.duration) for jobs in (1, 2)]
    one, two = runs
    out = {"benchmark": "sweep", "case": "examples/models/storey-delay.toml on "
           f"stations/ideal.toml, {args.duration} s ({round(args.duration * 1024)} steps)",
           "first_sweep_s": round(first, 3), "runs": runs,
           "scaling_efficiency": round(two["cases_per_hour"] / (2 * one["cases_per_hour"]),
                                       3),
           "cpus": os.cpu_count(), "python": platform.python_version()}
    json.dump(out, sys.stdout, indent=1)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
