"""Every calcs/plant script: checks clean, documents exactly the signals and parameters it
uses, and runs at each station rate on busy inputs without a fault or a non-finite output."""

from __future__ import annotations

import subprocess
import sys
import zlib

import numpy as np
import pytest
from plant_helpers import PLANT, RATES, ROOT, compile_plant, run

SCRIPTS = sorted(p.stem for p in PLANT.glob("*.calc"))
EXPECTED = {
    "actuator", "delay_filter", "friction_coulomb", "friction_lugre", "ideal_actuator",
    "load_cell", "rths_benchmark_plant", "sensor", "servovalve", "specimen_boucwen",
    "specimen_linear", "specimen_spring",
}  # fmt: skip
# a busy, plausible range for each input (system units)
SCALE = {
    "Valve Command": 12.0, "Supply Pressure": 1.0, "Load Pressure": 15.0, "Flow": 5e6,
    "Specimen Force": 200.0, "Velocity": 200.0, "Displacement": 20.0, "Command": 50.0,
    "True": 300.0, "Friction Force": 5.0,
}  # fmt: skip


def test_the_set_of_scripts():
    assert set(SCRIPTS) == EXPECTED


def test_vcontroller_check_is_clean():
    files = [str(PLANT / f"{s}.calc") for s in SCRIPTS]
    exe = ROOT / ".venv" / "bin" / "vcontroller"
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "vcontroller.cli"]
    proc = subprocess.run([*cmd, "check", *files], capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert f"{len(files)} files checked: 0 errors, 0 warnings" in proc.stdout


@pytest.mark.parametrize("name", SCRIPTS)
def test_documentation_matches_the_code(name):
    result = compile_plant(name, 1024)
    docs = result.pragmas.signals
    inputs = {d.name for d in docs if d.direction == "input"}
    outputs = {d.name for d in docs if d.direction == "output"}
    assert inputs == set(result.unit.reads)
    assert outputs == set(result.unit.writes)
    assert all(d.unit for d in docs)
    assert set(result.pragmas.params) == set(result.unit.params)  # every parameter is used
    assert all(p.unit and p.description for p in result.pragmas.params.values())
    text = (PLANT / f"{name}.calc").read_text()
    assert text.startswith(f"// {name}.calc — ")


@pytest.mark.parametrize("rate", RATES)
@pytest.mark.parametrize("name", SCRIPTS)
def test_runs_without_fault(name, rate):
    result = compile_plant(name, rate)
    rng = np.random.default_rng(zlib.crc32(f"{name}@{rate}".encode()))
    n = 2 * rate
    t = np.arange(n) / rate
    inputs = {}
    for sig in result.unit.reads:
        amp = SCALE.get(sig, 10.0)
        base = amp * np.sin(2 * np.pi * rng.uniform(0.2, 8.0) * t + rng.uniform(0, 6))
        steps = np.repeat(rng.uniform(-amp, amp, n // 256 + 1), 256)[:n]
        inputs[sig] = np.where(t < 1.0, base, steps)
    if "Supply Pressure" in inputs:
        inputs["Supply Pressure"] = np.clip(np.abs(inputs["Supply Pressure"]), 0.0, 1.0)
    out = run(name, rate, n, inputs)
    for key, values in out.items():
        assert np.all(np.isfinite(values)), key
