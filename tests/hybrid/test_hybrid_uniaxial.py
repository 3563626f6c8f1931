"""issue #4 §4: the same kind of genericClient model against stations/uniaxial.toml.

The station has a servovalve, an actuator, a loading-train delay, swivel friction and sensor
noise.  A 1-DOF model in mm and kN (the port's factors are 1) with enough mass and ground
motion for displacements of tens of mm (≫ the 5 µm / 50 N sensor noise) must complete, and
its force history must show the station:

* every force the client received is the station's own measured "Ch 1 Force" at a tick
  where "Ch 1 Command" equals the client's trial displacement (from the station's recording
  of the same run, bit for bit);
* the measured force lags K·(commanded displacement): the lag, estimated from the client's
  history alone by least squares, matches the servo loop's lag measured in the recording
  (cross-correlation of command and feedback at tick resolution);
* the residual has the sensor's noise level: a robust high-pass estimate from the client's
  history matches the load cell's noise in the recording (and the configured 50 N);
* the same model and estimators against the ideal station find no lag and no noise.

Analysis ``newmark-linear`` (Newmark, one Linear solve per step): with noisy forces a
Newton test at 1e-10 could never converge, and its last trial of each step moves the
actuator, so the recorded force is read right at the end of a motion ramp.
"""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import numpy as np
from hybrid_helpers import IDEAL, UNIAXIAL, InProcessStation, Station, model_args, run_model

from vcontroller.record.reader import read_recording

K_SPEC = 1.19  # kN/mm, uniaxial.toml specimen.stiffness
RATE = 1024
RAMP_S = round(0.05 * RATE) / RATE  # uniaxial.toml ports ramp_time, in whole ticks
NOISE_KN = 0.05  # uniaxial.toml load cell noise
MODEL = ("--mass", "0.05", "--scale", "150")  # ω ≈ 4.9 rad/s; 0.3 g·150/1000 ≈ 0.044 g


def lag_fit(d: np.ndarray, f: np.ndarray) -> dict[str, float]:
    """F ≈ a·d + b·Δd + c·sign(Δd) + e: stiffness a, lag -b/a (in steps), friction c; and a
    robust noise estimate: MAD of the residual's third difference (1, -3, 3, -1: smooth
    errors cancel, white noise grows by √20), which ignores the friction sign flips."""
    dd = np.diff(d, prepend=0.0)
    a_mat = np.column_stack([d, dd, np.sign(dd), np.ones_like(d)])
    coef, *_ = np.linalg.lstsq(a_mat, f, rcond=None)
    resid = f - a_mat @ coef
    third = np.diff(resid, 3) / np.sqrt(20.0)
    noise = float(np.median(np.abs(third - np.median(third))) / 0.6745)
    lag_steps = float(-coef[1] / coef[0]) if coef[0] else 0.0
    return {"k": float(coef[0]), "lag_steps": lag_steps, "friction": float(coef[2]), "noise": noise}


def loop_lag(command: np.ndarray, feedback: np.ndarray) -> float:
    """Ticks by which ``feedback`` lags ``command`` (least squares over shifts, parabolic
    refinement around the best integer shift)."""
    shifts = np.arange(0, 200)
    err = np.array([np.mean((command[: len(command) - s] - feedback[s:]) ** 2) for s in shifts])
    i = int(np.argmin(err))
    if 0 < i < len(err) - 1:
        y0, y1, y2 = err[i - 1], err[i], err[i + 1]
        return i + 0.5 * (y0 - y2) / (y0 - 2 * y1 + y2)
    return float(i)


