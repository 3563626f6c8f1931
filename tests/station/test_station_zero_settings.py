"""Zero settings through the station: `vcontroller run stations/uniaxial.toml --set ...` with no
swivel friction, no sensor noise or no loading-train delay runs to its end without a fault, and
the recorded friction is the physical limit (calcs/plant scripts, their zero settings)."""

from __future__ import annotations

import subprocess

import numpy as np
import pytest
from station_helpers import STATIONS, VC

from vcontroller.record import read_recording

UNIAXIAL = str(STATIONS / "uniaxial.toml")
FRICTION = "calculated[3].params"  # "Swivel friction" (friction_lugre.calc)


def run_uniaxial(tmp_path, *sets: str):
    h5 = tmp_path / "run.h5"
    cmd = [*VC, "run", UNIAXIAL, "--clock", "fast", "--duration", "1", "-q", "--no-ports",
           "--record", str(h5)]
    for s in sets:
        cmd += ["--set", s]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "fault" not in proc.stderr and "INVALID" not in proc.stderr, proc.stderr
    return read_recording(h5)


def test_zero_swivel_friction_is_no_friction(tmp_path):
    rec = run_uniaxial(tmp_path, f"{FRICTION}.fc=0", f"{FRICTION}.fs=0", f"{FRICTION}.sigma2=0")
    f, v = rec["Swivel Friction"], rec["Piston Velocity"]
    assert np.max(np.abs(v)) > 10.0  # the sine command moves the piston
    assert np.all(f == 0.0)


def test_zero_dry_friction_leaves_the_viscous_drag(tmp_path):
    rec = run_uniaxial(tmp_path, f"{FRICTION}.fc=0", f"{FRICTION}.fs=0")
    f, v = rec["Swivel Friction"], rec["Piston Velocity"]
    assert np.allclose(f, 0.005 * v, rtol=1e-12, atol=0.0)


@pytest.mark.parametrize(
    "sets",
    [
        ["sensors[0].noise=0", "sensors[1].noise=0"],
        ["calculated[2].params.n=0"],
        [f"{FRICTION}.sigma1=0", f"{FRICTION}.sigma2=0"],
        ["calculated[1].params.zeta_h=0", "calculated[1].params.ctp=0"],
    ],
    ids=["no-noise", "no-delay", "no-friction-damping", "lossless-column"],
)
def test_other_zero_settings_run_without_a_fault(tmp_path, sets):
    rec = run_uniaxial(tmp_path, *sets)
    for name in ("Swivel Friction", "Load Cell Force", "Actuator Displacement"):
        assert np.all(np.isfinite(rec[name])), name
