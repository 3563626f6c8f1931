"""The growth watch on a station whose full scale is set wide only so that it never limits
(stations/ideal.toml: ±1e15 mm): its hysteresis is sized as a 10 m span's, so a delay-driven
divergence on the ideal rig is a growing oscillation, not a swing too small to count."""

from __future__ import annotations

from pathlib import Path

from vcontroller import Station
from vcontroller.hybrid.model import load_model
from vcontroller.hybrid.rehearsal import rehearse
from vcontroller.loop.watch import WIDEST_SPAN, GrowthWatch

REPO = Path(__file__).resolve().parents[2]
IDEAL = REPO / "stations" / "ideal.toml"
SDOF_DELAY = REPO / "examples" / "models" / "sdof-delay.toml"


def test_a_never_limiting_full_scale_sizes_the_hysteresis_as_ten_metres() -> None:
    st = Station.from_file(IDEAL, log=lambda line: None)
    (ch,) = GrowthWatch(st.runtime, lambda line: None).channels
    assert ch.floor == 2e-4 * WIDEST_SPAN == 2.0  # mm, not 2e-4 x 2e15


def test_divergence_past_the_critical_delay_is_a_growing_oscillation() -> None:
    # 20 ms, past the model's critical 10.85 ms (examples/models/sdof-delay.toml): the
    # response grows a hundredfold within the first second; before, the ±1e15 mm span made
    # the hysteresis 4e11 mm and the rehearsal ended "stable" at 1e11 mm
    model = load_model(SDOF_DELAY, ["excitation.duration=3"])
    station = Station.from_file(IDEAL, ["actuator.delay=0.02"], log=lambda line: None)
    r = rehearse(station, model)
    assert r.summary["stable"] is False
    assert r.summary["instability"].startswith("growing oscillation of the tracking error")
    assert r.summary["unstable_dofs"] == ["DOF 1"]
    assert r.summary["onset_s"] < 1.0


def test_below_the_critical_delay_it_stays_stable() -> None:
    model = load_model(SDOF_DELAY, ["excitation.duration=3"])
    station = Station.from_file(IDEAL, ["actuator.delay=0.008"], log=lambda line: None)
    r = rehearse(station, model)
    assert r.summary["stable"] is True and r.summary["onset_s"] is None
