"""The stability verdict (docs/rehearsal.md, "The verdict") on real stations: a growing
oscillation seen by the growth watch before a limit powers the station off (exit 3), a
numerically unstable integrator diverging on the ideal rig, the program held by a limit
(the rehearsal stops as an operator would, exit 0), and an accurate run that stays stable."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
from rehearse_helpers import IDEAL, REPO

from vcontroller import Station
from vcontroller.hybrid.model import load_model_text
from vcontroller.hybrid.rehearsal import rehearse

UNIAXIAL = REPO / "stations" / "uniaxial.toml"
RUN_TIMEOUT = 120.0


def sdof(mass: float, dt: float, duration: float, *, damping: float = 0.0, d0: float = 0.0,
         v0: float = 0.0) -> str:
    return f"""\
[model]
mass = [[{mass}]]
stiffness = [[0.0]]
damping = [[{damping}]]
[integrator]
type = "central-difference"
dt = {dt}
[excitation]
initial_displacement = [{d0}]
initial_velocity = [{v0}]
duration = {duration}
[[experimental]]
dof = 0
port_dof = 0
"""


# A stiff specimen (50 kN/mm, 2 Hz with m = 0.32) on the uniaxial actuator: its servo lag
# acts as negative damping, and the oscillation grows until the force limit (450 kN,
# "station power off") ends the test.  The error detector (5 mm, program hold) is widened:
# with the station's tune the error reaches it first, and that limit holds the test instead.
LAGGING = sdof(0.32, 0.01, 10.0, v0=5.0)
LAGGING_SETS = ["specimen.stiffness=[[50.0]]", "limits[2].lower=-50.0", "limits[2].upper=50.0"]


def test_growing_oscillation_is_seen_before_the_station_powers_off(tmp_path: Path) -> None:
    model = tmp_path / "lagging.toml"
    model.write_text(LAGGING)
    cmd = [sys.executable, "-m", "vcontroller", "rehearse", str(UNIAXIAL), "--model",
           str(model), *(a for v in LAGGING_SETS for a in ("--set", v)), "--summary", "s.json",
           "-q"]
    done = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True,
                          timeout=RUN_TIMEOUT)
    assert done.returncode == 3, done.stderr  # a station fault: the power-off limit
    s = json.loads((tmp_path / "s.json").read_text())
    assert s["stable"] is False
    assert s["unstable_dofs"] == ["Ch 1"]
    assert s["instability"].startswith('growing oscillation of the tracking error on "Ch 1"')
    (stop,) = s["stopping_limits"]  # upper or lower: where the growing swing first got to
    assert stop in ('"Ch 1 Force" upper limit 450 -> station power off',
                    '"Ch 1 Force" lower limit -450 -> station power off')
    assert s["limit_trips"] >= 1 and s["station_fault"] is True
    stop_time = s["steps_done"] * s["dt"]
    assert 0.0 < s["onset_s"] < stop_time  # seen while it grew, before the limit acted
    assert s["steps_done"] < s["steps"]  # the rehearsal stopped with the station
    assert "UNSTABLE" in done.stdout and "station fault" in done.stdout


def test_unstable_integrator_diverges_on_the_ideal_rig() -> None:
    # omega dt = 10 x 0.25 = 2.5 > 2: central difference grows about four-fold a step
    station = Station.from_file(IDEAL, ["specimen.stiffness=[[100.0]]"], log=lambda m: None)
    r = rehearse(station, load_model_text(sdof(1.0, 0.25, 50.0, d0=1.0)))
    s = r.summary
    # first seen as the tracking error swinging wider (the ideal rig's never-limiting ±1e15 mm
    # full scale sizes the growth watch's hysteresis as a 10 m span's), then stopped when a
    # trial diverges past that full scale
    assert s["stable"] is False
    assert s["instability"].startswith('growing oscillation of the tracking error on "DOF 1"')
    assert any(": diverged: trial " in sign for sign in s["signs"])
    assert s["unstable_dofs"] == ["DOF 1"]
    assert s["steps_done"] < 40 < s["steps"]
    assert r.exit_status == 0  # no station fault: the rehearsal stopped before the rig did
    assert np.all(np.isfinite(r.history["displacement"]))


def test_program_hold_stops_the_rehearsal() -> None:
    # negative model damping: the response grows until the displacement detector holds
    sets = ["specimen.stiffness=[[100.0]]",
            'limits=[{signal = "DOF 1 Displacement", upper = 5.0, lower = -5.0, '
            'action = "program hold"}]']
    station = Station.from_file(IDEAL, sets, log=lambda m: None)
    r = rehearse(station, load_model_text(sdof(1.0, 0.01, 20.0, damping=-0.4, d0=1.0)))
    s = r.summary
    assert s["stable"] is False and s["limit_trips"] == 1
    assert s["instability"].startswith("the station stopped the test: the program is hold")
    assert '"DOF 1 Displacement" upper limit 5 -> program hold' in s["instability"] or \
        '"DOF 1 Displacement" lower limit -5 -> program hold' in s["instability"]
    assert r.exit_status == 0 and not s["station_fault"]
    assert np.max(np.abs(r.history["measured"])) <= 5.0 + 1e-9  # stopped at the detector
    t_cross = r.history["time"][-1]
    assert s["onset_s"] >= t_cross


def test_accurate_run_is_stable_with_its_metrics() -> None:
    station = Station.from_file(IDEAL, ["specimen.stiffness=[[100.0]]"], log=lambda m: None)
    r = rehearse(station, load_model_text(sdof(1.0, 0.01, 5.0, damping=0.4, d0=1.0)))
    s = r.summary
    assert s["stable"] is True and s["onset_s"] is None and s["unstable_dofs"] == []
    assert s["steps_done"] == s["steps"] == 500
    assert s["J1"] == 0.0 and s["J2"] == 0.0 and s["J4"] is None  # no [reference]
    assert s["peak_force"] == np.max(np.abs(r.history["force"]))
    assert s["energy_error"]["error_J"] == 0.0  # the ideal rig is where it was told
    json.dumps(s)  # every value is JSON
