"""python-control's reading of the same loop gain checks the prediction (docs/margin.md): its
phase margin over the crossover frequency is the delay margin, the critical delay minus the
station's present equivalent delay (-phase(G)/ω), at the same crossing."""

from __future__ import annotations

import json

import pytest
from margin_helpers import BENCH_STATION, CASE, IDEAL, SDOF

from vcontroller import Station
from vcontroller.hybrid.margin import predict_margin
from vcontroller.hybrid.model import load_model


def station(path, sets=()):
    st = Station.from_file(path, list(sets), log=lambda line: None)
    st.startup()
    return st


# the two read the same samples of L: the prediction bisects on its interpolation, python-
# control on its own (splines of the frequency-response data), so they agree to the grid's
# interpolation error, far below the 1 % the boundary sweeps confirm the prediction to
@pytest.mark.parametrize(("path", "sets", "model"), [
    (IDEAL, ["actuator.delay=0.004"], SDOF),
    (BENCH_STATION, [], CASE[0]),
    (BENCH_STATION, ['compensator.type="benchmark"'], CASE[0]),
])
def test_python_control_reads_the_same_delay_margin(path, sets, model) -> None:
    d = predict_margin(station(path, sets), load_model(model)).critical
    pc = d.python_control
    assert pc is not None
    assert pc["crossover_hz"] == pytest.approx(d.frequency_hz, rel=1e-3)
    assert pc["delay_margin_s"] == pytest.approx(d.delay_margin_s, rel=1e-3, abs=1e-6)
    assert json.loads(json.dumps(d.as_dict()))["python_control"] == pc
