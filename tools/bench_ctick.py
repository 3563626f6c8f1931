#!/usr/bin/env python3
"""Compiled tick against the Python tick: microseconds per tick, side by side; prints JSON.

For each station, two runtimes are built (VCONTROLLER_TICK=python and =compiled), the HSM
brought to high pressure, and ticks run in calls of one tick (``n1``: a rehearsal's model
step, a real-time loop at 1 tick per wake-up, so the per-call cost of syncing the state is
in it) and of 1024 ticks (``n1024``: the fast clock).  Rounds alternate the two engines and
each figure is the fastest round; ``ratio`` is python / compiled.  ``build_s`` is the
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


def per_tick(rt, ticks: int, n: int) -> float:
    calls = max(1, ticks // n)
    t0 = time.perf_counter()
    for _ in range(calls):
        rt.run(n)
    return (time.perf_counter() - t0) / (calls * n) * 1e6


def bench(name: str, ticks: int, rounds: int) -> dict:
    py, _ = build(name, "python")
    c, built = build(name, "compiled")
    out: dict = {"build_s": round(built, 3)}
    for n in (1, 1024):
        best = {"python": float("inf"), "compiled": float("inf")}
        for _ in range(rounds):
            for engine, rt in (("python", py), ("compiled", c)):
                best[engine] = min(best[engine], per_tick(rt, max(ticks, n), n))
        out[f"n{n}"] = {"python_us": round(best["python"], 2),
                        "compiled_us": round(best["compiled"], 2),
                        "ratio": round(best["python"] / best["compiled"], 2)}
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
