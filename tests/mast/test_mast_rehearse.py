"""The MAST example (examples/mast/model.toml) rehearsed on stations/mast-6dof.toml with the
swivel friction off: the quasi-static test is stable and follows the reference response."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from mast_helpers import ROOT

MODEL = ROOT / "examples" / "mast" / "model.toml"


def test_friction_off_is_stable_and_tracks(tmp_path: Path) -> None:
    """The command docs/mast.md shows.  J2 (the measured X against its command) is the loop's
    tracking: a few % from the actuators' lag at a 10x slowed test; J4 (against the exact
    full-structure reference) adds the hybrid loop's own error, 15 % when written: bounds
    twice those, so a loop that drifts or a DOF map that mixes DOFs fails."""
    summary = tmp_path / "summary.json"
    proc = subprocess.run([sys.executable, "-m", "vcontroller", "rehearse",
                           "stations/mast-6dof.toml", "--model", "examples/mast/model.toml",
                           "--set", "friction.level=0", "-q", "--summary", str(summary)],
                          cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    s = json.loads(summary.read_text())
    assert s["stable"], s
    assert s["unstable_dofs"] == []
    assert s["steps_done"] == s["steps"] == 600
    assert s["experimental_dofs"] == ["X", "Y", "Z", "RX", "RY", "RZ"]
    assert s["J2"] < 8.0 and s["J4"] < 30.0, (s["J2"], s["J4"])
