"""A rehearsal equals the same model run over TCP (docs/rehearsal.md, "In process, over
TCP"): the in-process coupling feeds the port session the bytes a genericClient sends, so

* a Python genericClient over a real socket, built from the rehearsal's own element and
  integrator, gives the in-process history to the last bit (both sides are computed here);
* openseespy's genericClient (NewmarkExplicit 0.5, the same scheme as central-difference)
  agrees to round-off: the two programs evaluate the same explicit Newmark recurrence with
  their operations in a different order, a few ulps per step, which a stable recurrence
  carries forward at most linearly: 300 steps x ~10 ulps x 2.2e-16 ~ 1e-12 of the peak, so
  1e-9 of the peak leaves three orders of margin (the JSON floats are repr-exact).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from hybrid_helpers import Station
from rehearse_helpers import (
    DT,
    IDEAL,
    STEPS,
    TWO_DOF_SETS,
    run_opensees,
    tcp_rehearsal,
    two_dof_model,
)

from vcontroller import Station as Facade
from vcontroller.hybrid.model import load_model
from vcontroller.hybrid.rehearsal import rehearse


def in_process(model_path: Path):
    station = Facade.from_file(IDEAL, TWO_DOF_SETS, log=lambda line: None)
    return rehearse(station, load_model(model_path))


def over_tcp_station() -> Station:
    """``vcontroller run`` with the ramp time a rehearsal gives the port (dt x time_scale)."""
    return Station(IDEAL, sets=[*TWO_DOF_SETS, f"ports[0].ramp_time={DT}"])


def test_python_tcp_client_gives_the_in_process_history_bit_for_bit(tmp_path: Path) -> None:
    path = two_dof_model(tmp_path)
    r = in_process(path)
    assert r.summary["steps_done"] == STEPS and r.summary["stable"]
    with over_tcp_station() as st:
        tcp = tcp_rehearsal(st.port, load_model(path))
        st.wait_log(r"ended the session \(DIE\)")
    d_in = r.history["displacement"]
    assert d_in.shape == tcp["displacement"].shape == (STEPS + 1, 2)
    assert np.array_equal(d_in, tcp["displacement"])
    # the force of each step's (only) trial, as the station measured it in process
    assert np.array_equal(r.history["force"], tcp["force"])
    assert np.max(np.abs(d_in)) > 10.0  # the model moved: mm, not round-off


def test_openseespy_generic_client_agrees_to_round_off(tmp_path: Path) -> None:
    path = two_dof_model(tmp_path)
    r = in_process(path)
    with over_tcp_station() as st:
        got = run_opensees(st.port, tmp_path / "opensees.json", st)
    ops = np.array(got["displacement"])
    d_in = r.history["displacement"]
    assert ops.shape == d_in.shape
    peak = np.max(np.abs(ops))
    assert peak > 10.0
    assert np.max(np.abs(ops - d_in)) <= 1e-9 * peak
