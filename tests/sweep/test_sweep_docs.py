"""docs/sweeps.md, run: every shell line, from a folder that sees the repository's stations,
calcs and examples (the outputs land there), with the venv first on PATH; each printed
block is what the page shows, and the files are the ones it describes."""

from __future__ import annotations

import csv
import json
import subprocess
from pathlib import Path

import pytest
from doc_helpers import repo_view, venv_shell
from sweep_helpers import REPO, blocks_in, section

DOC = REPO / "docs" / "sweeps.md"
TIMEOUT = 300.0


def blocks(lang: str) -> list[str]:
    """The page's blocks but the Dask section's (test_sweep_dask.py runs those)."""
    return blocks_in(section(DOC, "On a Dask cluster")[0], lang)


@pytest.fixture
def folder(tmp_path: Path) -> Path:
    return repo_view(tmp_path)


def shell(line: str, cwd: Path) -> subprocess.CompletedProcess:
    return venv_shell(line, cwd, TIMEOUT, start_new_session=True)


def test_every_shell_line_runs_and_prints_what_the_page_shows(folder: Path) -> None:
    lines = [ln for b in blocks("sh") for ln in b.splitlines() if ln.strip()]
    assert len(lines) == 3
    outs = []
    for line in lines:
        done = shell(line, folder)
        assert done.returncode == 0, f"$ {line}\n{done.stderr[-3000:]}"
        outs.append(done.stdout)
    shown = blocks("text")
    assert outs[0] == shown[0]
    assert outs[2] == shown[1]
    text = (folder / "delay-study" / "results.csv").read_text()
    grid = list(csv.DictReader(text.splitlines()))
    assert len(grid) == 8 and all(r["status"] == "ok" for r in grid)
    growing = {(r["actuator.delay"], r["model.model.damping"]) for r in grid
               if float(r["growth_per_s"]) > 0}
    assert growing == {("0.008", "6000"), ("0.012", "6000"), ("0.012", "10000")}
    assert sorted(p.name for p in (folder / "delay-study").glob("*.png")) == [
        "J2-vs-actuator.delay.png", "J2-vs-model.model.damping.png", "stability-map.png"]
    lhs = json.loads((folder / "lhs-study" / "sweep.json").read_text())
    assert lhs["design"] == "lhs" and lhs["samples"] == 6 and len(lhs["cases"]) == 6
    assert (folder / "lhs-study" / "rms_error-vs-actuator.delay.png").exists()
    assert (folder / "boundary" / "boundary.csv").read_text().splitlines()[0] == \
        "key,value,lo,hi"
