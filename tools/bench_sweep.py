#!/usr/bin/env python3
"""Sweep benchmark: cases per hour with 1 and 2 local processes and on a 2-worker local Dask
cluster, side by side in one run; prints JSON.

The case (the default) is the RTHS benchmark's case 1: examples/rths-benchmark/case1.toml
(El Centro at 40 %, about 41 s of record at 4096 steps a second) on
stations/rths-benchmark-2020.toml, with ``model.excitation.scale`` varied over ``--cases``
values around 0.4; targets: at least 5000 cases an hour on 2 cores, and the Dask path within
15 % of the local one.  ``--quick`` runs a short case instead (examples/models/storey-delay.toml
on stations/ideal.toml, ``--duration`` model seconds at 1024 steps a second, ``actuator.delay``
varied), for a check of the machinery in well under a minute.  Every run is ``run_sweep`` as
``vcontroller sweep`` runs it (docs/sweeps.md).  Per run:

* ``cases_per_hour``: cases / the sweep's wall time, its workers' start-up included;
* ``per_case``: where a case's time goes, the mean over the cases: ``import_s`` (what the
  worker had not imported yet), ``build_s`` (the station file read, its calculations
  compiled, the model file read), ``rehearsal_s`` (the ticks and the model's steps, the
  summary's reference response and metrics included) and ``write_s`` (its results.csv line
  written and fsynced);
* ``startup_s``: the rest of the wall time, wall - (sum of the cases' parts) / workers: the
  workers started, the cases handed out, and for Dask the connection and the case's files;
* ``first_sweep_s``: a one-case sweep run first, apart, per kind: locally it starts the
  forkserver every worker is forked from (its imports once); on Dask it connects and has the
  fresh workers import the package;
* ``scaling_efficiency``: cases/hour at 2 local jobs over twice that at 1;
* ``dask_vs_local``: cases/hour on the 2-worker Dask cluster over 2 local jobs;
* ``dask_cluster_start_s``: the LocalCluster (a scheduler, two worker processes with one
  thread each) started.

The machine may be shared (2 cores among several users): compare within one run.

    python tools/bench_sweep.py [--cases N] [--quick [--duration S]]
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
PARTS = ("import_s", "build_s", "rehearsal_s", "write_s")


def study_of(cases: int, quick: bool, duration: float):
    from vcontroller.hybrid.sweep import load_study

    if quick:
        delays = ",".join(f"{0.008 * i / max(1, cases - 1):.6g}" for i in range(cases))
        return load_study(str(REPO / "stations/ideal.toml"),
                          str(REPO / "examples/models/storey-delay.toml"),
                          [f"model.excitation.duration={duration}"],
                          [f"actuator.delay={delays}"])
    scales = ",".join(f"{0.35 + 0.1 * i / max(1, cases - 1):.6g}" for i in range(cases))
    return load_study(str(REPO / "stations/rths-benchmark-2020.toml"),
                      str(REPO / "examples/rths-benchmark/case1.toml"), [],
                      [f"model.excitation.scale={scales}"])


def bench(study, jobs: int, dask: str | None = None) -> dict:
    from vcontroller.hybrid.sweep import run_sweep

    timings: list[dict] = []
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        rows = run_sweep(study, out, jobs=jobs, stream=io.StringIO(), dask=dask,
                         on_row=lambda row: timings.append(row["timings"]))
        wall = time.perf_counter() - t0
    assert all(r["status"] == "ok" for r in rows), [r["status"] for r in rows]
    parts = {k: sum(t.get(k, 0.0) for t in timings) / len(timings) for k in PARTS}
    busy = sum(parts.values()) * len(timings) / jobs
    return {"workers": f"{jobs} Dask workers" if dask else f"{jobs} local processes",
            "cases": len(rows), "wall_s": round(wall, 3),
            "cases_per_hour": round(len(rows) / wall * 3600),
            "per_case": {k: round(v, 4) for k, v in parts.items()},
            "startup_s": round(wall - busy, 3)}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cases", type=int, default=None,
                   help="cases a run (default 8; 12 with --quick)")
    p.add_argument("--quick", action="store_true",
                   help="the short case (storey-delay on the ideal station), not case 1")
    p.add_argument("--duration", type=float, default=0.25,
                   help="--quick: model seconds a case (default 0.25: 256 steps)")
    args = p.parse_args()
    cases = args.cases or (12 if args.quick else 8)
    first = study_of(1, args.quick, args.duration)
    study = study_of(cases, args.quick, args.duration)

    t0 = time.perf_counter()
    bench(first, 1)  # the forkserver started: once per sweep process
    first_local = time.perf_counter() - t0
    one, two = bench(study, 1), bench(study, 2)

    from distributed import LocalCluster

    t0 = time.perf_counter()
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=":0") as cluster:
        started = time.perf_counter() - t0
        t0 = time.perf_counter()
        bench(first, 1, cluster.scheduler_address)  # the fresh workers' imports
        first_dask = time.perf_counter() - t0
        dask = bench(study, 2, cluster.scheduler_address)
    if args.quick:
        case = (f"examples/models/storey-delay.toml on stations/ideal.toml, {args.duration} s "
                f"({round(args.duration * 1024)} steps), actuator.delay varied")
    else:
        case = ("examples/rths-benchmark/case1.toml on stations/rths-benchmark-2020.toml "
                "(the whole record at 4096 Hz), model.excitation.scale varied")
    out = {"benchmark": "sweep", "case": case,
           "first_sweep_s": {"local": round(first_local, 3), "dask": round(first_dask, 3)},
           "dask_cluster_start_s": round(started, 3),
           "runs": [one, two, dask],
           "scaling_efficiency": round(two["cases_per_hour"] / (2 * one["cases_per_hour"]),
                                       3),
           "dask_vs_local": round(dask["cases_per_hour"] / two["cases_per_hour"], 3),
           "targets": {"cases_per_hour_2_cores": 5000, "dask_vs_local_at_least": 0.85},
           "cpus": os.cpu_count(), "python": platform.python_version()}
    json.dump(out, sys.stdout, indent=1)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
