#!/usr/bin/env python3
"""Station benchmarks; prints one JSON document.

``fast``      µs per tick of the fast clock (``run_fast``, the loop ``vcontroller run --clock
              fast`` uses, in this process) for stations/uniaxial.toml (target <= 6 µs) and
              stations/rths-benchmark-2020.toml (target <= 3 µs), rounds interleaved so both see
              the same machine load, min and median over the rounds, without and with the
              growth watch (vcontroller.loop.watch, which ``vcontroller run`` attaches); and a
              60 s El Centro-length run of the benchmark at 4096 Hz from a fresh station
              (target < 1 s of loop wall time), in process and as ``vcontroller run --clock
              fast --duration 60``.
``realtime``  lateness p50/p99/max and the late-tick fraction of ``vcontroller run --clock
              realtime --duration S --summary-json`` for each strategy (sleep, sleep-spin,
              spin), at 1024 Hz (stations/uniaxial.toml) and 4096 Hz
              (stations/rths-benchmark-2020.toml), each in its own subprocess, one after the
              other.  Targets: no late tick at 1024 Hz; a late fraction <= 1e-4 at 4096 Hz with
              spin.  ``--seconds`` shortens the runs (default 60).
              Also, in process, the work of each tick as the real-time loop runs it (one
              ``run(1)`` per tick, fresh station, 10 s): the first tick, the percentiles, and
              the ticks whose work alone exceeds one period (each makes the next ticks late).
``memory``    RSS of the station process and of the recorder's writer process, sampled every
              0.1 s through a 30-minute (simulated) fast-clock run of stations/uniaxial.toml
              recording every signal: peak of each and of the sum (target <= 150 MB total),
              and the growth between the second quarter and the last quarter of the run
              (flat: a few MB at most).

The machine is shared with other test runs: trust the minimum of the fast-clock rounds; the
real-time figures are what this machine gave at this time.

Usage: ``python tools/bench_station.py [--seconds 60] [--rounds 7] [--only fast,realtime,memory]``
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

STATIONS = ROOT / "stations"
UNIAXIAL = STATIONS / "uniaxial.toml"
BENCHMARK = STATIONS / "rths-benchmark-2020.toml"
VC = [sys.executable, "-m", "vcontroller"]
TARGET_US = {"uniaxial": 6.0, "rths-benchmark-2020": 3.0}
TARGET_EL_CENTRO_S = 1.0
TARGET_MEMORY_MB = 150.0
STRATEGIES = ("sleep", "sleep-spin", "spin")


def _quiet(_message: str) -> None:
    pass


def _runtime(path: Path):
    from vcontroller.station.build import build_station
    from vcontroller.station.config import load_station
    from vcontroller.station.runtime import StationRuntime

    rt = StationRuntime(build_station(load_station(path)), log=_quiet)
    rt.start()
    return rt


# ------------------------------------------------------------------ fast clock
def bench_fast(rounds: int, seconds_per_round: float) -> dict:
    from vcontroller.loop.runner import run_fast
    from vcontroller.loop.watch import GrowthWatch

    stations = {"uniaxial": UNIAXIAL, "rths-benchmark-2020": BENCHMARK}
    runtimes = {name: _runtime(path) for name, path in stations.items()}
    for rt in runtimes.values():
        run_fast(rt, 1.0)  # warm-up: hydraulics up, caches warm
    per_tick: dict[str, list[float]] = {name: [] for name in stations}
    watched: dict[str, list[float]] = {name: [] for name in stations}  # as `vcontroller run`
    el_centro: list[float] = []
    for _ in range(rounds):
        for name, rt in runtimes.items():
            before = rt.tick  # RunResult.ticks of run_fast is the station's tick count
            res = run_fast(rt, seconds_per_round)
            per_tick[name].append(res.wall_s / (rt.tick - before) * 1e6)
            before = rt.tick
            res = run_fast(rt, seconds_per_round, watch=GrowthWatch(rt, _quiet))
            watched[name].append(res.wall_s / (rt.tick - before) * 1e6)
        fresh = _runtime(BENCHMARK)  # El Centro length from a fresh station
        res = run_fast(fresh, 60.0)
        assert fresh.tick == 60 * 4096, fresh.tick
        el_centro.append(res.wall_s)
    out: dict = {}
    for name, samples in per_tick.items():
        rt = runtimes[name]
        out[name] = {
            "system_rate": rt.system_rate,
            "ticks_per_round": round(seconds_per_round * rt.system_rate),
            "rounds": rounds,
            "us_per_tick_min": round(min(samples), 3),
            "us_per_tick_median": round(statistics.median(samples), 3),
            "with_growth_watch_us_per_tick_min": round(min(watched[name]), 3),
            "with_growth_watch_us_per_tick_median": round(statistics.median(watched[name]), 3),
            "target_us": TARGET_US[name],
            "ok": min(samples) <= TARGET_US[name],
        }
    # the same 60 s through the command line (its summary's loop wall time; process total)
    with tempfile.TemporaryDirectory() as tmp:
        summary = Path(tmp) / "s.json"
        t0 = time.perf_counter()
        subprocess.run([*VC, "run", str(BENCHMARK), "--clock", "fast", "--duration", "60",
                        "--no-ports", "-q", "--summary-json", str(summary)],
                       check=True, capture_output=True)
        total = time.perf_counter() - t0
        cli = json.loads(summary.read_text())
    out["el_centro_60s_4096Hz"] = {
        "station": BENCHMARK.name,
        "ticks": 60 * 4096,
        "wall_s_min": round(min(el_centro), 3),
        "wall_s_median": round(statistics.median(el_centro), 3),
        "cli_loop_wall_s": cli["wall_s"],
        "cli_process_wall_s": round(total, 3),
        "target_s": TARGET_EL_CENTRO_S,
        "ok": min(el_centro) < TARGET_EL_CENTRO_S,
    }
    return out


# ------------------------------------------------------------------ real time
def bench_realtime(seconds: float) -> list[dict]:
    cases = [(1024, UNIAXIAL), (4096, BENCHMARK)]
    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        for rate, station in cases:
            for strategy in STRATEGIES:
                summary = Path(tmp) / f"{rate}-{strategy}.json"
                proc = subprocess.run(
                    [*VC, "run", str(station), "--clock", "realtime", "--strategy", strategy,
                     "--duration", str(seconds), "--no-ports", "-q", "--summary-json",
                     str(summary)], capture_output=True, text=True)
                entry: dict = {"system_rate": rate, "station": station.name,
                               "strategy": strategy, "seconds": seconds}
                if proc.returncode != 0 or not summary.exists():
                    entry["error"] = proc.stderr.strip()[-500:]
                    runs.append(entry)
                    continue
                lat = json.loads(summary.read_text())["lateness"]
                entry.update({
                    "ticks": lat["ticks"],
                    "late_ticks": lat["late_ticks"],
                    "late_fraction": lat["late_fraction"],
                    "lateness_p50_us": lat["lateness_p50_us"],
                    "lateness_p99_us": lat["lateness_p99_us"],
                    "lateness_max_us": lat["lateness_max_us"],
                })
                if rate == 1024:
                    entry["target"] = "0 late ticks"
                    entry["ok"] = lat["late_ticks"] == 0
                elif strategy == "spin":
                    entry["target"] = "late fraction <= 1e-4"
                    entry["ok"] = lat["late_fraction"] <= 1e-4
                runs.append(entry)
    return runs


def bench_tick_spikes(seconds: float = 10.0) -> dict:
    """Work per tick as the real-time loop runs it (run(1) each tick), fresh station: the
    first tick, the distribution, and the ticks whose work alone exceeds a period (each makes
    the ticks after it late)."""
    import gc

    out = {}
    for rate, path in ((1024, UNIAXIAL), (4096, BENCHMARK)):
        rt = _runtime(path)
        n = round(seconds * rt.system_rate)
        work = []
        gc.collect()
        gc.freeze()
        try:
            for _ in range(n):
                t0 = time.perf_counter_ns()
                rt.run(1)
                work.append(time.perf_counter_ns() - t0)
        finally:
            gc.unfreeze()
        period = 1e9 / rate
        rest = sorted(work[1:])
        over = [k for k, w in enumerate(work) if w >= period]
        out[path.name] = {
            "system_rate": rate,
            "ticks": n,
            "first_tick_us": round(work[0] / 1000, 1),
            "work_p50_us": round(rest[len(rest) // 2] / 1000, 1),
            "work_p999_us": round(rest[int(0.999 * len(rest))] / 1000, 1),
            "work_max_us": round(rest[-1] / 1000, 1),
            "ticks_over_one_period": len(over),
            "first_ticks_over_one_period": over[:12],
        }
    return out


# ------------------------------------------------------------------ memory
def _rss_mb(pid: int, field: str = "VmRSS") -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith(field + ":"):
                return int(line.split()[1]) / 1024
    except (OSError, ValueError):
        return None
    return None


def _children(pid: int) -> list[int]:
    try:
        text = Path(f"/proc/{pid}/task/{pid}/children").read_text()
    except OSError:
        return []
    return [int(x) for x in text.split()]


def _recorded_signals(path: Path) -> int:
    from vcontroller.station.build import build_station
    from vcontroller.station.config import load_station

    return len(build_station(load_station(path)).recorded)


def bench_memory(simulated_s: float, interval: float = 0.1) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        h5 = Path(tmp) / "memory.h5"
        summary = Path(tmp) / "s.json"
        t0 = time.perf_counter()
        proc = subprocess.Popen([*VC, "run", str(UNIAXIAL), "--clock", "fast", "--no-ports",
                                 "--duration", str(simulated_s), "--record", str(h5), "-q",
                                 "--summary-json", str(summary)],
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        samples: list[tuple[float, float, float]] = []  # (wall s, station MB, writer MB)
        peak = {"station": 0.0, "writer": 0.0}
        writer = None
        while proc.poll() is None:
            if writer is None:
                kids = _children(proc.pid)
                writer = kids[0] if kids else None
            st = _rss_mb(proc.pid)
            wr = _rss_mb(writer) if writer is not None else None
            hwm_st = _rss_mb(proc.pid, "VmHWM")
            hwm_wr = _rss_mb(writer, "VmHWM") if writer is not None else None
            if hwm_st is not None:
                peak["station"] = max(peak["station"], hwm_st)
            if hwm_wr is not None:
                peak["writer"] = max(peak["writer"], hwm_wr)
            if st is not None and wr is not None:
                samples.append((time.perf_counter() - t0, st, wr))
            time.sleep(interval)
        err = proc.stderr.read().decode(errors="replace") if proc.stderr else ""
        wall = time.perf_counter() - t0
        if proc.returncode != 0:
            return {"error": err.strip()[-500:]}
        s = json.loads(summary.read_text())
        size_mb = h5.stat().st_size / 2**20
    n = len(samples)
    q = max(1, n // 4)

    def mean(values: list[float]) -> float:
        return sum(values) / len(values) if values else float("nan")

    total = [a + b for _, a, b in samples]
    second_q = total[q : 2 * q]
    last_q = total[-q:]
    every = max(1, n // 10)
    return {
        "station": UNIAXIAL.name,
        "simulated_s": simulated_s,
        "ticks": s["ticks"],
        "recorded_signals": _recorded_signals(UNIAXIAL),
        "rows_written": s["recording"]["rows"],
        "dropped_rows": s["recording"]["dropped_rows"],
        "file_mb": round(size_mb, 1),
        "wall_s": round(wall, 2),
        "samples": n,
        "peak_station_rss_mb": round(peak["station"], 1),
        "peak_writer_rss_mb": round(peak["writer"], 1),
        "peak_total_rss_mb": round(max(total) if total else peak["station"] + peak["writer"],
                                   1),
        "peak_hwm_sum_mb": round(peak["station"] + peak["writer"], 1),
        "mean_total_2nd_quarter_mb": round(mean(second_q), 1),
        "mean_total_last_quarter_mb": round(mean(last_q), 1),
        "growth_mb": round(mean(last_q) - mean(second_q), 1),
        "rss_timeline_mb": [[round(t, 2), round(a, 1), round(b, 1)]
                            for t, a, b in samples[::every]],
        "target_mb": TARGET_MEMORY_MB,
        "ok": (peak["station"] + peak["writer"]) <= TARGET_MEMORY_MB,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=60.0,
                    help="duration of each real-time run, s (default 60)")
    ap.add_argument("--rounds", type=int, default=7, help="fast-clock rounds (default 7)")
    ap.add_argument("--round-seconds", type=float, default=10.0,
                    help="simulated seconds per fast-clock round (default 10)")
    ap.add_argument("--memory-seconds", type=float, default=1800.0,
                    help="simulated length of the memory run, s (default 1800 = 30 min)")
    ap.add_argument("--only", default="fast,realtime,memory",
                    help="comma-separated parts to run (default fast,realtime,memory)")
    args = ap.parse_args()
    parts = {p.strip() for p in args.only.split(",") if p.strip()}
    report: dict = {
        "machine": {
            "python": platform.python_version(),
            "cpus": os.cpu_count(),
            "load_average_at_start": [round(x, 2) for x in os.getloadavg()],
        },
    }
    if "fast" in parts:
        report["fast_clock"] = bench_fast(args.rounds, args.round_seconds)
    if "realtime" in parts:
        report["tick_work_in_process"] = bench_tick_spikes()
        report["realtime"] = bench_realtime(args.seconds)
    if "memory" in parts:
        report["memory"] = bench_memory(args.memory_seconds)
    report["machine"]["load_average_at_end"] = [round(x, 2) for x in os.getloadavg()]
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
