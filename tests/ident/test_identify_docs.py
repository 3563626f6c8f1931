"""docs/identification.md, run: every shell line exits 0 and the report it shows is what the
command prints for the page's data (tests/ident/synth.py's plant, seeds 61-63)."""

from __future__ import annotations

import json
import re
import shlex
import shutil
from pathlib import Path

import numpy as np
import pytest
from ident_helpers import ROOT, evaluate, vcontroller
from synth import plant_data, true_frf, write_csv

DOC = ROOT / "docs" / "identification.md"
NUMBER = re.compile(r"-?\d+(?:\.\d+)?(?:e-?\d+)?")


def blocks(lang: str) -> list[str]:
    found = re.findall(r"^```(\w+)\n(.*?)^```$", DOC.read_text(), flags=re.S | re.M)
    return [body for kind, body in found if kind == lang]


def workdir(tmp_path: Path) -> Path:
    """Copies of stations/ and calcs/ (--into writes beside the station) and the page's runs."""
    for name in ("stations", "calcs"):
        shutil.copytree(ROOT / name, tmp_path / name)
    for i in (1, 2, 3):
        t, u, y = plant_data(1024.0, 20.0, 15.0, 0.7, 7.3e-3, seed=60 + i)
        write_csv(tmp_path / f"run{i}.csv", t, u, y)
    return tmp_path


def run_line(line: str, cwd: Path):
    args = shlex.split(line)
    assert args[0] == "vcontroller", line
    return vcontroller(*args[1:], cwd=cwd)


def same_but_numbers(got: str, want: str) -> bool:
    """The same line, numbers equal to the precision the page prints them with."""
    if NUMBER.sub("#", got) != NUMBER.sub("#", want):
        return False
    for g, w in zip(NUMBER.findall(got), NUMBER.findall(want), strict=True):
        digits = len(w.split(".")[1]) if "." in w and "e" not in w else 0
        shown = 10.0 ** -digits
        # the page rounds to what it shows; a last-digit difference of another BLAS is allowed
        if float(g) != pytest.approx(float(w), rel=0.02, abs=shown):
            return False
    return True


def test_every_shell_line_runs_and_the_report_is_the_pages(tmp_path):
    cwd = workdir(tmp_path)
    shell = blocks("sh")
    assert len(shell) == 2
    outputs = {}
    for block in shell:
        for line in block.splitlines():
            if not line.strip() or line.startswith("#"):
                continue
            p = run_line(line, cwd)
            assert p.returncode == 0, f"{line}\n{p.stdout}\n{p.stderr}"
            outputs[line] = p
    sine = next(p for line, p in outputs.items() if "sine.h5 --input" in line)
    assert "one frequency" not in sine.stderr and "frequency point(s) only (0.5 Hz)" in sine.stderr
    delay = float(re.search(r"delay\s+(\S+) ms", sine.stdout).group(1))
    assert 20.0 < delay < 40.0  # "about 29 ms"
    study = next(p for line, p in outputs.items() if "--station-snippet filter.toml" in line)
    printed = study.stdout.splitlines()
    shown = [ln for ln in blocks("text")[0].splitlines() if ln.strip() != "..."]
    for want in shown:
        assert any(same_but_numbers(got, want) for got in printed), (want, printed)
    for name in ("plant.json", "filter.toml", "plant.png", "stations/uniaxial.identified.toml"):
        assert (cwd / name).exists(), name
    # the page's claim: the fit matches the true FRF within 0.5 % and 0.5° below the bandwidth
    doc = json.loads((cwd / "plant.json").read_text())
    f = np.linspace(0.25, doc["bandwidth_hz"], 200)
    ratio = evaluate(doc, f) / true_frf(f, 15.0, 0.7, 7.3e-3)
    assert np.max(np.abs(np.abs(ratio) - 1)) < 0.005
    assert np.max(np.abs(np.degrees(np.angle(ratio)))) < 0.5
    # and its step as python-control reads it: the true plant's 4.60 % and 22.56 ms (one
    # point of overshoot, two ticks of rise, as tests/ident/test_identify.py holds it)
    assert abs(doc["step"]["overshoot_pct"] - 4.60) < 1.0
    assert abs(doc["step"]["rise_time_s"] - 22.56e-3) < 2.0 / 1024
