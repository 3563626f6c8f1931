"""The predicted margin (vcontroller/hybrid/margin.py, docs/margin.md) against the closed form
of plant-models.md §5.2 on the ideal station with a pure delay, against rehearsals on both
sides of it, and on the RTHS benchmark's case 1."""

from __future__ import annotations

import json

import numpy as np
import pytest
from margin_helpers import (
    BENCH_STATION,
    CASE,
    FULL_SCALE,
    IDEAL,
    K_E,
    K_N,
    SDOF,
    C,
    M,
    closed_form,
)

from vcontroller import Station
from vcontroller.hybrid.margin import Response, predict_margin
from vcontroller.hybrid.model import load_model, load_model_text
from vcontroller.hybrid.rehearsal import rehearse

QUIET = {"log": lambda line: None}


def station(path, sets=()):
    st = Station.from_file(path, list(sets), **QUIET)
    st.startup()
    return st


@pytest.mark.parametrize("delay", [0.0, 0.004, 0.0075])
def test_the_critical_delay_is_the_closed_forms(delay: float) -> None:
    tau, f = closed_form(M, C, K_N, K_E)
    m = predict_margin(station(IDEAL, [f"actuator.delay={delay}"]), load_model(SDOF))
    d = m.critical
    assert d.name == "DOF 1" and len(m.dofs) == 1
    # the station's delay is pure (a fractional delay interpolated between ticks): the
    # critical delay is the DDE's, whatever the station's delay is
    assert d.critical_delay_s == pytest.approx(tau, rel=0.03)
    assert d.frequency_hz == pytest.approx(f, rel=0.03)
    assert d.present_delay_s == pytest.approx(delay, abs=1e-5)
    assert d.delay_margin_s == pytest.approx(tau - delay, abs=0.03 * tau)


def test_the_prediction_agrees_with_rehearsals() -> None:
    model = load_model(SDOF)
    pred = predict_margin(station(IDEAL, ["actuator.delay=0.002"]), model).critical
    verdicts = {}
    for factor in (0.9, 1.1):
        delay = factor * pred.critical_delay_s
        r = rehearse(station(IDEAL, [f"actuator.delay={delay}", *FULL_SCALE]), model)
        verdicts[factor] = r.summary["stable"]
    assert verdicts == {0.9: True, 1.1: False}


@pytest.mark.parametrize("sets, present_ms", [([], 10.4), (['compensator.type="benchmark"'], 4.63)])
def test_benchmark_case1_has_a_margin_at_the_first_mode(sets: list[str],
                                                         present_ms: float) -> None:
    m = predict_margin(station(BENCH_STATION, sets), load_model(CASE[0]))
    d = m.critical
    assert d.name == "Actuator"
    assert d.delay_margin_s > 0
    assert d.frequency_hz == pytest.approx(3.612, rel=0.05)  # plant-models.md §1.3, f1
    # the station's equivalent delay: plant-models.md §1.5's closed-loop figures
    assert d.present_delay_s * 1e3 == pytest.approx(present_ms, rel=0.1)
    assert d.critical_delay_s == pytest.approx(d.present_delay_s + d.delay_margin_s)


TWO = """\
[model]
mass = [[250.0, 0.0], [0.0, 250.0]]
stiffness = [[250000.0, 0.0], [0.0, 250000.0]]
damping = [[10000.0, 0.0], [0.0, 6000.0]]
[integrator]
type = "central-difference"
dt = 0.0009765625
[excitation]
duration = 1.0
[[experimental]]
dof = 0
port_dof = 0
length_factor = 1000.0
force_factor = 0.001
[[experimental]]
dof = 1
port_dof = 1
length_factor = 1000.0
force_factor = 0.001
"""


def test_each_dof_on_its_own_the_most_critical_first() -> None:
    """Two uncoupled storeys on two station DOFs: each DOF's loop is its own SDOF's closed
    form, and the less damped second DOF comes first."""
    sets = ["specimen.stiffness=[[1.0, 0.0], [0.0, 1.0]]", "actuator.delay=0.003"]
    m = predict_margin(station(IDEAL, sets), load_model_text(TWO))
    assert [d.name for d in m.dofs] == ["DOF 2", "DOF 1"]
    for d, c in zip(m.dofs, (6000.0, 10000.0), strict=True):
        tau, _ = closed_form(M, c, K_N, K_E)
        assert d.critical_delay_s == pytest.approx(tau, rel=0.03)
        assert d.delay_margin_s == pytest.approx(tau - 0.003, abs=0.03 * tau)
    assert m.summary()["critical_delay_s"] == m.dofs[0].critical_delay_s


