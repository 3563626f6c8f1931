"""`vcontroller tune` on the RTHS benchmark station: a plant with a loop of its own inside (flat
at low frequency, not integrating), a PI to tune, and a full scale (the benchmark's +-3.8 m
A/D range) whose default test amplitude the actuator's 8.9 kN capacity cannot follow."""

from __future__ import annotations

import json

from tune_helpers import STATIONS, run_tune


def test_the_benchmark_channel_is_tuned_to_target(tmp_path):
    proc = run_tune(str(STATIONS / "rths-benchmark-2020.toml"), "--channel", "Actuator",
                    "--json", str(tmp_path / "t.json"))
    assert proc.returncode == 0, proc.stderr
    res = json.loads((tmp_path / "t.json").read_text())
    meas = res["measured"]
    assert meas["overshoot_pct"] <= 5.0 and meas["ramp_overshoot_pct"] <= 5.0
    # the benchmark's sample PI (P = 0.2, I = 9.5) overshoots a step by about 20 %
    assert res["before"]["overshoot_pct"] > 10.0
    assert res["I"] > 0  # a PI stays a PI: the plant holds a steady error without it
    assert "measured at 3.8 mm" in proc.stdout  # the 15.2 mm default did not hold
