"""The system refuses: without CAP_SYS_NICE and CAP_IPC_LOCK (root with them dropped from its
bounding set, or the ordinary user nobody), SCHED_FIFO and the memory lock are refused for
real; one line says what and how to allow it, and the run goes on with what it was granted
(the CPU) under normal scheduling, or stops with exit status 1 under --require-rt."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import pytest
from rt_helpers import DROP, IDEAL, NOBODY, SDOF, UNIAXIAL, lines_with, loop_cpu, needs_root, vc

pytestmark = needs_root
SETCAP = "`sudo setcap cap_sys_nice,cap_ipc_lock+ep $(readlink -f .venv/bin/python)`"


def _refusal(err: str, command: str = "run") -> str:
    found = lines_with(err, f"vcontroller {command}: real time: refused ")
    assert len(found) == 1, err  # one line
    return found[0]


def test_refused_fifo_and_lock_are_said_once_and_the_run_goes_on(tmp_path: Path) -> None:
    cpu = loop_cpu()
    summary = tmp_path / "run.json"
    proc = vc("run", str(UNIAXIAL), "--duration", "1", "--no-ports", "-q", "--rt-priority",
              "50", "--cpu", str(cpu), "--summary-json", str(summary), prefix=DROP)
    assert proc.returncode == 0, proc.stderr
    line = _refusal(proc.stderr)
    assert line.startswith("vcontroller run: real time: refused SCHED_FIFO priority 50 (no "
                           "CAP_SYS_NICE and RLIMIT_RTPRIO ")
    assert "; memory lock (no CAP_IPC_LOCK and RLIMIT_MEMLOCK " in line
    assert f"allow it with {SETCAP} or `ulimit -r 99`" in line and "`ulimit -l unlimited`" in line
    assert line.endswith("; going on with normal scheduling (--require-rt stops instead)")
    assert "1.000 s simulated" in proc.stderr and "(duration)" in proc.stderr  # it ran
    sched = json.loads(summary.read_text())["lateness"]["scheduling"]
    assert (sched["policy"], sched["priority"], sched["memory_locked"]) == ("SCHED_OTHER", 0,
                                                                          False)
    assert sched["cpus"] == [cpu]  # what was granted stays
    assert [r.split(" (")[0] for r in sched["refused"]] == ["SCHED_FIFO priority 50",
                                                            "memory lock"]
    assert lines_with(proc.stderr, "  scheduling: ") == [
        f"  scheduling: normal (SCHED_OTHER), CPU {cpu}, memory not locked; refused: "
        + "; ".join(sched["refused"])]


def test_require_rt_stops_before_anything_starts(tmp_path: Path) -> None:
    summary = tmp_path / "run.json"
    record = tmp_path / "rt.h5"
    proc = vc("run", str(UNIAXIAL), "--duration", "1", "-q", "--rt-priority", "50",
              "--require-rt", "--record", str(record), "--summary-json", str(summary),
              prefix=DROP)
    assert proc.returncode == 1
    assert _refusal(proc.stderr).endswith("; --require-rt: not running")
    assert len(proc.stderr.splitlines()) == 1 and "listening" not in proc.stdout
    assert not summary.exists() and not record.exists()


def test_an_ordinary_user_is_refused_the_same_way() -> None:
    out = Path(tempfile.mkdtemp(prefix="vc-rt-"))  # nobody cannot write pytest's tmp_path
    try:
        out.chmod(0o777)
        summary = out / "run.json"
        proc = vc("run", str(UNIAXIAL), "--duration", "0.5", "--no-ports", "-q",
                  "--rt-priority", "10", "--summary-json", str(summary), prefix=NOBODY)
        assert proc.returncode == 0, proc.stderr
        assert _refusal(proc.stderr).startswith(
            "vcontroller run: real time: refused SCHED_FIFO priority 10 (no CAP_SYS_NICE")
        assert json.loads(summary.read_text())["lateness"]["scheduling"]["policy"] == \
            "SCHED_OTHER"
        proc = vc("run", str(UNIAXIAL), "--duration", "0.5", "--no-ports", "-q",
                  "--rt-priority", "10", "--require-rt", prefix=NOBODY)
        assert proc.returncode == 1 and "--require-rt: not running" in proc.stderr
    finally:
        for f in out.iterdir():
            f.unlink()
        out.rmdir()


@pytest.mark.parametrize("require", [False, True])
def test_rehearse_is_refused_the_same_way(tmp_path: Path, require: bool) -> None:
    summary = tmp_path / "rehearsal.json"
    proc = vc("rehearse", str(IDEAL), "--model", str(SDOF), "--model-set",
              "excitation.duration=0.5", "--clock", "realtime", "--rt-priority", "50", "-q",
              "--summary", str(summary), *(["--require-rt"] if require else []), prefix=DROP)
    line = _refusal(proc.stderr, "rehearse")
    if require:
        assert proc.returncode == 1 and line.endswith("--require-rt: not running")
        assert not proc.stdout and not summary.exists()
        return
    assert proc.returncode == 0, proc.stderr
    sched = json.loads(summary.read_text())["scheduling"]
    assert sched["policy"] == "SCHED_OTHER" and len(sched["refused"]) == 2
    assert "  scheduling: normal (SCHED_OTHER)" in proc.stdout


def test_a_cpu_outside_the_commands_affinity_set_is_refused() -> None:
    """taskset leaves the command one CPU and --cpu names another: the command's own set
    decides (this test's would allow it)."""
    cpus = sorted(os.sched_getaffinity(0))
    if len(cpus) < 2:
        pytest.skip("needs two CPUs")
    proc = vc("run", str(UNIAXIAL), "--duration", "0.2", "--no-ports", "-q", "--cpu",
              str(cpus[1]), prefix=["taskset", "-c", str(cpus[0])])
    assert proc.returncode == 1
    assert proc.stderr == (f"vcontroller run: --cpu {cpus[1]}: not among the CPUs this "
                           f"process may use ({cpus[0]})\n")
