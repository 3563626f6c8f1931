"""The MAST station's hybrid port serves six DOFs to a real openseespy genericClient (a 6-DOF
element at the crosshead's control point, tests/mast/opensees_mast.py, in its own process)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hybrid_helpers import Station
from mast_helpers import ROOT, STATION

from vcontroller.station.config import load_station

CLIENT = Path(__file__).resolve().parent / "opensees_mast.py"
TARGET = [3.0, -2.0, 0.2, 0.001, -0.0008, 0.002]  # mm and rad


def test_genericclient_six_dofs(tmp_path: Path) -> None:
    """A static analysis loads node 2 with P = K target in 10 increments and holds it 10 more
    steps: the element's resisting force (the station's measured DOF forces and moments, in
    order X Y Z RX RY RZ) must come to P, and its displacement to the target.  Friction off
    (its 8e4 kN mm moments would be the error); what is left: the load cells' 0.2 kN noise
    on 2 m arms (about 1e3 kN mm on a moment) and the loop's tracking lag at each trial."""
    pytest.importorskip("openseespy.opensees")
    k = load_station(STATION).specimen.stiffness
    out = tmp_path / "result.json"
    with Station(STATION, sets=["friction.level=0", "ports[0].ramp_time=0.2"]) as st:
        assert st.port > 0
        proc = subprocess.run([sys.executable, str(CLIENT), "--port", str(st.port), "--k-json",
                               json.dumps(k), "--target", json.dumps(TARGET), "--out",
                               str(out)], cwd=ROOT, capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, proc.stdout + proc.stderr
        log = st.describe()
    assert '6 DOFs -> "X", "Y", "Z", "RX", "RY", "RZ"' in log, log
    result = json.loads(out.read_text())
    load, force = np.array(result["load"]), np.array(result["forces"])
    assert len(result["displacement"]) == 20
    np.testing.assert_allclose(force[:3], load[:3], rtol=0, atol=5.0)  # kN
    np.testing.assert_allclose(force[3:], load[3:], rtol=0, atol=4e3)  # kN mm
    final = np.array(result["displacement"][-1])
    # the soft X-RY / Y-RX column modes take force errors into displacement: 5 % there
    np.testing.assert_allclose(final, TARGET, rtol=0.05, atol=0.0)
