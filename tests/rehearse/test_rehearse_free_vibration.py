"""Free vibration through the whole rehearsal path (``vcontroller rehearse`` on
stations/ideal.toml, its history CSV read back) against the integrator's closed form.

The ideal station measures force = K d exactly, so the hybrid loop is the integrator's own
linear recurrence: after its first step the displacement of a free SDOF satisfies exactly
d[n+1] = 2 rho cos(theta) d[n] - rho^2 d[n-1], where rho e^(+-i theta) is the complex
eigenvalue pair of the scheme's amplification matrix (integrators.amplification).  The
period 2 pi dt / theta and the decay rho per step are fitted from the history by least
squares; both sides are double-precision evaluations of the same recurrence, so they agree
to round-off of the history's values (printed with 17 digits): 1e-9 relative leaves
orders of margin.
"""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rehearse_helpers import IDEAL

from vcontroller.hybrid.integrators import amplification

OMEGA = 10.0  # rad/s: k = 100 kN/mm on the station, m = 1
ZETA = 0.02
DT = 0.02
RUN_TIMEOUT = 120.0


def sdof(tmp: Path, integrator: str) -> Path:
    path = tmp / "sdof.toml"
    path.write_text(f"""\
[model]
mass = [[1.0]]
stiffness = [[0.0]]                  # the whole spring is the station's specimen
damping = [[{2 * ZETA * OMEGA}]]

[integrator]
type = "{integrator}"
dt = {DT}

[excitation]
initial_displacement = [10.0]        # mm, released at rest
duration = 12.0

[[experimental]]
dof = 0
port_dof = 0

[reference]
stiffness = [[{OMEGA**2}]]
""")
    return path


def rehearse_cli(tmp: Path, *args: str) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "vcontroller", "rehearse", *args]
    return subprocess.run(cmd, cwd=tmp, capture_output=True, text=True, timeout=RUN_TIMEOUT)


@pytest.mark.parametrize("integrator", ["central-difference", "chen-ricles"])
def test_free_vibration_period_and_decay_are_the_schemes(tmp_path: Path,
                                                         integrator: str) -> None:
    model = sdof(tmp_path, integrator)
    done = rehearse_cli(tmp_path, str(IDEAL), "--model", str(model), "--set",
                        f"specimen.stiffness=[[{OMEGA**2}]]", "--summary", "s.json",
                        "--history", "h.csv", "-q")
    assert done.returncode == 0, done.stderr
    assert "stable" in done.stdout
    with open(tmp_path / "h.csv", newline="") as f:
        rows = list(csv.reader(f))
    header = rows[0]
    assert header[:3] == ["time (s)", "station time (s)", "u0 (model length)"]
    assert header[3:] == ["DOF 1 command (mm)", "DOF 1 displacement (mm)", "DOF 1 force (kN)"]
    data = np.array(rows[1:], dtype=float)
    d = data[:, 2]
    assert len(d) == round(12.0 / DT) + 1
    assert np.array_equal(data[:, 4], data[:, 3])  # the ideal rig reaches every command
    assert np.allclose(data[:, 5], OMEGA**2 * data[:, 4], rtol=1e-12, atol=0)
    amp = amplification(integrator, OMEGA * DT, ZETA)
    eig = np.linalg.eigvals(amp)
    lam = eig[np.argmax(np.abs(eig.imag))]
    rho, theta = abs(lam), abs(np.angle(lam))
    x = np.column_stack([d[2:-1], d[1:-2]])
    (p, q), *_ = np.linalg.lstsq(x, d[3:], rcond=None)
    fit_rho, fit_theta = math.sqrt(-q), math.acos(p / (2 * math.sqrt(-q)))
    assert fit_theta == pytest.approx(theta, rel=1e-9)  # period 2 pi dt / theta
    assert fit_rho == pytest.approx(rho, rel=1e-9)  # decay per step
    summary = json.loads((tmp_path / "s.json").read_text())
    assert summary["stable"] is True and summary["onset_s"] is None
    assert summary["unstable_dofs"] == []
    # the reference is the exact response: the scheme's period error is what J4 sees (an
    # inaccurate test is still a stable one)
    assert summary["J4"] is not None and summary["J4"] > 0.0
    assert summary["J2"] == 0.0 and summary["peak_error"] == 0.0


def test_bad_model_file_exits_1_naming_key_and_line(tmp_path: Path) -> None:
    model = sdof(tmp_path, "leapfrog")
    done = rehearse_cli(tmp_path, str(IDEAL), "--model", str(model))
    assert done.returncode == 1
    assert f"{model}:7: key 'integrator.type'" in done.stderr, done.stderr
    assert done.stdout == ""


def test_model_that_does_not_fit_the_port_exits_1(tmp_path: Path) -> None:
    model = sdof(tmp_path, "central-difference")
    model.write_text(model.read_text().replace("port_dof = 0", "port_dof = 3"))
    done = rehearse_cli(tmp_path, str(IDEAL), "--model", str(model))
    assert done.returncode == 1
    assert "experimental[0].port_dof = 3: the station's port maps 1 DOF(s)" in done.stderr