def test_model_against_uniaxial_station_shows_delay_and_noise(tmp_path: Path) -> None:
    rec_path = tmp_path / "uniaxial.h5"
    args = model_args(1, "newmark-linear", 300, [[K_SPEC]], *MODEL)
    with Station(UNIAXIAL, "--record", str(rec_path)) as st:
        res = run_model(st.port, args, tmp_path / "u.json", station=st)
        st.wait_log(r"ended the session \(DIE\)")
        assert st.stop() == 0
    assert res["status"] == 0 and res["steps"] == 300  # the model completes
    d = np.array(res["disp"])[:, 0]
    f = np.array(res["force"])[:, 0]
    assert np.abs(d).max() > 10.0  # tens of mm: far above the sensor noise

    # The recording may miss blocks of rows if the HDF5 writer drops them (it did on the fast
    # clock, where the station outran it; reported): check what is there, all when complete.
    rec = read_recording(rec_path)
    tick = rec["System Tick Count"].astype(np.int64)
    cmd, x, force = rec["Ch 1 Command"], rec["Ch 1 Displacement"], rec["Ch 1 Force"]
    load_cell = rec["Load Cell Force"]
    first_row: dict[float, int] = {}
    for i, c in enumerate(cmd.tolist()):
        first_row.setdefault(c, i)
    checked = 0
    for di, fi in zip(d.tolist(), f.tolist(), strict=True):
        i = first_row.get(di)
        if i is not None and i > 0 and tick[i - 1] == tick[i] - 1:  # truly the first tick
            # the reply to the query after the trial: the tick the ramp reached the target
            assert force[i] == fi, (di, fi, force[i])
            checked += 1
    assert checked >= 10, checked
    if np.all(np.diff(tick) == 1):  # a complete recording: every step is checked
        assert tick[0] == 0 and checked == len(d), (checked, len(d))

    # the servo loop's lag, measured in the recording while the client drove the station:
    # the longest run of consecutive ticks after the client's first trial
    start = int(np.argmax(np.abs(np.diff(cmd, prepend=cmd[0])) > 0))
    breaks = [start, *(np.nonzero(np.diff(tick[start:]) != 1)[0] + start + 1), len(tick)]
    lo, hi = max(itertools.pairwise(breaks), key=lambda b: b[1] - b[0])
    assert hi - lo > 1500, (lo, hi)
    tau_loop = loop_lag(cmd[lo:hi], x[lo:hi]) / RATE
    assert 0.005 < tau_loop < 0.06, tau_loop

    fit = lag_fit(d, f)
    tau_client = fit["lag_steps"] * RAMP_S  # one motion ramp per step
    assert abs(fit["k"] - K_SPEC) < 0.05 * K_SPEC, fit
    assert tau_client > 0.005, fit  # the force lags the command
    assert 0.6 < tau_client / tau_loop < 1.6, (tau_client, tau_loop, fit)
    assert 1.0 < fit["friction"] < 5.0, fit  # swivel friction, fc 2.5 kN, fs 3.75 kN

    # the load cell's noise (+ quantisation) in the recording: "Ch 1 Force" is the conditioned
    # "Load Cell Force" (sampled one tick later in the tick's order, hence the best shift)
    sensor = min(
        float(
            np.std(
                (force[s:] - load_cell[: len(load_cell) - s])[tick[s:] - tick[: -s or None] == s]
            )
        )
        for s in (0, 1, 2)
    )
    assert 0.8 * NOISE_KN < sensor < 1.2 * NOISE_KN, sensor
    assert 0.6 < fit["noise"] / sensor < 1.7, (fit, sensor)


def test_same_model_against_ideal_station_shows_neither(tmp_path: Path) -> None:
    """The control: the estimators find no lag and no noise where there is none."""
    args = model_args(1, "newmark-linear", 300, [[K_SPEC]], *MODEL)
    with InProcessStation(IDEAL, sets=[f"specimen.stiffness={json.dumps([[K_SPEC]])}"]) as st:
        res = run_model(st.port, args, tmp_path / "i.json", station=st)
    ref = run_model(None, args, tmp_path / "r.json")
    assert res["status"] == 0 and res["disp"] == ref["disp"]
    d = np.array(res["disp"])[:, 0]
    f = np.array(res["force"])[:, 0]
    assert np.abs(d).max() > 10.0
    assert np.array_equal(f, K_SPEC * d)
    fit = lag_fit(d, f)
    assert abs(fit["lag_steps"]) < 1e-9 and fit["noise"] < 1e-9 and abs(fit["friction"]) < 1e-9
