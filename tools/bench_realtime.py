#!/usr/bin/env python3
"""Real-time scheduling side by side; prints one JSON document (docs/realtime.md).

``table``        the real-time loop of ``vcontroller run --clock realtime --duration S
                 --summary-json`` for each configuration, side by side in this one
                 invocation: ``--rounds`` runs of each, interleaved, so every configuration
                 sees each stretch of the machine's load (ticks and late ticks summed, p50
                 and p99 the median of the rounds', max the largest).  stations/uniaxial.toml
                 at 1024 Hz: normal scheduling, ``--rt-priority 50`` (sleep-spin), and spin
                 under FIFO, which the command refuses (its message is reported) unless
                 ``--fifo-spin`` measures it as the issue did, ``chrt -f 50`` around
                 ``--strategy spin`` (this benchmark only: it stalls a core for ~50 ms every
                 second); stations/rths-benchmark-2020.toml at 4096 Hz: normal, FIFO, and
                 FIFO pinned to the last CPU.  Per row: ticks, late ticks, the late fraction,
                 lateness p50/p99/max (µs), the scheduling the run reported, the process's CPU
                 share (start-up included), and the VM's steal time meanwhile (/proc/stat).
                 Targets (the issue's): 0 late ticks at 1024 Hz under FIFO; at 4096 Hz a late
                 fraction <= 1e-4 and at least 5x fewer late ticks than normal scheduling.
``spin_window``  what the FIFO spin window (vcontroller.loop.realtime.FIFO_SPIN_MARGIN_NS) is
                 chosen from: the overshoot of ``time.sleep`` (a 200 µs sleep, timer slack 1
                 ns) under normal scheduling and under SCHED_FIFO 50, p50/p90/p99/p99.9/max;
                 and the 4096 Hz station under FIFO with windows of 50, 100 and 150 µs,
                 interleaved in one process.

``--seconds`` per configuration (default 30, the issue's); ``--quick`` is a short check (1 s
each, one round, no window sweep).  A shared or virtual machine's figures are what it gave at
that time: its stalls (steal time, host preemption) set the floor no scheduling removes.

Usage: ``python tools/bench_realtime.py [--seconds 30] [--rounds 5] [--quick] [--fifo-spin]``
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

UNIAXIAL = ROOT / "stations" / "uniaxial.toml"
BENCHMARK = ROOT / "stations" / "rths-benchmark-2020.toml"
VC = [sys.executable, "-m", "vcontroller"]
PRIORITY = "50"

OVERSHOOT = r"""
import ctypes, json, os, sys, time
seconds, fifo = float(sys.argv[1]), sys.argv[2] == "fifo"
ctypes.CDLL(None).prctl(29, 1, 0, 0, 0)  # PR_SET_TIMERSLACK 1 ns, as the clock does
if fifo:
    os.sched_setscheduler(0, os.SCHED_FIFO | os.SCHED_RESET_ON_FORK, os.sched_param(50))
c, req, out = time.perf_counter_ns, 200_000, []
end = c() + int(seconds * 1e9)
while c() < end:
    t = c()
    time.sleep(req / 1e9)
    out.append(c() - t - req)
out.sort()
n = len(out)
q = {f"p{p:g}_us": round(out[min(n - 1, int(p / 100 * n))] / 1000, 1)
     for p in (50, 90, 99, 99.9)}
print(json.dumps({"sleeps": n, **q, "max_us": round(out[-1] / 1000, 1)}))
"""

MARGIN = r"""
import json, sys
from vcontroller import Station
from vcontroller.loop import realtime
station_file, seconds, rounds = sys.argv[1], float(sys.argv[2]), int(sys.argv[3])
margins = [float(m) for m in sys.argv[4].split(",")]
realtime.configure(realtime.Request(priority=50))
st = Station.from_file(station_file, log=lambda m: None)
out = {m: [] for m in margins}
for _ in range(rounds):  # interleaved in one process: every window sees the same load
    for m in margins:
        realtime.FIFO_SPIN_MARGIN_NS = int(m * 1000)
        steal0 = int(open("/proc/stat").readline().split()[8])
        lat = st.run_loop("realtime", seconds / rounds, strategy="sleep-spin").lateness
        lat["steal_ticks"] = int(open("/proc/stat").readline().split()[8]) - steal0
        out[m].append(lat)
