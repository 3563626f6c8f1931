"""Zero settings through the station: stations/uniaxial.toml with ``--set`` overrides for no
swivel friction, no sensor noise or no loading-train delay runs its second, recorded, without
a fault, and the recorded friction is the physical limit (calcs/plant scripts, their zero
settings).  The station runs in the test process (``vcontroller.Station``, what
``vcontroller run --clock fast --duration 1 --no-ports --record`` runs)."""

from __future__ import annotations

import numpy as np
import pytest
from station_helpers import STATIONS

from vcontroller import Station
from vcontroller.record import read_recording

UNIAXIAL = str(STATIONS / "uniaxial.toml")
FRICTION = "calculated[3].params"  # "Swivel friction" (friction_lugre.calc)


STOPPING = ("interlock", "station power off", "program stop")  # a station fault, docs/running.md


def run_uniaxial(tmp_path, *sets: str):
    """One recorded second; what makes ``vcontroller run`` exit 0 holds: no calculation
    fault, no interlock, no stopping limit tripped (docs/running.md), and the log (its
    stderr) says no fault and no INVALID."""
    h5 = tmp_path / "run.h5"
    log: list[str] = []
    st = Station.from_file(UNIAXIAL, overrides=list(sets), log=log.append)
    with st.record(h5):
        st.run(seconds=1.0)
    text = "\n".join([st.diagnostics, *log])
    stops = [lim for lim in st.limits() if lim.tripped and lim.action in STOPPING]
    assert not st.faults and not st.interlocks and not stops, (st.faults, st.interlocks, stops)
    assert "fault" not in text and "INVALID" not in text, text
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
