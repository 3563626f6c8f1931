"""examples/rths-benchmark/opensees_case.py: the benchmark case as an openseespy model with a
genericClient, run as its docstring shows (vcontroller rehearse --client), and the model it
builds is the model file's: against the ideal station with the case's experimental spring it
gives the same response as the in-process rehearsal of the same file, to the integrators'
difference (OpenSees's central difference against the file's Chen-Ricles)."""

from __future__ import annotations

import ast
import json
import sys
from pathlib import Path

from doc_helpers import repo_view, venv_shell
from rehearse_helpers import REPO

from vcontroller import Station
from vcontroller.hybrid.model import load_model
from vcontroller.hybrid.rehearsal import rehearse, rehearse_client

SCRIPT = REPO / "examples" / "rths-benchmark" / "opensees_case.py"
CASE = REPO / "examples" / "rths-benchmark" / "case1.toml"


def test_the_docstring_command_runs(tmp_path: Path) -> None:
    doc = ast.get_docstring(ast.parse(SCRIPT.read_text()))
    lines = [ln.strip() for ln in doc.splitlines() if ln.startswith("    ")]
    command = " ".join(ln.rstrip("\\").strip() for ln in lines)
    assert command.startswith("vcontroller rehearse stations/rths-benchmark-2020.toml --client")
    proc = venv_shell(command + " -q", repo_view(tmp_path))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "client finished" in proc.stdout and ": stable" in proc.stdout


def test_the_openseespy_model_is_the_model_files(tmp_path: Path) -> None:
    """Ideal station, K = ke (1.19 kN/mm), the ports' factors m/N: the experimental force is
    ke x exactly, in both runs; only the integrators differ (central difference vs
    Chen-Ricles at 1/4096 s, Omega <= 0.06: a relative period error of 1e-4 at most)."""
    sets = ["specimen.stiffness=[[1.19]]", 'ports[0].dofs[0].length_unit="m"',
            'ports[0].dofs[0].force_unit="N"']
    model = load_model(CASE, ["excitation.duration=12", "reference.mass=[[0.0]]",
                              "reference.damping=[[0.0]]"])
    inproc = rehearse(Station.from_file(REPO / "stations" / "ideal.toml", sets,
                                        log=lambda line: None), model)
    out = tmp_path / "peaks.json"
    r = rehearse_client(Station.from_file(REPO / "stations" / "ideal.toml", sets,
                                          log=lambda line: None),
                        [sys.executable, str(SCRIPT), "--port", "{port}", "--case", str(CASE),
                         "--duration", "12", "--out", str(out)])
    assert r.summary["stable"] and inproc.summary["stable"]
    peaks = json.loads(out.read_text())["peaks_m"]
    ours = abs(inproc.history["displacement"]).max(axis=0)
    for theirs, mine in zip(peaks, ours, strict=True):
        assert abs(theirs - mine) <= 2e-3 * mine, (peaks, ours)
