"""Open-loop control modes (docs/station-file.md, "Open-loop control modes").

A mode with ``type = "open loop"`` drives the valve with Output = gain x command: no feedback
control, no PIDF, as controllers offer for diagnostics.  The RTHS benchmark station has one,
"Direct", whose gain makes Displacement/Command the benchmark plant's x/u.
"""

from __future__ import annotations

import numpy as np
import pytest
from station_helpers import STATIONS, make_runtime, record, runtime_from_text

from vcontroller.station.config import StationConfigError, load_station, load_station_text
from vcontroller.tune.core import TuneError, tune

BENCH = STATIONS / "rths-benchmark-2020.toml"


def station(scripts, mode_lines: str) -> str:
    return f"""\
[station]
name = "Open loop"
system_rate = 1000
[hydraulics]
startup = "high"
turn_on_time = 0.0
[[signals]]
name = "Pos"
unit = "mm"
min = -500.0
max = 500.0
[[channels]]
name = "Ch"
mode = "Open"
  [[channels.modes]]
  name = "Displacement"
  feedback = "Pos"
  P = 2.0
  [[channels.modes]]
  name = "Open"
  feedback = "Pos"
{mode_lines}
  [channels.command]
  type = "cyclic"
  amplitude = 40.0
  frequency = 2.0
[[calculated]]
name = "Valve"
script = "{scripts['valve'].as_posix()}"
bind = {{ "Valve" = "Ch Output", "Pressure" = 1.0, "Position" = "Pos" }}
"""


def test_open_loop_output_is_gain_times_command_whatever_the_feedback(tmp_path, scripts):
    rt = runtime_from_text(tmp_path, station(scripts, '  type = "open loop"\n  gain = 0.2\n'))
    rec = record(rt, 1000)
    cmd, out = rec["Ch Command"], rec["Ch Output"]
    assert np.array_equal(out, np.clip(0.2 * cmd, -10.0, 10.0))
    assert np.max(np.abs(out)) == 8.0  # 0.2 V/mm x 40 mm, inside +-10 V
    assert np.ptp(rec["Pos"]) > 1.0  # the plant moves; its feedback does not enter the Output
    assert np.array_equal(rec["Ch Error"], cmd - np.concatenate([[0.0], rec["Pos"][:-1]]))


def test_open_loop_output_is_clamped_to_the_valve_span(tmp_path, scripts):
    rt = runtime_from_text(tmp_path, station(scripts, '  type = "open loop"\n  gain = 1.0\n'))
    rec = record(rt, 1000)
    assert np.max(rec["Ch Output"]) == 10.0 and np.min(rec["Ch Output"]) == -10.0


def test_switching_from_an_open_loop_mode_closes_the_loop_again(tmp_path, scripts):
    rt = runtime_from_text(tmp_path, station(scripts, '  type = "open loop"\n  gain = 0.2\n'))
    rt.run(100)
    rt.set_control_mode("Ch", "Displacement")
    rec = record(rt, 10)
    e = rec["Ch Error"]
    assert np.allclose(rec["Ch Output"], np.clip(2.0 * e, -10, 10))  # P = 2 on the error


@pytest.mark.parametrize(("lines", "key", "words"), [
    ('  type = "open loop"\n', "modes[1]", "needs a gain"),
    ('  type = "open loop"\n  gain = 0.1\n  P = 1.0\n', "modes[1].P", "no PIDF"),
    ("  gain = 0.1\n", "modes[1].gain", 'only an "open loop" mode'),
    ('  type = "openloop"\n  gain = 0.1\n', "modes[1].type", 'did you mean "open loop"'),
])
def test_bad_open_loop_modes_are_refused_naming_the_key(tmp_path, scripts, lines, key, words):
    with pytest.raises(StationConfigError) as err:
        load_station_text(station(scripts, lines), tmp_path / "s.toml")
    text = str(err.value)
    assert f"channels[0].{key}" in text and words in text, text


def test_tune_refuses_an_open_loop_mode():
    with pytest.raises(TuneError, match="open loop"):
        tune(BENCH, "Actuator", mode="Direct")


def test_the_benchmark_direct_mode_is_selected_by_set():
    cfg = load_station(BENCH, ['channels[0].mode="Direct"'])
    (direct,) = [m for m in cfg.channels[0].modes if m.name == "Direct"]
    assert cfg.channels[0].mode == "Direct" and direct.open_loop and direct.gain == 0.1


def test_the_benchmark_in_direct_mode_has_the_benchmark_plants_dc_gain():
    """A step held 3 s: Displacement/Command settles at G_p(0) = 1.0075 (plant-models.md
    §1.2).  The step is 524 D/A steps (0.1 V/mm x 1000 x 2^-18 m each), so the D/A's
    quantisation does not change the drive; the sensor noise (0.016 mm) averages out."""
    step = 524 * 1000.0 * 2.0 ** -18  # 1.9989 mm
    rt = make_runtime(BENCH, ['channels[0].mode="Direct"'])
    rt.start()
    rt.set_setpoint("Actuator", step)
    rec = record(rt, 3 * 4096)
    late = slice(2 * 4096, None)
    assert np.all(rec["Actuator Command"][late] == step)
    assert np.all(rec["Actuator Output"][late] == 0.1 * step)  # gain 0.1 V/mm
    assert np.all(rec["Valve Drive"][late] == 0.1 * step)  # the D/A passes it unchanged
    a1b0, a3, b2, ke, gain = 2.1283e13, 3.3, 9.9976e4, 1.19e6, 1.0261
    dc = gain * a1b0 / (b2 * a3 * ke + a1b0)  # G_p(0)
    assert dc == pytest.approx(1.0075, abs=1e-4)
    true = rec["True Displacement"][late]  # the noise-free state
    assert np.mean(true) / step == pytest.approx(dc, rel=1e-6)
    measured = np.mean(rec["Actuator Displacement"][late]) / step
    assert measured == pytest.approx(dc, abs=0.002)