def test_a_given_response_and_no_crossing() -> None:
    """A given G (a pure 5 ms delay) gives the closed form without a test; a stiff
    numerical part (k_n > k_e + the damping's share) has |L| < 1 everywhere: no critical
    delay, stable for any delay."""
    f = np.arange(1, 201) * 0.5
    resp = Response(f, np.exp(-2j * np.pi * f * 0.005), (0.5, 100.0), 1.0, "given")
    st = station(IDEAL)
    d = predict_margin(st, load_model(SDOF), response=resp).critical
    tau, _ = closed_form(M, C, K_N, K_E)
    assert d.critical_delay_s == pytest.approx(tau, rel=0.01)
    assert d.delay_margin_s == pytest.approx(tau - 0.005, rel=0.02)
    stiff = load_model(SDOF, ["model.stiffness=[[3.0e6]]"])
    none = predict_margin(st, stiff, response=resp)
    assert none.critical.critical_delay_s is None and none.critical.delay_margin_s is None
    assert none.critical.peak_loop_gain < 1.0
    assert "stable for any delay" in none.lines()[1]


@pytest.mark.parametrize("path, sets, model", [
    (IDEAL, ["actuator.delay=0.004"], SDOF),
    (BENCH_STATION, [], CASE[0]),
])
def test_a_fitted_filter_gives_the_measured_prediction(path, sets, model) -> None:
    """G as identify's filter plus delay fitted to the measured bins: the same prediction
    within what the fit's residual moves it (a few per cent of the margin)."""
    measured = predict_margin(station(path, sets), load_model(model)).critical
    fitted = predict_margin(station(path, sets), load_model(model), fit=True)
    assert "fitted:" in fitted.responses[0]
    f = fitted.critical
    assert f.critical_delay_s == pytest.approx(measured.critical_delay_s, rel=0.02)
    assert f.frequency_hz == pytest.approx(measured.frequency_hz, rel=0.02)
    assert f.delay_margin_s == pytest.approx(measured.delay_margin_s,
                                             abs=0.03 * measured.critical_delay_s)


def test_the_modal_receptance_is_the_solved_one() -> None:
    """A 60-storey shear chain (two experimental storeys, one with its own mass and damping):
    the state-space eigenvector sum, decomposed once, equals the receptance solved at each
    frequency, to the eigenvectors' rounding."""
    from vcontroller.hybrid.margin import receptance

    n = 60
    k = np.full(n, 2.0e6)
    K = np.diag(k + np.r_[k[1:], 0.0]) - np.diag(k[1:], 1) - np.diag(k[1:], -1)
    mats = {"mass": np.eye(n) * 1000.0, "stiffness": K, "damping": 2e-3 * K + 0.1 * np.eye(n)}
    text = "[model]\n" + "".join(
        f"{name} = {json.dumps(m.tolist())}\n"
        for name, m in mats.items())
    text += """[integrator]
type = "central-difference"
dt = 0.001
[excitation]
duration = 1.0
[[experimental]]
dof = 0
port_dof = 0
[[experimental]]
dof = 30
port_dof = 1
[reference]
mass = [[30.0, 0.0], [0.0, 20.0]]
damping = [[100.0, 0.0], [0.0, 50.0]]
stiffness = [[1.0e6, -2.0e5], [-2.0e5, 5.0e5]]
"""
    model = load_model_text(text)
    from vcontroller.hybrid.margin import experimental_stiffness

    E = experimental_stiffness(model, None, [])
    w = 2 * np.pi * np.geomspace(0.05, 50.0, 300)
    for j in (0, 1):
        solved = receptance(model, j, E, method="solve")(w)
        modal = receptance(model, j, E, method="modal")(w)
        assert np.allclose(modal, solved, rtol=1e-6, atol=1e-6 * np.max(np.abs(solved)))
