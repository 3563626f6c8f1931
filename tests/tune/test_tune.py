"""`vcontroller tune` on real stations: the loop model, the tune, its outputs and refusals."""

from __future__ import annotations

import json
import tomllib

import numpy as np
import pytest
from tune_helpers import HERE, STATIONS, run_tune

from vcontroller import Station
from vcontroller.tune import loop as lp
from vcontroller.tune import measure

TARGET = 5.0


def test_loop_model_is_the_stations_pidf():
    """loop.py's discrete PIDF (P, I, D on the feedback, F on the command, the forward-loop
    filter, the one-tick feedback read) is the station's: same ticks to rounding."""
    ev: list[str] = []
    st = Station.from_file(HERE / "stations" / "linear.toml", log=ev.append)
    sigs = measure.prepare(st, "Ch 1", ev)
    cap = measure.play(st, sigs, lp.step_input(1024, 1.0, 0.05, 0.3), ev)
    assert cap.completed
    plant = lp.Plant(np.array([0.0, 0.02, 0.018]), np.array([1.0, -1.9, 0.9]), 3, 1024.0)
    y = lp.Loop(plant, lp.Gains(0.5, 2.0, 0.004, 0.002, 150.0)).response(cap.command - cap.center)
    # both sides are the project's own double arithmetic on a ~1 mm signal
    assert np.max(np.abs(y - cap.feedback)) < 1e-9


def test_tuned_loop_against_prediction(uniaxial_tune):
    proc, out = uniaxial_tune
    assert proc.returncode == 0, proc.stderr
    res = json.loads((out / "tune.json").read_text())
    for key in ("P", "I", "D", "F", "overshoot_pct", "bandwidth_hz", "gain_margin_db",
                "phase_margin_deg", "delay_ms"):
        assert key in res
    meas, pred = res["measured"], res["predicted"]
    assert meas["overshoot_pct"] <= TARGET and meas["ramp_overshoot_pct"] <= TARGET
    # the tuned loop on the station against python-control's prediction for the fitted
    # plant: step overshoot (the square wave's edges averaged), bandwidth and margins, 20 %
    for key in ("overshoot_pct", "bandwidth_hz", "gain_margin_db", "phase_margin_deg"):
        assert meas[key] == pytest.approx(pred[key], rel=0.2), key
    assert abs(meas["delay_ms"] - pred["delay_ms"]) <= 0.2 * pred["delay_ms"]
    # P = 1.5 alone overshoots far more (the 44 % step, 19 % ramp)
    assert res["before"]["overshoot_pct"] > 30 and res["before"]["ramp_overshoot_pct"] > 15
    assert "before" in proc.stdout and "after" in proc.stdout
    assert "tuned with: vcontroller tune" in proc.stdout


def test_written_copy_keeps_comments(uniaxial_tune):
    proc, out = uniaxial_tune
    assert proc.returncode == 0, proc.stderr
    res = json.loads((out / "tune.json").read_text())
    old = (STATIONS / "uniaxial.toml").read_text().splitlines()
    new = (out / "tuned.toml").read_text().splitlines()
    mode = tomllib.loads("\n".join(new))["channels"][0]["modes"][0]
    for key in ("P", "I", "D", "F"):
        assert mode[key] == pytest.approx(res[key], rel=1e-5)
    comments = [line for line in old if line.lstrip().startswith("#")]
    assert comments == [line for line in new if line.lstrip().startswith("#")]
    p_line = next(line for line in new if line.strip().startswith("P = ") and "V/mm" in line)
    assert "# V/mm" in p_line
    # it builds (its scripts are relative to the original's folder)
    Station.from_toml((out / "tuned.toml").read_text(), base_dir=STATIONS, log=lambda _m: None)
    assert (out / "tune.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_mistuned_copy_back_to_target(tmp_path, uniaxial_tune):
    """P x 3 (unstable): measured at a lower P, tuned back to the same gains, the target met."""
    key = 'channels["Ch 1"].modes["Displacement"].P=4.5'
    proc = run_tune(str(STATIONS / "uniaxial.toml"), "--channel", "Ch 1", "--set", key,
                    "--json", str(tmp_path / "t.json"))
    assert proc.returncode == 0, proc.stderr
    res = json.loads((tmp_path / "t.json").read_text())
    ref = json.loads((uniaxial_tune[1] / "tune.json").read_text())
    assert res["before"]["P"] == 4.5
    assert res["measured"]["overshoot_pct"] <= TARGET
    assert res["measured"]["ramp_overshoot_pct"] <= TARGET
    assert res["P"] == pytest.approx(ref["P"], rel=0.2)
    assert "unstable at P = 4.5" in proc.stdout


def test_force_channel(tmp_path):
    proc = run_tune(str(STATIONS / "uniaxial.toml"), "--channel", "Ch 1", "--mode", "Force",
                    "--json", str(tmp_path / "f.json"))
    assert proc.returncode == 0, proc.stderr
    res = json.loads((tmp_path / "f.json").read_text())
    assert res["control_mode"] == "Force" and res["unit"] == "kN"
    assert res["I"] > 0  # the mode's integrator is kept
    assert res["measured"]["overshoot_pct"] <= TARGET
    assert res["measured"]["bandwidth_hz"] == pytest.approx(res["predicted"]["bandwidth_hz"],
                                                            rel=0.2)


@pytest.mark.parametrize(("args", "says"), [
    ([str(STATIONS / "ideal.toml"), "--channel", "DOF 1"], "runs open loop"),
    ([str(STATIONS / "uniaxial.toml"), "--channel", "Ch 9"], 'no control channel "Ch 9"'),
    ([str(STATIONS / "uniaxial.toml"), "--channel", "Ch 1", "--mode", "Pressure"],
     'no control mode "Pressure"'),
    ([str(STATIONS / "uniaxial.toml"), "--channel", "Ch 1", "--bandwidth", "-3"],
     "--bandwidth must be a positive frequency"),
    ([str(STATIONS / "uniaxial.toml"), "--channel", "Ch 1", "--overshoot", "-1"],
     "--overshoot must be a percentage"),
    ([str(STATIONS / "uniaxial.toml"), "--channel", "Ch 1", "--mode", "Force",
      "--overshoot", "0"], "--overshoot 0 with an integrator"),
    ([str(STATIONS / "uniaxial.toml"), "--channel", "Ch 1", "--phase-margin", "120"],
     "--phase-margin must be between"),
    (["no-such-station.toml", "--channel", "Ch 1"], "no such file"),
])
def test_refusals(args, says):
    proc = run_tune(*args)
    assert proc.returncode == 1
    assert says in proc.stderr
    assert "Traceback" not in proc.stderr


def test_unreachable_bandwidth_refused():
    proc = run_tune(str(STATIONS / "uniaxial.toml"), "--channel", "Ch 1", "--bandwidth", "400")
    assert proc.returncode == 1
    assert "no PIDF meets bandwidth >= 400 Hz" in proc.stderr
    assert "Traceback" not in proc.stderr
