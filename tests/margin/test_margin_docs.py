"""docs/margin.md, run: every shell line from a folder that sees the repository's stations,
calcs and examples (so the outputs land there), the venv first on PATH; the first block
prints what the page shows (the wall time aside), the rehearsals give the verdicts it says,
the benchmark lines and the four cases' table are what the command prints, and the Python
snippet prints what the page says."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest
from doc_helpers import doc_blocks, repo_view, venv_shell
from margin_helpers import BENCH_STATION, CASE, REPO

from vcontroller import Station
from vcontroller.hybrid.margin import predict_margin
from vcontroller.hybrid.model import load_model

DOC = REPO / "docs" / "margin.md"
TIMEOUT = 300.0
WALL = re.compile(r"\d+\.\d+ s wall")


def blocks(lang: str) -> list[str]:
    return doc_blocks(DOC, lang)


@pytest.fixture
def folder(tmp_path: Path) -> Path:
    return repo_view(tmp_path)


def shell(line: str, cwd: Path) -> subprocess.CompletedProcess:
    return venv_shell(line, cwd, TIMEOUT)


def table() -> list[list[str]]:
    rows = [ln for ln in DOC.read_text().splitlines() if re.match(r"^\| [1-4] \|", ln)]
    return [[c.strip() for c in ln.strip("|").split("|")] for ln in rows]


def test_every_shell_line_runs(folder: Path) -> None:
    lines = [ln for b in blocks("sh") for ln in b.splitlines() if ln.strip()]
    assert len(lines) == 5
    outs = []
    for line in lines:
        done = shell(line, folder)
        assert done.returncode == 0, f"$ {line}\n{done.stderr[-3000:]}"
        outs.append(done.stdout)
    shown = blocks("text")[0].splitlines()
    assert [WALL.sub("W", g) for g in outs[0].splitlines()] == [WALL.sub("W", s) for s in shown]
    doc = json.loads((folder / "margin.json").read_text())
    assert doc["delay_margin_s"] == pytest.approx(0.00685, abs=5e-6)
    assert json.loads((folder / "stable.json").read_text())["stable"] is True
    unstable = json.loads((folder / "unstable.json").read_text())
    assert unstable["stable"] is False and unstable["onset_s"] < 4.0
    rows = {(r[0], r[1]): r for r in table()}
    for out, controller in ((outs[3], "PI alone"), (outs[4], "lead + PI")):
        r = rows[("1", controller)]
        assert (f'"Actuator": critical delay {r[2]} ms at {r[3]} Hz, present {r[4]} ms, '
                f"margin {r[5]} ms") in out


def test_the_four_cases_table_is_what_the_prediction_gives() -> None:
    rows = table()
    assert len(rows) == 8
    for r in rows:
        sets = ['compensator.type="benchmark"'] if r[1] == "lead + PI" else []
        st = Station.from_file(BENCH_STATION, sets, log=lambda line: None)
        d = predict_margin(st, load_model(CASE[int(r[0]) - 1])).critical
        got = [f"{d.critical_delay_s * 1e3:.2f}", f"{d.frequency_hz:.3f}",
               f"{d.present_delay_s * 1e3:.2f}", f"{d.delay_margin_s * 1e3:.2f}"]
        want = [c.replace("\u2212", "-") for c in r[2:6]]
        # the seeded station gives these to its last digit; a machine's rounding moves
        # them by less than the printed step
        for g, w in zip(got, want, strict=True):
            assert float(g) == pytest.approx(float(w), abs=0.015), (r, got)


def test_the_python_snippet_prints_what_the_page_says() -> None:
    code = blocks("python")[0]
    done = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True,
                          text=True, timeout=TIMEOUT)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "10.85 ms, margin 6.85 ms"
