"""--rt-priority, --cpu and --require-rt: bad values and combinations refused before anything
starts (exit status 1, one message), and the values' own checks (vcontroller.loop.realtime)."""

from __future__ import annotations

import os

import pytest
from rt_helpers import IDEAL, SDOF, UNIAXIAL, vc

from vcontroller.loop import realtime

BAD = [
    (["--rt-priority", "0"], "--rt-priority 0: SCHED_FIFO priorities go from 1 to 99"),
    (["--rt-priority", "100"], "--rt-priority 100: SCHED_FIFO priorities go from 1 to 99"),
    (["--rt-priority", "high"], "--rt-priority 'high': give an integer SCHED_FIFO priority"),
    (["--cpu", "4096"], "--cpu 4096: not among the CPUs this process may use"),
    (["--cpu", "one"], "--cpu 'one': give one CPU number"),
    (["--require-rt"], "--require-rt needs --rt-priority N and/or --cpu N"),
    (["--rt-priority", "50", "--strategy", "spin"],
     "--rt-priority with --strategy spin is refused: a SCHED_FIFO thread that never sleeps is "
     "throttled by the kernel's real-time bandwidth limit (/proc/sys/kernel/sched_rt_runtime_us"),
    (["--cpu", "0", "--clock", "fast"], "--rt-priority and --cpu set the real-time loop's "
     "scheduling; with --clock fast there is no real-time loop"),
]


@pytest.mark.parametrize(("args", "message"), BAD, ids=[" ".join(a) for a, _ in BAD])
def test_run_refuses_bad_scheduling_options_with_a_message(args, message) -> None:
    proc = vc("run", str(UNIAXIAL), "--duration", "0.1", "--no-ports", "-q", *args)
    assert proc.returncode == 1, proc.stderr
    assert proc.stderr.startswith(f"vcontroller run: {message}"), proc.stderr
    assert len(proc.stderr.splitlines()) == 1  # refused at once: no station was started


def test_rehearse_refuses_spin_under_fifo_and_the_fast_clock() -> None:
    base = ("rehearse", str(IDEAL), "--model", str(SDOF), "-q")
    proc = vc(*base, "--clock", "realtime", "--strategy", "spin", "--rt-priority", "50")
    assert proc.returncode == 1
    assert "vcontroller rehearse: --rt-priority with --strategy spin is refused" in proc.stderr
    assert "sched_rt_runtime_us" in proc.stderr and not proc.stdout
    proc = vc(*base, "--rt-priority", "50")  # rehearse's clock is fast by default
    assert proc.returncode == 1
    assert "with --clock fast there is no real-time loop" in proc.stderr and not proc.stdout


def test_the_values_are_checked_against_the_kernels_ranges() -> None:
    cpu = max(os.sched_getaffinity(0))
    req = realtime.parse_request("50", str(cpu), True)
    assert req == realtime.Request(50, cpu, True)
    assert realtime.parse_request(None, None) == realtime.Request()
    assert realtime.parse_request("99", None, strategy="sleep").priority == 99
    for bad in ("0", "100", "-5", "5.5", ""):
        with pytest.raises(ValueError, match="--rt-priority"):
            realtime.parse_request(bad, None)
    with pytest.raises(ValueError, match="not among the CPUs"):
        realtime.parse_request(None, "-1")


def test_the_scheduling_reads_as_a_line_and_a_status_word() -> None:
    fifo = {"policy": "SCHED_FIFO", "priority": 50, "cpus": [1], "memory_locked": True,
            "refused": [], "requested": {"priority": 50, "cpu": 1, "require": False}}
    assert realtime.describe(fifo) == "SCHED_FIFO priority 50, CPU 1, memory locked"
    assert realtime.compact(fifo) == "FIFO 50 cpu 1 mlock"
    normal = {"policy": "SCHED_OTHER", "priority": 0, "cpus": [0, 1, 2, 5],
              "memory_locked": False, "refused": ["SCHED_FIFO priority 50 (why)"],
              "requested": {"priority": 50, "cpu": None, "require": False}}
    assert realtime.describe(normal) == ("normal (SCHED_OTHER), CPUs 0-2,5, memory not "
                                         "locked; refused: SCHED_FIFO priority 50 (why)")
    assert realtime.compact(normal) == "normal (refused)"
    line = realtime.refusal_line(["SCHED_FIFO priority 50 (no CAP_SYS_NICE)"], False)
    assert "setcap cap_sys_nice,cap_ipc_lock+ep" in line and "ulimit -r 99" in line
    assert line.endswith("going on with normal scheduling (--require-rt stops instead)")
    assert realtime.refusal_line(["CPU 3 (x)"], True).endswith("--require-rt: not running")