print(json.dumps({str(m): v for m, v in out.items()}))
"""


def _steal() -> int:
    """The machine's steal time so far (USER_HZ ticks, every CPU): a VM's host taking the
    CPU away."""
    with open("/proc/stat") as f:
        fields = f.readline().split()
    return int(fields[8]) if len(fields) > 8 else 0


def _children_cpu() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def _measure(argv: list[str], summary: Path | None, timeout: float) -> dict:
    """Run one configuration; its lateness figures, scheduling, CPU share and steal."""
    steal0, cpu0, t0 = _steal(), _children_cpu(), time.perf_counter()
    proc = subprocess.run(argv, capture_output=True, text=True, timeout=timeout, cwd=ROOT)
    wall = time.perf_counter() - t0
    row: dict = {"exit_status": proc.returncode,
                 "steal_ms": (_steal() - steal0) * 1000 // os.sysconf("SC_CLK_TCK"),
                 "cpu_share": round((_children_cpu() - cpu0) / wall, 3)}  # start-up included
    if proc.returncode != 0:
        row["refused"] = proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else ""
        return row
    lat = json.loads(summary.read_text())["lateness"] if summary is not None else json.loads(
        proc.stdout.strip().splitlines()[-1])
    row.update({k: lat[k] for k in ("ticks", "late_ticks", "late_fraction",
                                     "lateness_p50_us", "lateness_p99_us",
                                     "lateness_max_us")})
    s = lat.get("scheduling") or {}  # what the run reported in force
    row["scheduling"] = {k: s.get(k) for k in ("policy", "priority", "cpus", "memory_locked",
                                               "spin_margin_us", "refused")}
    return row


def table(seconds: float, rounds: int, fifo_spin: bool, out: Path) -> list[dict]:
    cpu = str(max(os.sched_getaffinity(0)))
    rows = [
        ("uniaxial", 1024, "normal", "sleep-spin", []),
        ("uniaxial", 1024, f"FIFO {PRIORITY}", "sleep-spin", ["--rt-priority", PRIORITY]),
        ("uniaxial", 1024, f"FIFO {PRIORITY}", "spin", ["--rt-priority", PRIORITY]),
        ("rths-benchmark-2020", 4096, "normal", "sleep-spin", []),
        ("rths-benchmark-2020", 4096, f"FIFO {PRIORITY}", "sleep-spin",
         ["--rt-priority", PRIORITY]),
        ("rths-benchmark-2020", 4096, f"FIFO {PRIORITY}, cpu {cpu}", "sleep-spin",
         ["--rt-priority", PRIORITY, "--cpu", cpu]),
    ]
    results = []
    for i, (name, rate, sched, strategy, extra) in enumerate(rows):
        station = UNIAXIAL if name == "uniaxial" else BENCHMARK
        summary = out / f"row{i}.json"
        argv = [*VC, "run", str(station), "--duration", str(seconds / rounds), "--no-ports",
                "-q", "--strategy", strategy, "--summary-json", str(summary), *extra]
        how = "vcontroller run --rt-priority" if extra else "vcontroller run"
        if strategy == "spin" and extra and fifo_spin:  # the way, benchmark only
            argv = ["chrt", "-f", PRIORITY, *[a for a in argv if a not in extra]]
            how = "chrt -f 50 (outside the command, which refuses it)"
        results.append({"station": name, "rate_hz": rate, "configuration": sched,
                        "strategy": strategy, "how": how, "argv": argv, "summary": summary,
                        "rounds": []})
    for _ in range(rounds):  # interleaved: every configuration sees each stretch of load
        for row in results:
            row["rounds"].append(_measure(row["argv"], row["summary"],
                                          timeout=seconds * 3 + 120))
    return [_combine(row) for row in results]


def _combine(row: dict) -> dict:
    """The rounds of one configuration as one row: ticks and late ticks summed, p50/p99 the
    median of the rounds', max the largest, steal and CPU share summed and averaged."""
    rounds = row.pop("rounds")
    del row["argv"], row["summary"]
    done = [r for r in rounds if "late_ticks" in r]
    if not done:
        return {**row, **rounds[0]}
    ticks = sum(r["ticks"] for r in done)
    late = sum(r["late_ticks"] for r in done)
    return {**row, "ticks": ticks, "late_ticks": late, "late_fraction": late / ticks,
            "lateness_p50_us": statistics.median(r["lateness_p50_us"] for r in done),
            "lateness_p99_us": statistics.median(r["lateness_p99_us"] for r in done),
            "lateness_max_us": max(r["lateness_max_us"] for r in done),
            "steal_ms": sum(r["steal_ms"] for r in done),
            "cpu_share": round(statistics.mean(r["cpu_share"] for r in done), 3),
            "scheduling": done[-1]["scheduling"],
            "rounds": [{k: r[k] for k in ("late_ticks", "lateness_p99_us", "lateness_max_us",
                                         "steal_ms")} for r in done]}


