#!/usr/bin/env python3
"""MAST benchmark; prints one JSON document.

``tick``       µs per tick of the fast clock (``run_fast``, the loop ``vcontroller run --clock
               fast`` uses) for stations/mast-6dof.toml at 1024 Hz: all 8 actuators (PIDF,
               servovalve, oil column, loading-train filter, LuGre swivel, LVDT and load cell),
               the DOF kinematics both ways, the crosshead's true pose and the specimen.  Target
               <= 25 µs.  stations/uniaxial.toml runs in the same rounds, interleaved, as the
               measure of the machine's load (its own target is 6 µs).  ``mast-6dof`` is the
               Python tick (the default), ``mast-6dof compiled`` the same station with
               ``station.tick="compiled"`` (docs/running.md, "Compiled tick"; its first build
               takes about 40 s, cached after).  Min and median over the rounds; trust the
               minimum on a shared machine.
``rehearsal``  wall seconds of the 600-step quasi-static rehearsal of examples/mast/model.toml
               (friction off), as ``vcontroller rehearse`` runs it in process (its summary's
               ``wall_s``), once.  Target <= 10 s.  ``cases`` adds the nominal friction
               (unstable: the verdict's step watch runs every step) and the nominal with the
               force-rate compensation (docs/mast.md), each with its verdict.

Usage: ``python tools/bench_mast.py [--rounds 5] [--seconds 2] [--only tick,rehearsal]``
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

MAST = ROOT / "stations" / "mast-6dof.toml"
UNIAXIAL = ROOT / "stations" / "uniaxial.toml"
TARGET_US = 25.0
TARGET_REHEARSAL_S = 10.0


def _runtime(path: Path, tick: str = "python"):
    from vcontroller.station.build import build_station
    from vcontroller.station.config import load_station
    from vcontroller.station.runtime import StationRuntime

    rt = StationRuntime(build_station(load_station(path, [f'station.tick="{tick}"'])),
                        log=lambda _m: None)
    rt.start()
    return rt


def bench_tick(rounds: int, seconds: float) -> dict:
    from vcontroller.loop.runner import run_fast

    os.environ.pop("VCONTROLLER_TICK", None)  # the station key chooses the tick
    runtimes = {"mast-6dof": _runtime(MAST), "mast-6dof compiled": _runtime(MAST, "compiled"),
                "uniaxial": _runtime(UNIAXIAL)}
    for rt in runtimes.values():
        run_fast(rt, 1.0)  # hydraulics up, caches warm
    samples: dict[str, list[float]] = {name: [] for name in runtimes}
    for _ in range(rounds):
        for name, rt in runtimes.items():
            before = rt.tick
            res = run_fast(rt, seconds)
            samples[name].append(res.wall_s / (rt.tick - before) * 1e6)
    out = {name: {"us_per_tick_min": round(min(s), 2),
                  "us_per_tick_median": round(statistics.median(s), 2)}
           for name, s in samples.items()}
    m = out["mast-6dof"]
    m.update(system_rate=runtimes["mast-6dof"].system_rate, rounds=rounds,
             ticks_per_round=round(seconds * 1024), target_us=TARGET_US,
             ok=m["us_per_tick_min"] <= TARGET_US,
             ratio_to_uniaxial=round(m["us_per_tick_min"] / out["uniaxial"]["us_per_tick_min"],
                                     1))
    c = out["mast-6dof compiled"]  # the same station, its tick compiled (docs/running.md)
    c.update(target_us=TARGET_US, ok=c["us_per_tick_min"] <= TARGET_US,
             ratio_python_over_compiled=round(m["us_per_tick_min"] / c["us_per_tick_min"], 1))
    return out


CASES = {"friction off": ["friction.level=0"], "nominal friction": ["friction.level=1"],
         "nominal, force-rate": ["friction.level=1", "compensator.type=force-rate",
                                 "compensator.gain=-3e-11"]}


def _rehearse(sets: list[str]) -> dict:
    import subprocess
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        summary = Path(tmp) / "s.json"
        subprocess.run([sys.executable, "-m", "vcontroller", "rehearse", str(MAST), "--model",
                        str(ROOT / "examples" / "mast" / "model.toml"),
                        *(w for x in sets for w in ("--set", x)), "-q", "--summary",
                        str(summary)], check=True, capture_output=True, timeout=600)
        return json.loads(summary.read_text())


def bench_rehearsal(cases: bool) -> dict:
    s = _rehearse(CASES["friction off"])
    out = {"steps": s["steps_done"], "ticks_per_step": s["ticks_per_step"],
           "wall_s": round(s["wall_s"], 2), "target_s": TARGET_REHEARSAL_S,
           "ok": s["wall_s"] <= TARGET_REHEARSAL_S}
    if cases:
        out["cases"] = {}
        for name, sets in CASES.items():
            c = s if name == "friction off" else _rehearse(sets)
            out["cases"][name] = {"wall_s": round(c["wall_s"], 2), "stable": c["stable"],
                                  "unstable_dofs": c["unstable_dofs"],
                                  "J4": round(c["J4"], 1)}
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--seconds", type=float, default=2.0, help="simulated seconds per round")
    ap.add_argument("--only", default="tick,rehearsal", help="comma-separated parts")
    ap.add_argument("--cases", action="store_true",
                    help="rehearse the nominal friction with and without force-rate too")
    args = ap.parse_args()
    parts = set(args.only.split(","))
    doc: dict = {"machine": {"python": platform.python_version(), "cpus": os.cpu_count(),
                             "load_average": list(os.getloadavg())}}
    if "tick" in parts:
        doc["tick"] = bench_tick(args.rounds, args.seconds)
    if "rehearsal" in parts:
        doc["rehearsal"] = bench_rehearsal(args.cases)
    print(json.dumps(doc, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
