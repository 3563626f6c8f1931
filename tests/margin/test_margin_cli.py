"""``vcontroller margin``: the human lines, ``--json`` (seconds, the most critical DOF, one
entry per DOF) and bad input refused with a message naming the key (exit status 1)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from margin_helpers import IDEAL, K_E, K_N, SDOF, C, M, closed_form

TIMEOUT = 120.0


def margin(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "vcontroller", "margin", *args],
                          capture_output=True, text=True, timeout=TIMEOUT)


def test_json_has_the_most_critical_dof_and_every_dof(tmp_path: Path) -> None:
    out = tmp_path / "m.json"
    done = margin(str(IDEAL), "--model", str(SDOF), "--set", "actuator.delay=0.004",
                  "--json", str(out), "-q")
    assert done.returncode == 0, done.stderr
    assert done.stderr == ""
    lines = done.stdout.splitlines()
    assert lines[0].startswith("delay margin on Ideal virtual test system: 1 experimental")
    assert lines[1].startswith('  "DOF 1": critical delay 10.8')
    doc = json.loads(out.read_text())
    tau, f = closed_form(M, C, K_N, K_E)
    assert doc["critical_delay_s"] == pytest.approx(tau, rel=0.03)
    assert doc["frequency_hz"] == pytest.approx(f, rel=0.03)
    assert doc["delay_margin_s"] == pytest.approx(tau - 0.004, abs=0.03 * tau)
    assert [d["name"] for d in doc["dofs"]] == ["DOF 1"]
    d = doc["dofs"][0]
    assert d["critical_delay_s"] == doc["critical_delay_s"]
    assert d["crossings"] and all("frequency_hz" in c for c in d["crossings"])
    assert doc["wall_s"] > 0


@pytest.mark.parametrize("args, says", [
    (["--model-set", "integrator.tipe=1"], "key 'integrator.tipe'"),
    (["--set", "actuator.dlay=1"], "unknown key 'dlay' (did you mean 'delay'?)"),
    (["--model-set", "experimental[0].port_dof=3"], "experimental[0].port_dof = 3"),
    (["--amplitude", "-1"], "--amplitude -1"),
    (["--amplitude", "1e16"], 'beyond the full scale of "DOF 1 Displacement"'),
    (["--json", "/nonexistent-folder/m.json"], "cannot write /nonexistent-folder/m.json"),
])
def test_bad_input_is_refused_naming_the_key(args: list[str], says: str) -> None:
    done = margin(str(IDEAL), "--model", str(SDOF), "-q", *args)
    assert done.returncode == 1, done.stdout + done.stderr
    assert says in done.stderr
    assert "Traceback" not in done.stderr


def test_a_model_file_that_is_not_there(tmp_path: Path) -> None:
    done = margin(str(IDEAL), "--model", str(tmp_path / "nope.toml"), "-q")
    assert done.returncode == 1
    assert "cannot read the model file" in done.stderr


def test_an_unknown_experimental_substructure_is_refused() -> None:
    """No [reference] in the model and no specimen stiffness for the port DOF's channel."""
    from dataclasses import replace

    from vcontroller import Station
    from vcontroller.hybrid.margin import MarginError, experimental_stiffness
    from vcontroller.hybrid.model import load_model

    st = Station.from_file(IDEAL, log=lambda line: None)
    dof = replace(st.runtime.cfg.ports[0].dofs[0], channel="Ch 9")
    with pytest.raises(MarginError, match='no stiffness for "Ch 9".*give the model a '
                                          r"\[reference\]"):
        experimental_stiffness(load_model(SDOF), st.runtime, [dof])
