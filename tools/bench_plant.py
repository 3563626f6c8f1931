#!/usr/bin/env python3
"""Per-tick cost of the virtual-plant scripts (calcs/plant/*.calc); prints JSON.

Each script is compiled with its documented defaults at the chosen system rate and run in
CalcProgram (the standalone host) on plausible, time-varying input columns.  Rounds are
interleaved (round 1 of every script, then round 2, ...) so all scripts see the same machine
load; each entry gives the minimum and the median over the rounds, in µs per tick, including
the host's fixed per-tick cost (ideal_actuator, a single copy, shows it).

Target (the benchmark station's hot path): rths_benchmark_plant <= 1.5 µs/tick.
The machine is shared: trust the minimum, and compare scripts within one run.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from vcontroller.calc import compile_file  # noqa: E402
from vcontroller.calc.program import CalcProgram  # noqa: E402

PLANT = ROOT / "calcs" / "plant"
TARGET_RTHS_US = 1.5


def wave(n: int, rate: int, amp: float, freq: float, offset: float = 0.0) -> list[float]:
    w = 2.0 * math.pi * freq / rate
    return [offset + amp * math.sin(w * k) for k in range(n)]


def cases(n: int, rate: int) -> dict[str, tuple[str, dict, dict]]:
    """name -> (script, inputs, parameter overrides)."""
    disp = wave(n, rate, 3.0, 1.0)
    k36 = [0.1 * (i % 7) - 0.3 for i in range(36)]
    return {
        "servovalve": (
            "servovalve",
            {
                "Valve Command": wave(n, rate, 5.0, 3.0),
                "Supply Pressure": 1.0,
                "Load Pressure": wave(n, rate, 5.0, 3.0),
            },
            {},
        ),
        "actuator": (
            "actuator",
            {"Flow": wave(n, rate, 2e6, 3.0), "Specimen Force": wave(n, rate, 50.0, 3.0)},
            {},
        ),
        "delay_filter": ("delay_filter", {"Command": disp}, {}),
        "friction_coulomb": ("friction_coulomb", {"Velocity": wave(n, rate, 50.0, 2.0)}, {}),
        "friction_lugre": ("friction_lugre", {"Velocity": wave(n, rate, 50.0, 2.0)}, {}),
        "sensor": ("sensor", {"True": disp}, {}),
        "specimen_linear": ("specimen_linear", {f"Disp {i}": disp for i in range(1, 7)}, {}),
        "specimen_linear[n=6]": (
            "specimen_linear",
            {f"Disp {i}": disp for i in range(1, 7)},
            {"n": 6, "K": k36},
        ),
        "specimen_spring": (
            "specimen_spring",
            {"Displacement": disp, "Velocity": wave(n, rate, 20.0, 1.0)},
            {},
        ),
        "specimen_boucwen": ("specimen_boucwen", {"Displacement": disp}, {}),
        "ideal_actuator": ("ideal_actuator", {"Command": disp}, {}),
        # 0.2 V (2 mm) at the benchmark's first mode: the unsaturated, linear-step path
        "rths_benchmark_plant": (
            "rths_benchmark_plant",
            {"Valve Command": wave(n, rate, 0.2, 3.61)},
            {},
        ),
        # 5 V: the force limit engaged most of the time (the stage-by-stage RK4 path)
        "rths_benchmark_plant[saturated]": (
            "rths_benchmark_plant",
            {"Valve Command": wave(n, rate, 5.0, 3.61)},
            {},
        ),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rate", type=int, default=4096, help="system rate, Hz (default 4096)")
    ap.add_argument("--ticks", type=int, default=20000, help="ticks per round (default 20000)")
    ap.add_argument("--rounds", type=int, default=9, help="interleaved rounds (default 9)")
    args = ap.parse_args()

    rate, n = args.rate, args.ticks
    table = cases(n, rate)
    units = {}
    for name, (script, _inputs, params) in table.items():
        result = compile_file(PLANT / f"{script}.calc", rate=rate, params=params)
        if not result.ok or result.bag.warnings:
            print(result.bag.render(), file=sys.stderr)
            return 1
        units[name] = result.unit
    times: dict[str, list[float]] = {name: [] for name in table}
    for _ in range(args.rounds):
        for name, (_script, inputs, _params) in table.items():
            prog = CalcProgram(units[name], rate, inputs=inputs)
            t0 = time.perf_counter()
            prog.run(n, every=n)
            dt = time.perf_counter() - t0
            if prog.fault is not None:
                print(f"{name}: {prog.fault}", file=sys.stderr)
                return 1
            times[name].append(dt / n * 1e6)
    report = {
        "rate_hz": rate,
        "ticks_per_round": n,
        "rounds": args.rounds,
        "python": platform.python_version(),
        "us_per_tick": {
            name: {"min": round(min(v), 4), "median": round(statistics.median(v), 4)}
            for name, v in times.items()
        },
        "rths_target_us": TARGET_RTHS_US,
        "rths_within_target": min(times["rths_benchmark_plant"]) <= TARGET_RTHS_US,
    }
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
