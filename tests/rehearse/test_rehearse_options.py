"""``vcontroller rehearse`` options: the real-time clock (the same history as the fast clock
on a deterministic station, paced by the wall clock), ``--record`` (the station's signals in
an HDF5 file), and the choice between ``--model`` and ``--client``."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
from rehearse_helpers import IDEAL

from vcontroller import Station
from vcontroller.hybrid.model import load_model_text
from vcontroller.hybrid.rehearsal import rehearse

SDOF = """\
[model]
mass = [[1.0]]
stiffness = [[0.0]]
damping = [[0.4]]
[integrator]
type = "central-difference"
dt = 0.01
[excitation]
initial_displacement = [2.0]
duration = 0.5
[[experimental]]
dof = 0
port_dof = 0
"""
SETS = ["specimen.stiffness=[[100.0]]"]
RUN_TIMEOUT = 120.0


def run(clock: str, record: str | None = None):
    station = Station.from_file(IDEAL, SETS, log=lambda line: None)
    return rehearse(station, load_model_text(SDOF), clock=clock, record=record)


def test_realtime_clock_gives_the_fast_clocks_history() -> None:
    fast, real = run("fast"), run("realtime")
    for key in ("displacement", "command", "measured", "force", "station_time"):
        assert np.array_equal(fast.history[key], real.history[key]), key
    assert real.summary["clock"] == "realtime" and real.summary["late_ticks"] >= 0
    # 50 steps of 10 ticks at 1024 Hz take their station time on the wall clock
    assert real.summary["wall_s"] >= 500 / 1024 * 0.9


def test_record_writes_the_station_signals(tmp_path: Path) -> None:
    from vcontroller.record import read_recording

    path = tmp_path / "rehearsal.h5"
    r = run("fast", record=str(path))
    assert r.exit_status == 0
    rec = read_recording(path)
    disp = rec.signals["DOF 1 Displacement"]
    assert len(disp) >= 50 * 10  # every tick of the 50 steps
    assert np.max(np.abs(disp)) == np.max(np.abs(r.history["measured"]))


def test_model_or_client_one_of_them(tmp_path: Path) -> None:
    model = tmp_path / "m.toml"
    model.write_text(SDOF)
    for extra in ([], ["--model", str(model), "--client", "true"]):
        done = subprocess.run([sys.executable, "-m", "vcontroller", "rehearse", str(IDEAL),
                               *extra], capture_output=True, text=True, timeout=RUN_TIMEOUT)
        assert done.returncode == 1
        assert "give --model MODEL.toml (rehearsed in process) or --client COMMAND" in \
            done.stderr


def test_time_scale_stretches_each_step_on_the_station() -> None:
    slow = SDOF.replace("dt = 0.01\n", "dt = 0.01\ntime_scale = 10.0\n")
    station = Station.from_file(IDEAL, SETS, log=lambda line: None)
    r = rehearse(station, load_model_text(slow))
    fast = run("fast")
    assert r.summary["ticks_per_step"] == 102 and fast.summary["ticks_per_step"] == 10
    st = r.history["station_time"]
    assert np.all(np.diff(st) == 102 / 1024)  # round(0.1 s x 1024 Hz) ticks a step
    # the ideal rig has no dynamics: the slowed test is the same test
    assert np.array_equal(r.history["displacement"], fast.history["displacement"])
