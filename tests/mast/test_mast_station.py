"""stations/mast-6dof.toml as a station: it checks and runs from the command line, holds a
commanded 6-DOF pose through its DOF-control calculations, and friction.level scales (0:
removes) every swivel's friction in the load cells."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from mast_helpers import DOFS, ROOT, STATION

from vcontroller.station.build import build_station
from vcontroller.station.config import load_station
from vcontroller.station.runtime import StationRuntime
from vcontroller.station.schema import StationConfigError

VC = [sys.executable, "-m", "vcontroller"]
FEEDBACK = ["X Displacement", "Y Displacement", "Z Displacement", "RX Rotation", "RY Rotation",
            "RZ Rotation"]
FORCES = ["X Force", "Y Force", "Z Force", "RX Moment", "RY Moment", "RZ Moment"]
POSE = {"X": 3.0, "Y": -2.0, "Z": 0.2, "RX": 0.001, "RY": -0.0008, "RZ": 0.002}


def runtime(*sets: str) -> StationRuntime:
    rt = StationRuntime(build_station(load_station(STATION, overrides=list(sets))),
                        log=lambda _m: None)
    rt.start()
    rt.run(1100)  # hydraulics low at 0.5 s, high at 1 s
    assert rt.hsm_state() == "high"
    return rt


def test_check_and_run_from_the_command_line() -> None:
    """The commands the station file's header shows (check; a fast run with friction off)."""
    check = subprocess.run([*VC, "check", str(STATION)], cwd=ROOT, capture_output=True,
                           text=True, timeout=120)
    assert check.returncode == 0, check.stdout + check.stderr
    run = subprocess.run([*VC, "run", "stations/mast-6dof.toml", "--clock", "fast",
                          "--duration", "1", "--no-ports", "--quiet", "--set",
                          "friction.level=0"], cwd=ROOT, capture_output=True, text=True,
                         timeout=300)
    assert run.returncode == 0, run.stdout + run.stderr


def test_the_station_holds_a_commanded_six_dof_pose() -> None:
    """Ramp the six DOF channels to a pose (as a port does) and hold it: the DOF feedback
    (strokes -> least-squares pose) reaches it to the sensors' resolution, and the DOF forces
    are the specimen's K q.  Tolerances: the LVDTs' 5 um noise (about 3 um on a DOF from
    8 of them; 5 um / 2000 mm = 2.5 urad on a rotation), the actuators' tracking error under
    friction (a few um), and for the forces the load cells' noise (0.2 kN) on 2 m arms and
    the swivel friction (10 kN a vertical actuator: 4 x 10 kN x 2000 mm = 8e4 kN mm)."""
    rt = runtime()
    rt.ramp(POSE, 1.0)
    rt.run(1024 + 1024)
    q = np.array(list(POSE.values()))
    samples = []
    for _ in range(64):  # the mean over 1/16 s averages the noise down
        rt.run(1)
        samples.append(rt.read(FEEDBACK + FORCES))
    got = np.mean(samples, axis=0)
    np.testing.assert_allclose(got[:3], q[:3], atol=0.02)
    np.testing.assert_allclose(got[3:6], q[3:], atol=1e-5)
    k = np.array(load_station(STATION).specimen.stiffness)
    expected = k @ q
    np.testing.assert_allclose(got[6:9], expected[:3], atol=25.0)  # 2 x 10 kN friction + noise
    np.testing.assert_allclose(got[9:], expected[3:], atol=1e5)
    assert not rt.interlocks()


def test_friction_level_zero_removes_the_swivel_friction() -> None:
    """The friction does not move the pistons (it acts in the load cells, as in
    stations/uniaxial.toml), so with one seed the same motion runs at every level: each load
    cell's true force differs between friction.level = L and 0 by exactly L x its swivel's
    friction, and at 0 by nothing."""
    runs = {}
    for level in (0.0, 1.0, 0.5):
        rt = runtime(f"friction.level={level}")
        rt.ramp({"X": 2.0, "RX": 0.001, "RZ": -0.001}, 0.5)
        rows = []
        for _ in range(600):
            rt.run(1)
            rows.append(rt.read([f"Act {i} Load" for i in range(1, 9)]
                                + [f"Act {i} Friction" for i in range(1, 9)]))
        runs[level] = np.array(rows)
    friction = runs[1.0][:, 8:]
    assert np.max(np.abs(friction)) > 1.0  # the actuators moved and their swivels rubbed
    np.testing.assert_array_equal(runs[0.0][:, 8:], friction)  # the same motion
    np.testing.assert_allclose(runs[1.0][:, :8] - runs[0.0][:, :8], friction, rtol=0,
                               atol=1e-9)
    np.testing.assert_allclose(runs[0.5][:, :8] - runs[0.0][:, :8], 0.5 * friction, rtol=0,
                               atol=1e-9)


@pytest.mark.parametrize(("station", "value", "message"), [
    (STATION, "-1.0", "friction.level: must be a scale from 0"),
    (ROOT / "stations" / "uniaxial.toml", "1.0", "no calculation of this station reads it"),
])
def test_friction_level_refusals(station, value: str, message: str) -> None:
    with pytest.raises(StationConfigError, match=message):
        load_station(station, overrides=[f"friction.level={value}"])


def test_keys_lists_friction_level() -> None:
    out = subprocess.run([*VC, "keys", str(STATION), "--set", "friction.level=0.5"], cwd=ROOT,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    line = next(x for x in out.stdout.splitlines() if x.startswith("friction.level="))
    assert line.startswith("friction.level=0.5") and "nominal" in line
    assert set(DOFS) <= {c.name for c in load_station(STATION).channels}