def spin_window(seconds: float, rounds: int, margins: list[float]) -> dict:
    result: dict = {"sleep_overshoot_200us": {}}
    for mode in ("normal", "fifo"):
        proc = subprocess.run([sys.executable, "-c", OVERSHOOT, str(seconds), mode],
                              capture_output=True, text=True, timeout=seconds * 3 + 60)
        result["sleep_overshoot_200us"][mode] = (json.loads(proc.stdout) if proc.returncode == 0
                                                 else {"error": proc.stderr.strip()[-300:]})
    rows = []
    if margins:
        proc = subprocess.run([sys.executable, "-c", MARGIN, str(BENCHMARK), str(seconds),
                               str(rounds), ",".join(str(m) for m in margins)],
                              capture_output=True, text=True, timeout=seconds * 4 + 120)
        if proc.returncode != 0:
            return {**result, "benchmark_4096hz_fifo": {"error": proc.stderr[-500:]}}
        hz = os.sysconf("SC_CLK_TCK")
        for m, chunks in json.loads(proc.stdout).items():
            ticks = sum(c["ticks"] for c in chunks)
            late = sum(c["late_ticks"] for c in chunks)
            rows.append({"spin_margin_us": float(m), "ticks": ticks, "late_ticks": late,
                         "late_fraction": late / ticks,
                         "lateness_p99_us": statistics.median(c["lateness_p99_us"]
                                                              for c in chunks),
                         "lateness_max_us": max(c["lateness_max_us"] for c in chunks),
                         "steal_ms": sum(c["steal_ticks"] for c in chunks) * 1000 // hz})
    result["benchmark_4096hz_fifo"] = rows
    return result


def targets(rows: list[dict]) -> dict:
    def find(rate: int, sched: str) -> dict:
        return next(r for r in rows if r["rate_hz"] == rate and r["configuration"] == sched
                    and r["strategy"] == "sleep-spin")

    fifo1k, normal4k, fifo4k = (find(1024, f"FIFO {PRIORITY}"), find(4096, "normal"),
                                find(4096, f"FIFO {PRIORITY}"))
    ok = all("late_ticks" in r for r in (fifo1k, normal4k, fifo4k))
    if not ok:
        return {"measured": False}
    return {
        "1024_fifo_no_late_tick": fifo1k["late_ticks"] == 0,
        "4096_fifo_late_fraction_le_1e-4": fifo4k["late_fraction"] <= 1e-4,
        "4096_fifo_5x_fewer_late_than_normal": fifo4k["late_ticks"] * 5 <= normal4k["late_ticks"],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=30.0,
                    help="real-time seconds per configuration (default 30)")
    ap.add_argument("--rounds", type=int, default=5,
                    help="split each configuration's seconds into this many runs, "
                    "interleaved with the other configurations' (default 5)")
    ap.add_argument("--quick", action="store_true",
                    help="a short check: 1 s per configuration, no spin-window sweep")
    ap.add_argument("--fifo-spin", action="store_true",
                    help="measure spin under FIFO with chrt -f 50 (the command refuses it)")
    args = ap.parse_args()
    seconds = 1.0 if args.quick else args.seconds
    rounds = 1 if args.quick else max(1, args.rounds)
    with open("/proc/sys/kernel/sched_rt_runtime_us") as f:
        rt_runtime = int(f.read())
    doc: dict = {
        "machine": {"python": platform.python_version(), "cpus": os.cpu_count(),
                    "kernel": platform.release(), "kernel_version": platform.version(),
                    "sched_rt_runtime_us": rt_runtime, "euid": os.geteuid(),
                    "loadavg_before": os.getloadavg()},
        "seconds_per_configuration": seconds, "rounds": rounds,
    }
    with tempfile.TemporaryDirectory() as tmp:
        doc["table"] = table(seconds, rounds, args.fifo_spin, Path(tmp))
        doc["targets"] = targets(doc["table"])
        doc["spin_window"] = spin_window(seconds, rounds, [] if args.quick else [50, 100, 150])
    doc["machine"]["loadavg_after"] = os.getloadavg()
    print(json.dumps(doc, indent=2))


if __name__ == "__main__":
    main()
