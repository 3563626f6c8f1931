"""docs/rehearsal.md, run: every shell line and the Python snippet, from a folder that sees
the repository's stations, calcs and examples (so the outputs land there, not in the
repository), with the venv first on PATH (``vcontroller`` and ``python`` are the venv's).
The first block prints what the page shows (the wall time aside); the others' outputs are
checked for what the page says of them."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest
from doc_helpers import doc_blocks, repo_view, venv_shell
from rehearse_helpers import REPO

DOC = REPO / "docs" / "rehearsal.md"
TIMEOUT = 300.0


def blocks(lang: str) -> list[str]:
    return doc_blocks(DOC, lang)


@pytest.fixture
def folder(tmp_path: Path) -> Path:
    return repo_view(tmp_path)


def shell(line: str, cwd: Path) -> subprocess.CompletedProcess:
    return venv_shell(line, cwd, TIMEOUT)


def test_every_shell_line_runs(folder: Path) -> None:
    lines = [ln for b in blocks("sh") for ln in b.splitlines() if ln.strip()]
    assert len(lines) == 3
    outs = []
    for line in lines:
        done = shell(line, folder)
        assert done.returncode == 0, f"$ {line}\n{done.stderr[-3000:]}"
        outs.append(done.stdout)
    shown = blocks("text")[0].splitlines()
    got = outs[0].splitlines()
    wall = re.compile(r"\d+\.\d+ s wall")
    assert [wall.sub("W", g) for g in got] == [wall.sub("W", s) for s in shown]
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["stable"] is True and summary["J2"] == 0.0
    header = (folder / "history.csv").read_text().splitlines()[0]
    assert header.startswith("time (s),station time (s),u0 (m),u1 (m),DOF 1 command (mm)")
    bench = json.loads((folder / "benchmark.json").read_text())
    assert bench["stable"] is True and all(bench[f"J{i}"] is not None for i in range(1, 10))
    assert bench["J1"] < 6.0  # "J1 about 4 ms" with the lead compensator (10 without)
    assert sorted(p.name for p in (folder / "plots").iterdir()) == [
        "command-feedback.png", "hysteresis-actuator.png", "reference.png",
        "synchronization.png", "tracking-error.png"]
    assert outs[2].startswith("rehearsal on Ideal virtual test system: stable")
    assert outs[2].splitlines()[1].endswith("): client finished")


def test_python_snippet_prints_what_the_page_says(folder: Path) -> None:
    (snippet,) = blocks("python")
    done = subprocess.run([sys.executable, "-c", snippet], cwd=folder, capture_output=True,
                          text=True, timeout=TIMEOUT)
    assert done.returncode == 0, done.stderr
    assert done.stdout == "True (2001, 2)\n"
