#!/usr/bin/env python3
"""Rehearsal benchmark: the RTHS benchmark's case 1 rehearsed in process; prints JSON.

examples/rths-benchmark/case1.toml (El Centro at 40 %, Chen-Ricles at dt = 1/4096 s, one
station tick per model step) against stations/rths-benchmark-2020.toml in the fast clock, in
this process on one core (docs/rehearsal.md).  Target: the whole record (about 41 s, 168k
steps) in at most 2 s of wall time.

* ``wall_s`` and ``cpu_s``: the rehearsal's loop (set-up to the last step; the summary's
  reference response and metrics are timed apart as ``summary_s``), from the fastest of
  ``--rounds`` plain runs;
* ``parts``: a first run with ``rehearse(profile=True)``, which times each step's three
  parts apart: ``ticks`` (the station's tick function), ``session`` (the genericClient bytes
  encoded, fed to the port session, decoded by the port and the reply decoded again: the
  coupling, ramp set-up included; ``port`` is the station port's share of it: its session
  decoding the messages, the trial's ramp set-up, the reply) and ``integrator`` (the rest:
  the model's step, the history rows, the verdict's checks).  The timers cost a little
  themselves, so the parts add up to more than ``wall_s``.

* ``client``: beside it, the same case as an openseespy model over TCP
  (examples/rths-benchmark/opensees_case.py as ``vcontroller rehearse --client``, the port's
  ramp set to one tick so each model step takes one tick, as in process) for
  ``--client-duration`` model seconds (default 15: compare ``us_per_step``), with where its
  time goes: ``client_cpu_s`` (openseespy), ``station_cpu_s`` (this process: ticks, port,
  loop) and ``transport_and_waits_s`` (the rest of the wall time: sockets, wake-ups, each
  side waiting for the other).

The machine may be shared: compare within one run, and prefer ``cpu_s``.

    python tools/bench_rehearse.py [--duration S] [--rounds N] [--no-parts]
                                   [--client-duration S | --no-client]
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
STATION = REPO / "stations" / "rths-benchmark-2020.toml"
CASE = REPO / "examples" / "rths-benchmark" / "case1.toml"
CLIENT = REPO / "examples" / "rths-benchmark" / "opensees_case.py"
TARGET_S = 2.0


def one_run(duration: float | None, profile: bool) -> dict:
    from vcontroller import Station
    from vcontroller.hybrid.model import load_model
    from vcontroller.hybrid.rehearsal import rehearse

    sets = [f"excitation.duration={duration}"] if duration is not None else []
    model = load_model(CASE, sets)
    station = Station.from_file(STATION, log=lambda line: None)
    t0 = time.perf_counter()
    r = rehearse(station, model, profile=profile)
    total = time.perf_counter() - t0
    s = r.summary
    loop = s["wall_s"]
    out = {"steps": s["steps_done"], "model_s": s["steps_done"] * model.integrator.dt,
           "wall_s": round(loop, 3), "cpu_s": s["cpu_s"],
           "summary_s": round(total - loop, 3), "stable": s["stable"],
           "us_per_step": round(1e6 * loop / max(1, r.summary["steps_done"]), 2)}
    if profile:
        out["parts"] = {k: round(v, 3) for k, v in r.timings.items()}
    return out


def client_run(duration: float) -> dict:
    from vcontroller import Station
    from vcontroller.hybrid.rehearsal import rehearse_client

    station = Station.from_file(STATION, [f"ports[0].ramp_time={1 / 4096!r}"],
                                log=lambda line: None)
    command = [sys.executable, str(CLIENT), "--port", "{port}", "--case", str(CASE),
               "--duration", repr(duration)]
    r = rehearse_client(station, command)
    s, t = r.summary, r.timings
    wall = t["wall_s"]
    steps = max(1, s["steps_done"] or 0)
    return {"command": "vcontroller rehearse --client 'python "
            f"{CLIENT.relative_to(REPO)} --port {{port}} --duration {duration:g}'",
            "steps": s["steps_done"], "wall_s": round(wall, 3),
            "us_per_step": round(1e6 * wall / steps, 2),
            "client_cpu_s": round(t["client_cpu_s"], 3),
            "station_cpu_s": round(t["station_cpu_s"], 3),
            "transport_and_waits_s": round(max(0.0, wall - t["client_cpu_s"]
                                               - t["station_cpu_s"]), 3),
            "stable": s["stable"], "ended": s.get("client", {}).get("ended")
            if isinstance(s.get("client"), dict) else None}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=None,
                   help="model seconds to rehearse (default: the whole record)")
    p.add_argument("--no-parts", action="store_true", help="skip the timed run")
    p.add_argument("--rounds", type=int, default=1,
                   help="plain runs; the fastest is reported (default 1)")
    p.add_argument("--client-duration", type=float, default=15.0,
                   help="model seconds of the openseespy --client run (default 15)")
    p.add_argument("--no-client", action="store_true", help="skip the openseespy run")
    args = p.parse_args()
    parts = None if args.no_parts else one_run(args.duration, profile=True)["parts"]
    plain = min((one_run(args.duration, profile=False) for _ in range(max(1, args.rounds))),
                key=lambda r: r["wall_s"])
    result = {"benchmark": "rehearse", "case": str(CASE.relative_to(REPO)),
              "station": str(STATION.relative_to(REPO)), "clock": "fast",
              "python": sys.version.split()[0], "machine": platform.machine(),
              "target_wall_s": TARGET_S, **plain,
              "meets_target": plain["wall_s"] <= TARGET_S
              if args.duration is None else None}
    if parts is not None:
        result["parts"] = parts
    if not args.no_client:
        result["client"] = client_run(args.client_duration)
        result["client_vs_in_process_per_step"] = round(
            result["client"]["us_per_step"] / plain["us_per_step"], 2)
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
