#!/usr/bin/env python3
"""Compiled tick against the Python tick: microseconds per tick, side by side; prints JSON.

For each station, two runtimes are built (VCONTROLLER_TICK=python and =compiled), the HSM
brought to high pressure, and ticks run in calls of one tick (``n1``: a rehearsal's model
step, a real-time loop at 1 tick per wake-up, so the per-call cost of syncing the state is
in it) and of 1024 ticks (``n1024``: the fast clock).  Rounds alternate the two engines and
each figure is the fastest round, as wall time (``*_us``) and as this process's CPU time
(``*_cpu_us``, steadier on a shared machine); ``ratio`` and ``cpu_ratio`` are python /
compiled.  ``build_s`` is the
compiled runtime's construction (the C compiler runs unless the tick is in the cache,
docs/running.md "Compiled tick"); ``deopt_ticks`` the ticks the compiled engine left to
Python (events, noise refills).  The machine may be shared: compare within one run.

    python tools/bench_ctick.py [--stations ideal,uniaxial,...] [--ticks N] [--rounds R]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
STATIONS = ["ideal", "uniaxial", "rths-benchmark-2020", "mast-6dof"]


def build(name: str, engine: str):
    from vcontroller.station.build import build_station
    from vcontroller.station.config import load_station
    from vcontroller.station.runtime import StationRuntime

    os.environ["VCONTROLLER_TICK"] = engine
    t0 = time.perf_counter()
    rt = StationRuntime(build_station(load_station(REPO / "stations" / f"{name}.toml")),
                        log=lambda _m: None)
    built = time.perf_counter() - t0
    rt.request_hsm("high")
    rt.run(int(rt.cfg.hydraulics.turn_on_time * rt.system_rate * 2) + 2)
    return rt, built


def per_tick(rt, ticks: int, n: int) -> tuple[float, float]:
    """(wall, CPU) microseconds per tick over ``ticks`` ticks run in calls of n."""
    calls = max(1, ticks // n)
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(calls):
        rt.run(n)
    k = calls * n
    return (time.perf_counter() - t0) / k * 1e6, (time.process_time() - c0) / k * 1e6


def bench(name: str, ticks: int, rounds: int) -> dict:
    py, _ = build(name, "python")
    c, built = build(name, "compiled")
    out: dict = {"build_s": round(built, 3)}
    for n in (1, 1024):
        wall = {"python": float("inf"), "compiled": float("inf")}
        cpu = dict(wall)
        for _ in range(rounds):
            for engine, rt in (("python", py), ("compiled", c)):
                w, u = per_tick(rt, max(ticks, n), n)
                wall[engine], cpu[engine] = min(wall[engine], w), min(cpu[engine], u)
        out[f"n{n}"] = {"python_us": round(wall["python"], 2),
                        "compiled_us": round(wall["compiled"], 2),
                        "ratio": round(wall["python"] / wall["compiled"], 2),
                        "python_cpu_us": round(cpu["python"], 2),
                        "compiled_cpu_us": round(cpu["compiled"], 2),
                        "cpu_ratio": round(cpu["python"] / max(cpu["compiled"], 1e-3), 2)}
    out["deopt_ticks"] = c.fn.deopts
    out["ticks_run"] = c.tick
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--stations", default=",".join(STATIONS))
    ap.add_argument("--ticks", type=int, default=4096, help="ticks per round and call size")
    ap.add_argument("--rounds", type=int, default=3)
    a = ap.parse_args()
    result = {"python": platform.python_version(), "machine": platform.machine(),
              "ticks": a.ticks, "rounds": a.rounds, "stations": {}}
    for name in a.stations.split(","):
        result["stations"][name] = bench(name.strip(), a.ticks, a.rounds)
    json.dump(result, sys.stdout, indent=2)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
