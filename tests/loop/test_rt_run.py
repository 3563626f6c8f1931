"""--rt-priority and --cpu granted (this sandbox runs as root): the loop's thread runs under
SCHED_FIFO on its CPU with its memory locked, read back from the kernel while it runs; the
recorder's writer keeps normal scheduling on every CPU; the summaries and the status line say
what was in force."""

from __future__ import annotations

import json
import os
from pathlib import Path

from rt_helpers import IDEAL, SDOF, UNIAXIAL, Watched, lines_with, loop_cpu, needs_root, vc

pytestmark = needs_root


def test_run_loop_runs_fifo_pinned_and_locked_and_its_writer_does_not(tmp_path: Path) -> None:
    cpu = loop_cpu()
    summary = tmp_path / "run.json"
    run = Watched("run", str(UNIAXIAL), "--duration", "2", "--no-ports", "--rt-priority", "50",
                  "--cpu", str(cpu), "--record", str(tmp_path / "rt.h5"),
                  "--summary-json", str(summary))
    code, _out, err = run.watch()
    assert code == 0, err
    fifo = run.fifo_samples()
    assert fifo, run.seen[-3:]  # the loop's thread (the process's main thread) went FIFO
    assert {s["priority"] for s in fifo} == {50}
    assert all(s["cpus"] == [cpu] and s["locked_kb"] > 0 for s in fifo)
    writers = [c for s in fifo for c in s["children"]]
    assert writers, fifo[-1]  # the recorder's writer: started before, never FIFO nor pinned
    assert all(policy not in (os.SCHED_FIFO, os.SCHED_RR)  # its own (SCHED_BATCH)
               and cpus == sorted(os.sched_getaffinity(0)) for policy, cpus in writers)
    sched = json.loads(summary.read_text())["lateness"]["scheduling"]
    assert sched["policy"] == "SCHED_FIFO" and sched["priority"] == 50
    assert sched["cpus"] == [cpu] and sched["memory_locked"] and sched["gc_frozen"]
    assert sched["refused"] == []
    assert sched["requested"] == {"priority": 50, "cpu": cpu, "require": False}
    assert sched["spin_margin_us"] == 100.0
    assert lines_with(err, "  scheduling: ") == [
        f"  scheduling: SCHED_FIFO priority 50, CPU {cpu}, memory locked"]
    late_line = next(i for i, line in enumerate(err.splitlines()) if "late ticks of" in line)
    assert err.splitlines()[late_line + 1].startswith("  scheduling: ")  # beside the figures
    status = [line for line in err.splitlines() if " Hz  late " in line]
    assert status and all(f"FIFO 50 cpu {cpu} mlock" in line for line in status)


def test_normal_scheduling_is_reported_too(tmp_path: Path) -> None:
    summary = tmp_path / "run.json"
    proc = vc("run", str(UNIAXIAL), "--duration", "0.5", "--no-ports", "-q",
              "--summary-json", str(summary))
    assert proc.returncode == 0, proc.stderr
    sched = json.loads(summary.read_text())["lateness"]["scheduling"]
    assert sched["policy"] == "SCHED_OTHER" and sched["priority"] == 0
    assert not sched["memory_locked"] and sched["refused"] == []
    assert sched["cpus"] == sorted(os.sched_getaffinity(0)) and sched["spin_margin_us"] == 150


def test_rehearse_runs_its_clock_fifo_and_says_so(tmp_path: Path) -> None:
    cpu = loop_cpu()
    summary = tmp_path / "rehearsal.json"
    run = Watched("rehearse", str(IDEAL), "--model", str(SDOF), "--model-set",
                  "excitation.duration=2", "--clock", "realtime", "--rt-priority", "20",
                  "--cpu", str(cpu), "--summary", str(summary), "-q")
    code, out, err = run.watch()
    assert code == 0, err
    assert {s["priority"] for s in run.fifo_samples()} == {20}, (len(run.seen), run.seen[-2:])
    sched = json.loads(summary.read_text())["scheduling"]
    assert (sched["policy"], sched["priority"], sched["cpus"]) == ("SCHED_FIFO", 20, [cpu])
    assert sched["memory_locked"] and sched["refused"] == []
    assert f"  scheduling: SCHED_FIFO priority 20, CPU {cpu}, memory locked" in out


def test_spin_under_a_fifo_priority_from_outside_is_warned_about() -> None:
    """chrt makes the whole command FIFO, which --rt-priority would have refused for spin:
    the loop says so in one line and runs (the summary shows the stalls)."""
    proc = vc("run", str(UNIAXIAL), "--duration", "0.3", "--no-ports", "-q", "--strategy",
              "spin", prefix=["chrt", "-f", "10"])
    assert proc.returncode == 0, proc.stderr
    (line,) = lines_with(proc.stderr, "vcontroller run: real time: ")
    assert line.startswith("vcontroller run: real time: this thread already runs under "
                           "SCHED_FIFO (chrt?) and the strategy is spin")
    (summary,) = lines_with(proc.stderr, "  scheduling: ")
    assert summary.startswith("  scheduling: SCHED_FIFO priority 10, CPU")
    assert summary.endswith(", memory not locked")  # chrt sets the policy only
