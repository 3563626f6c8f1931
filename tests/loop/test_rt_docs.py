"""docs/realtime.md, run: every shell line from a folder that sees the repository's stations,
examples and tools, the venv first on PATH.  The run's summary lines have the page's shape and
its scheduling line is the page's; the refusal the page quotes is the one a run without the
capabilities prints; the setcap line, run in a scratch copy of the venv, lets the user nobody
take SCHED_FIFO and lock memory; the benchmark's quick check prints its JSON."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest
from rt_helpers import DROP, NOBODY, ROOT, UNIAXIAL, needs_root, vc

sys.path.insert(0, str(ROOT / "tests" / "rehearse"))
from doc_helpers import doc_blocks, repo_view, venv_shell

DOC = ROOT / "docs" / "realtime.md"
pytestmark = needs_root
FIGURES = re.compile(r"\d+(\.\d+)?(e[+-]\d+)?")
LIMITS = re.compile(r"(RLIMIT_\w+) \d+( kB)?")


def lines() -> list[str]:
    return [ln for b in doc_blocks(DOC, "sh") for ln in b.splitlines() if ln.strip()]


@pytest.fixture
def folder(tmp_path: Path) -> Path:
    view = repo_view(tmp_path)
    (view / "tools").symlink_to(ROOT / "tools")
    return view


def test_the_pages_shell_lines(folder: Path) -> None:
    shown = lines()
    assert len(shown) == 7
    if 1 not in os.sched_getaffinity(0):
        pytest.skip("the page pins the loop to CPU 1")
    for line in shown:
        if line.startswith("sudo setcap"):
            continue  # test_the_setcap_line_lets_an_ordinary_user_take_fifo
        done = venv_shell(line, folder, 300)
        assert done.returncode == 0, f"$ {line}\n{done.stderr[-3000:]}"
        if line.startswith("vcontroller run"):
            out = [ln for ln in done.stderr.splitlines() if not re.search(r" Hz  late ", ln)
                   and not ln.startswith("vcontroller: ")]
            page = doc_blocks(DOC, "text")[0].splitlines()
            assert [FIGURES.sub("N", ln) for ln in out] == [FIGURES.sub("N", ln) for ln in page]
            assert out[-1] == page[-1] == ("  scheduling: SCHED_FIFO priority 50, CPU 1, "
                                           "memory locked")
            sched = json.loads((folder / "rt.json").read_text())["lateness"]["scheduling"]
            assert sched["policy"] == "SCHED_FIFO" and sched["cpus"] == [1]
        elif line.startswith("vcontroller rehearse"):
            assert "  scheduling: SCHED_FIFO priority 50, CPUs " in done.stdout
            sched = json.loads((folder / "rehearsal.json").read_text())["scheduling"]
            assert sched["policy"] == "SCHED_FIFO" and sched["memory_locked"]
        elif line == "cat /proc/sys/kernel/sched_rt_runtime_us":
            assert int(done.stdout) in (-1, *range(0, 1_000_001))
        elif line.startswith("python tools/bench_realtime.py"):
            doc = json.loads(done.stdout)
            assert len(doc["table"]) == 6 and "spin is refused" in doc["table"][2]["refused"]
            assert doc["table"][1]["scheduling"]["policy"] == "SCHED_FIFO"


def test_the_quoted_refusal_is_what_a_run_without_the_capabilities_prints() -> None:
    proc = vc("run", str(UNIAXIAL), "--duration", "0.2", "--no-ports", "-q", "--rt-priority",
              "50", "--cpu", str(max(os.sched_getaffinity(0))), prefix=DROP)
    assert proc.returncode == 0, proc.stderr
    said = proc.stderr.splitlines()[0]
    quoted = doc_blocks(DOC, "text")[1].strip()
    assert LIMITS.sub(r"\1 N", said) == LIMITS.sub(r"\1 N", quoted)
    limits = doc_blocks(DOC, "text")[2]
    assert "rtprio   99" in limits and "memlock  unlimited" in limits and "rtprio 99" in said


def test_the_setcap_line_lets_an_ordinary_user_take_fifo() -> None:
    (line,) = [ln for ln in lines() if ln.startswith("sudo setcap")]
    if shutil.which("setcap") is None:
        pytest.skip("no setcap here")
    scratch = Path(tempfile.mkdtemp(prefix="vc-setcap-"))
    try:
        venv = ROOT / ".venv"
        (scratch / ".venv" / "bin").mkdir(parents=True)
        python = scratch / ".venv" / "bin" / "python"
        shutil.copy2(Path(sys.executable).resolve(), python)
        shutil.copy2(venv / "pyvenv.cfg", scratch / ".venv" / "pyvenv.cfg")
        (scratch / ".venv" / "lib").symlink_to(venv / "lib")
        bin_dir = scratch / "bin"
        bin_dir.mkdir()
        if shutil.which("sudo") is None:  # root here: sudo is only the way in
            (bin_dir / "sudo").write_text('#!/bin/sh\nexec "$@"\n')
            (bin_dir / "sudo").chmod(0o755)
        done = venv_shell(f"PATH={bin_dir}:$PATH; {line}", scratch, 60)
        assert done.returncode == 0, done.stderr
        os.chmod(scratch, 0o777)
        summary = scratch / "run.json"
        proc = subprocess.run([*NOBODY, str(python), "-m", "vcontroller", "run", str(UNIAXIAL),
                               "--duration", "0.5", "--no-ports", "-q", "--rt-priority", "50",
                               "--require-rt", "--summary-json", str(summary)],
                              capture_output=True, text=True, timeout=120, cwd=scratch)
        assert proc.returncode == 0, proc.stderr
        sched = json.loads(summary.read_text())["lateness"]["scheduling"]
        assert sched["policy"] == "SCHED_FIFO" and sched["memory_locked"]
        assert sched["refused"] == []
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def test_the_python_snippet(folder: Path) -> None:
    (snippet,) = doc_blocks(DOC, "python")
    (folder / "snippet.py").write_text(snippet)
    done = venv_shell("python snippet.py", folder, 120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("SCHED_FIFO priority 50, CPU")
    assert done.stdout.rstrip().endswith(", memory locked")
