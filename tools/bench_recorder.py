"""Benchmark the station recorder; prints JSON.

Two runs through the real ``Recorder`` and writer process:

* ``paced``: real time (default 4096 Hz x 30 signals, 0.25 s blocks): what ``write()`` costs
  the loop per block and per tick when the writer is keeping up, the case that matters.
* ``ack``: how soon the writer has a block in the file: per block, the time from ``write()``
  to its acknowledgement (flushed), paced at real time; and after a ``kill -9`` of the writer,
  what the next ``write()`` costs (it must notice and drop, not wait).  The crash tests in
  tests/record count blocks, not milliseconds; these are the milliseconds.
* ``fast``: a long synthetic run (default 30 minutes of 4096 Hz x 20 signals) pushed as fast as
  the writer takes it (``on_full="wait"``): writer throughput, and RSS of the loop process and
  of the writer sampled through the run, to show memory stays flat.

Usage: ``python tools/bench_recorder.py [--minutes 30] [--rate 4096] [--signals 20] ...``
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import resource
import signal
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from vcontroller.record.recorder import Recorder, RecorderError, block_rows_for


def _rss_mb(pid: int | str = "self", field: str = "VmRSS") -> float:
    """Resident set (or its peak, VmHWM) of a process in MiB, from /proc."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return round(int(line.split()[1]) / 1024, 1)
    return float("nan")


def _stats(samples_ns: list[int] | np.ndarray, rows: int) -> dict[str, float]:
    us = np.asarray(samples_ns, dtype=np.float64) / 1000
    return {
        "blocks": len(us),
        "per_block_median_us": round(float(np.median(us)), 1),
        "per_block_p99_us": round(float(np.percentile(us, 99)), 1),
        "per_block_max_us": round(float(us.max()), 1),
        "per_tick_median_us": round(float(np.median(us)) / rows, 4),
    }


def _signals(n: int) -> list[tuple[str, str, str]]:
    kinds = [("Displacement", "mm", "Length"), ("Force", "kN", "Force")]
    return [
        (f"Ch {j // 2 + 1} {kinds[j % 2][0]}", kinds[j % 2][1], kinds[j % 2][2]) for j in range(n)
    ]


