"""Helpers for the rehearsal tests: model files, and the same model driven over TCP.

``tcp_rehearsal`` is a genericClient over a real socket built from the rehearsal's own
parts (``GenericClientElement`` and the model's integrator), making the calls
``rehearse`` makes in the same order; against ``vcontroller run`` with the rehearsal's ramp
time it must give the in-process history to the last bit.  ``opensees_two_dof.py`` is the
same two-storey model in openseespy (NewmarkExplicit, the integrator ``central-difference``
is).  A plain module rather than conftest.py, so ``from rehearse_helpers import ...`` is
unambiguous.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hybrid_helpers import MODEL_TIMEOUT, WATCHDOG, connect, kill, recv_exact, wait_closed

from vcontroller.hybrid.integrators import make_integrator
from vcontroller.hybrid.model import HybridModel
from vcontroller.hybrid.rehearsal import GenericClientElement
from vcontroller.ports.base import GET_K_INIT, GET_MASS

REPO = Path(__file__).resolve().parents[2]
HERE = Path(__file__).resolve().parent
IDEAL = REPO / "stations" / "ideal.toml"
BENCH_STATION = REPO / "stations" / "rths-benchmark-2020.toml"
PY = sys.executable
OPENSEES_TWO_DOF = HERE / "opensees_two_dof.py"

# The two-storey model of the identity tests, in the ideal station's own units (mm, kN,
# kN s^2/mm, s: the port passes the numbers through unchanged).  The first storey (200
# kN/mm) is numerical; the second (100 kN/mm) is the station's specimen, between model DOFs
# 0 and 1, so both floors are experimental DOFs (port DOFs 0 and 1).
K2 = [[100.0, -100.0], [-100.0, 100.0]]
TWO_DOF_SETS = [f"specimen.stiffness={json.dumps(K2)}"]
DT = 0.01
STEPS = 300
ALPHA_M = 0.5  # mass-proportional damping C = ALPHA_M M (OpenSees rayleigh(alphaM, 0, 0, 0))


def ground_motion() -> np.ndarray:
    """Ground acceleration at every step (mm/s^2): a 1.25 Hz sine for 2 s, then nothing."""
    t = np.arange(STEPS + 1) * DT
    return np.where(t <= 2.0, 3000.0 * np.sin(2 * np.pi * 1.25 * t), 0.0)


def two_dof_model(tmp: Path, integrator: str = "central-difference") -> Path:
    """The two-storey model file (and its motion CSV) in ``tmp``."""
    t = np.arange(STEPS + 1) * DT
    rows = "\n".join(f"{float(ti)!r},{float(ai)!r}"
                     for ti, ai in zip(t, ground_motion(), strict=True))
    (tmp / "motion.csv").write_text("time,accel\n" + rows + "\n")
    path = tmp / "two-dof.toml"
    path.write_text(f"""\
[model]
mass = [[1.0, 0.0], [0.0, 1.0]]
stiffness = [[200.0, 0.0], [0.0, 0.0]]
damping = [[{ALPHA_M}, 0.0], [0.0, {ALPHA_M}]]

[integrator]
type = "{integrator}"
dt = {DT}

[excitation]
motion = "motion.csv"
influence = [1.0, 1.0]
duration = {STEPS * DT}

[[experimental]]
dof = 0
port_dof = 0

[[experimental]]
dof = 1
port_dof = 1
""")
    return path


def tcp_rehearsal(port: int, model: HybridModel) -> dict[str, np.ndarray]:
    """The model over a real genericClient socket, making rehearse()'s calls in its order."""
    exp = model.experimental
    ix = np.array([e.dof for e in exp])
    n, k = model.n, len(exp)
    sock = connect(port)
    elem = GenericClientElement(k, sock.sendall, lambda size: recv_exact(sock, size))
    elem.setup()
    elem.matrix(GET_MASS)
    k_exp = np.zeros((n, n))
    k_exp[np.ix_(ix, ix)] = elem.matrix(GET_K_INIT)
    integ = make_integrator(model, k_experimental=k_exp)
    now = [0.0]
    forces: list[tuple[float, ...]] = []

    def measure(d: np.ndarray) -> np.ndarray:
        q = elem.trial_force(d[ix].tolist(), integ.v[ix].tolist(), integ.a[ix].tolist(),
                             now[0])
        forces.append(q)
        f = np.zeros(n)
        f[ix] = q
        return f

    integ.start(measure)
    disp = [integ.d.copy()]
    for step in range(1, model.nsteps + 1):
        now[0] = step * model.integrator.dt
        integ.step(measure)
        disp.append(integ.d.copy())
        elem.commit()
    elem.die()
    sock.shutdown(1)
    wait_closed(sock)
    sock.close()
    return {"displacement": np.array(disp), "force": np.array(forces)}


def run_opensees(port: int, out: Path, station=None) -> dict:
    """opensees_two_dof.py against ``port`` in its own process (it holds the interpreter
    while it waits on its socket); a hang kills it and the station and fails the test."""
    cmd = [PY, str(OPENSEES_TWO_DOF), "--port", str(port), "--dt", str(DT), "--steps",
           str(STEPS), "--alpha-m", str(ALPHA_M), "--out", str(out)]
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    WATCHDOG.register(proc)
    try:
        _, stderr = proc.communicate(timeout=MODEL_TIMEOUT)
    except subprocess.TimeoutExpired:
        kill(proc)
        _, stderr = proc.communicate()
        if station is not None:
            station.abort()
        pytest.fail(f"openseespy client hung\n{stderr[-3000:]}")
    if proc.returncode != 0:
        pytest.fail(f"openseespy client failed (exit {proc.returncode})\n{stderr[-3000:]}")
    return json.loads(out.read_text())
