"""The MAST stability study docs/mast.md shows, run as shown: ``vcontroller sweep`` over
friction.level x the force-rate gain draws the stability map (the uncompensated cases with
friction unstable in rotational DOFs, the compensated ones stable), and ``--boundary
friction.level=0:2`` finds the level at which the uncompensated test turns unstable; the
figure script draws the map from the sweep's results."""

from __future__ import annotations

import csv
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest
from mast_helpers import ROOT

DOC = ROOT / "docs" / "mast.md"


def doc_command(word: str) -> list[str]:
    """The docs/mast.md sweep command whose words include ``word``."""
    for block in re.findall(r"```sh\n(.*?)```", DOC.read_text(), flags=re.S):
        for line in block.splitlines():
            if line.startswith("vcontroller sweep") and word in line:
                return shlex.split(line)
    raise AssertionError(f"docs/mast.md shows no sweep with {word}")


@pytest.fixture
def folder(tmp_path: Path) -> Path:
    for name in ("stations", "calcs", "examples"):
        (tmp_path / name).symlink_to(ROOT / name)
    return tmp_path


def run(words: list[str], cwd: Path) -> str:
    proc = subprocess.run([sys.executable, "-m", "vcontroller", *words[1:]], cwd=cwd,
                          capture_output=True, text=True, timeout=230)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return proc.stdout


def test_the_stability_map(folder: Path) -> None:
    """Without the compensation (gain 0) friction.level 0.5 and 1 are unstable, by a step
    oscillation of a rotational DOF; with gain -3e-11 every level is stable; friction off is
    stable either way.  Then the figure script (the command docs/mast.md shows) draws it."""
    out = run(doc_command("--vary"), folder)
    assert "6 cases" in out and "6 ok (2 unstable)" in out, out
    rows = list(csv.DictReader((folder / "mast-map" / "results.csv").open()))
    for row in rows:
        level, gain = float(row["friction.level"]), float(row["compensator.gain"])
        want_stable = level == 0.0 or gain != 0.0
        assert (row["stable"] == "true") == want_stable, row
        if not want_stable:
            assert re.match(r'step oscillation: the trial of "R[XYZ]"', row["instability"]), row
    proc = subprocess.run([sys.executable, "examples/mast/figures.py", "--map",
                           "mast-map/results.csv", "--out", "figures"], cwd=folder,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert (folder / "figures" / "mast-map.png").stat().st_size > 10_000


def test_the_friction_boundary(folder: Path) -> None:
    """The uncompensated test turns unstable between friction.level 0.25 and 0.5 (0.34 when
    written; the pre-sliding stiffness alone, without the loop's lag, puts RX and RY at
    central difference's limit at 0.47, docs/mast.md)."""
    out = run(doc_command("--boundary"), folder)
    m = re.search(r"boundary of friction.level: ([0-9.]+) \(stable at ([0-9.]+), unstable at "
                  r"([0-9.]+);", out)
    assert m, out
    value, lo, hi = (float(x) for x in m.groups())
    assert 0.25 <= lo < value < hi <= 0.5, out