def paced(out: Path, rate: int, nsig: int, seconds: float) -> dict[str, object]:
    """Real-time run paced tick by tick like the loop: cost of write() while the writer keeps up."""
    rows = block_rows_for(rate)
    rec = Recorder(out, _signals(nsig), rate, block_rows=rows, attrs={"station": "bench"})
    rec.start()
    block = rec.new_block()
    row = np.random.default_rng(1).standard_normal(1 + nsig)
    costs: list[int] = []
    late = 0
    start = time.monotonic()
    for tick in range(int(seconds * rate) // rows * rows):
        i = tick % rows
        row[0] = tick / rate
        block[i] = row  # what the loop does each tick
        if i == rows - 1:
            t0 = time.perf_counter_ns()
            ok = rec.write(block)
            costs.append(time.perf_counter_ns() - t0)
            assert ok, rec.error
        wait = start + (tick + 1) / rate - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        elif wait < -1e-3:
            late += 1
    rec.close()
    result: dict[str, object] = {
        "rate_hz": rate,
        "signals": nsig,
        "block_rows": rows,
        "block_kib": round(block.nbytes / 1024, 1),
        "dropped_rows": rec.dropped_rows,
        "blocks_over_1ms": sum(c > 1_000_000 for c in costs[1:]),
    }
    result.update(_stats(costs[1:], rows))
    return result


def ack(out: Path, rate: int, nsig: int, blocks: int) -> dict[str, object]:
    """Write-to-acknowledgement latency per block at real time; a killed writer's next write."""
    rows = block_rows_for(rate)
    rec = Recorder(out, _signals(nsig), rate, block_rows=rows, attrs={"station": "bench"})
    rec.start()
    block = np.random.default_rng(3).standard_normal((rows, 1 + nsig))
    latency_ms: list[float] = []
    start = time.monotonic()
    for k in range(blocks):
        block[:, 0] = (np.arange(rows) + k * rows) / rate
        assert rec.write(block), rec.error
        t0 = time.perf_counter()
        while rec.poll():  # until the writer has flushed it
            time.sleep(0.0002)
        latency_ms.append((time.perf_counter() - t0) * 1e3)
        wait = start + (k + 1) * rows / rate - time.monotonic()
        if wait > 0:
            time.sleep(wait)
    assert rec.writer_pid is not None
    pid = rec.writer_pid
    os.kill(pid, signal.SIGKILL)
    stat = Path(f"/proc/{pid}/stat")
    while stat.exists() and stat.read_text().rsplit(")", 1)[1].split()[0] not in "ZX":
        time.sleep(0.001)  # dead (a zombie: the recorder reaps it) and its pipes closed
    t0 = time.perf_counter_ns()
    ok = rec.write(block)
    lost_us = (time.perf_counter_ns() - t0) / 1000
    with contextlib.suppress(RecorderError):
        rec.close()
    lat = np.asarray(latency_ms)
    block_ms = rows / rate * 1e3
    return {
        "rate_hz": rate,
        "signals": nsig,
        "block_ms": round(block_ms, 1),
        "ack_median_ms": round(float(np.median(lat)), 2),
        "ack_p99_ms": round(float(np.percentile(lat, 99)), 2),
        "ack_max_ms": round(float(lat.max()), 2),
        "acked_within_one_block": float(np.mean(lat < block_ms)),
        "write_after_writer_killed_us": round(lost_us, 1),
        "write_after_writer_killed_returned": ok,
    }


def fast(out: Path, rate: int, nsig: int, minutes: float) -> dict[str, object]:
    """As fast as possible: writer throughput and memory over a long recording."""
    rows = block_rows_for(rate)
    rec = Recorder(
        out,
        _signals(nsig),
        rate,
        block_rows=rows,
        on_full="wait",
        attrs={"station": "bench", "station_file": "x" * 20000},
    )
    rec.start()
    assert rec.writer_pid is not None
    block = np.random.default_rng(2).standard_normal((rows, 1 + nsig))
    nblocks = int(minutes * 60 * rate / rows)
    costs = np.zeros(nblocks, dtype=np.int64)  # preallocated: the bench must not grow either
    samples = []
    t_start = time.perf_counter()
    for k in range(nblocks):
        block[:, 0] = (np.arange(rows) + k * rows) / rate
        t0 = time.perf_counter_ns()
        ok = rec.write(block)
        costs[k] = time.perf_counter_ns() - t0
        assert ok, rec.error
        if k % max(1, nblocks // 10) == 0 or k == nblocks - 1:
            samples.append(
                {
                    "station_time_s": round((k + 1) * rows / rate, 1),
                    "loop_rss_mb": _rss_mb(),
                    "writer_rss_mb": _rss_mb(rec.writer_pid),
                }
            )
    writer_hwm = _rss_mb(rec.writer_pid, "VmHWM")
    rec.close()
    wall = time.perf_counter() - t_start
    total_rows = nblocks * rows
    size = out.stat().st_size
    loop_peak = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)
    writer_peak = max(
        writer_hwm, round(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024, 1)
    )
    result: dict[str, object] = {
        "rate_hz": rate,
        "signals": nsig,
        "station_minutes": minutes,
        "rows": total_rows,
        "rows_written": rec.rows_written,
        "wall_s": round(wall, 2),
        "realtime_factor": round(total_rows / rate / wall, 1),
        "writer_rows_per_s": round(total_rows / wall),
        "writer_mib_per_s": round(total_rows * (1 + nsig) * 8 / wall / 2**20, 1),
        "file_mib": round(size / 2**20, 1),
        "write_call_incl_waits": _stats(costs, rows),
        "loop_peak_rss_mb": loop_peak,
        "writer_peak_rss_mb": writer_peak,
        "station_total_peak_rss_mb": round(loop_peak + writer_peak, 1),
        "rss_samples": samples,
    }
    return result


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rate", type=int, default=4096)
    ap.add_argument("--signals", type=int, default=20, help="signals in the long run")
    ap.add_argument("--minutes", type=float, default=30.0, help="station time of the long run")
    ap.add_argument("--paced-signals", type=int, default=30)
    ap.add_argument("--paced-seconds", type=float, default=20.0)
    ap.add_argument("--ack-blocks", type=int, default=40, help="blocks in the latency run")
    ap.add_argument("--dir", type=Path, help="where the files go (default: a temporary dir)")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(dir=args.dir) as tmp:
        report = {
            "python": sys.version.split()[0],
            "paced": paced(
                Path(tmp) / "paced.h5", args.rate, args.paced_signals, args.paced_seconds
            ),
            "ack": ack(Path(tmp) / "ack.h5", args.rate, args.paced_signals, args.ack_blocks),
            "fast": fast(Path(tmp) / "fast.h5", args.rate, args.signals, args.minutes),
        }
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
