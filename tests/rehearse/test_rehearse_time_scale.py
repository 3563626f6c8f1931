"""``vcontroller rehearse --time-scale X``: X times slower than the files say, as ``run
--time-scale`` -- the model's ``[integrator] time_scale`` times X with ``--model``, each port's
ramp time times X with ``--client`` -- on the ideal station, where a slowed test is the same
test (no dynamics), so only the station time per step changes."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
from client_helpers import SDOF, SDOF_STIFFNESS
from rehearse_helpers import IDEAL

from vcontroller import Station

MODEL = """\
[model]
mass = [[1.0]]
stiffness = [[0.0]]
damping = [[0.4]]
[integrator]
type = "central-difference"
dt = 0.01
time_scale = 2.0
[excitation]
initial_displacement = [2.0]
duration = 0.5
[[experimental]]
dof = 0
port_dof = 0
"""
TIMEOUT = 180.0


def rehearse(tmp_path: Path, name: str, *args: str) -> tuple[dict, dict]:
    summary, history = tmp_path / f"{name}.json", tmp_path / f"{name}.csv"
    done = subprocess.run([sys.executable, "-m", "vcontroller", "rehearse", str(IDEAL), "-q",
                           "--summary", str(summary), "--history", str(history), *args],
                          capture_output=True, text=True, timeout=TIMEOUT)
    assert done.returncode == 0, done.stderr
    with history.open() as f:
        rows = list(csv.DictReader(f))
    columns = {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}
    return json.loads(summary.read_text()), columns


def test_model_time_scale_multiplies_the_files(tmp_path: Path) -> None:
    model = tmp_path / "m.toml"
    model.write_text(MODEL)
    sets = ["--set", "specimen.stiffness=[[100.0]]", "--model", str(model)]
    as_file, as_file_h = rehearse(tmp_path, "file", *sets)
    slowed, slowed_h = rehearse(tmp_path, "slowed", *sets, "--time-scale", "5")
    assert as_file["time_scale"] == 2.0 and slowed["time_scale"] == 10.0
    assert as_file["ticks_per_step"] == 20 and slowed["ticks_per_step"] == 102
    station_time = next(k for k in slowed_h if k.startswith("station time"))
    assert np.all(np.diff(slowed_h[station_time]) == 102 / 1024)
    for key in slowed_h:  # the same test: only the station's clock differs
        if key != station_time:
            assert np.array_equal(slowed_h[key], as_file_h[key]), key


def test_client_time_scale_stretches_the_ports_ramps(tmp_path: Path) -> None:
    station = Station.from_file(IDEAL, [SDOF_STIFFNESS], log=lambda line: None)
    ramp = station.runtime.cfg.ports[0].ramp_time  # 0: a trial in one tick
    client = f"{sys.executable} {SDOF} --port {{port}} --duration 1"
    sets = ["--set", SDOF_STIFFNESS, "--client", client]
    _, plain = rehearse(tmp_path, "plain", *sets)
    _, slowed = rehearse(tmp_path, "slowed", *sets, "--time-scale", "3")
    station_time = next(k for k in plain if k.startswith("station time"))
    ticks = np.diff(plain[station_time]) * 1024
    slow_ticks = np.diff(slowed[station_time]) * 1024
    assert len(plain[station_time]) == len(slowed[station_time])
    # every trial's ramp (ramp_time, or the one tick of 0) three times longer: each step
    # takes three times its station time (this client sends two trials a step)
    assert ramp == 0.0 and np.all(ticks == 2)
    assert np.allclose(slow_ticks, 3 * ticks, rtol=0, atol=1e-9)
    for key in plain:
        if key != station_time:
            assert np.array_equal(plain[key], slowed[key]), key


def test_time_scale_must_be_positive(tmp_path: Path) -> None:
    model = tmp_path / "m.toml"
    model.write_text(MODEL)
    done = subprocess.run([sys.executable, "-m", "vcontroller", "rehearse", str(IDEAL),
                           "--model", str(model), "--time-scale", "0"],
                          capture_output=True, text=True, timeout=TIMEOUT)
    assert done.returncode == 1
    assert "--time-scale must be a positive number" in done.stderr
