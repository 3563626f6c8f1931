"""`vcontroller identify` against plants known only as data (docs/identification.md).

The plant: K·wn²/(s² + 2ζwn s + wn²)·e^{−sτ}, fn = 15 Hz, ζ = 0.7, τ = 7.3 ms (7.475 ticks
at 1024 Hz, a fractional-sample delay), driven by band-limited noise, 1 % output noise.
Tolerances: the delay within 1 ms and the FRF within 3 % and 3° below the bandwidth are what
a rehearsal filter must meet (the issue's acceptance); a 1 % noise floor bounds the held-out
NRMSE from below, so the tests allow it 3 %.
"""

from __future__ import annotations

import json
import math
import re
import shutil

import numpy as np
import pytest
from ident_helpers import (
    ROOT,
    env,
    evaluate,
    identify_json,
    identify_main,
    identify_process,
    vcontroller,
    write_recording,
)
from synth import excitation, plant_data, respond, true_frf, write_csv

FN, ZETA, TAU, RATE = 15.0, 0.7, 7.3e-3, 1024.0
BW = 15.0  # the plant's -3 dB bandwidth is 15.0 Hz (ζ = 0.7)


def assert_plant(doc: dict, *, gain: float = 1.0, fmax: float | None = None) -> None:
    """Delay within 1 ms; FRF from the JSON within 3 % and 3° of the true one to fmax."""
    assert abs(doc["delay_s"] - TAU) < 1e-3, doc["delay_s"]
    top = fmax if fmax is not None else doc["bandwidth_hz"]
    f = np.linspace(0.25, top, 120)
    H = evaluate(doc, f)
    T = true_frf(f, FN, ZETA, TAU, gain)
    assert np.max(np.abs(np.abs(H) / np.abs(T) - 1)) < 0.03
    assert np.max(np.abs(np.degrees(np.angle(H / T)))) < 3.0


@pytest.fixture(scope="module")
def plant_csv(tmp_path_factory):
    path = tmp_path_factory.mktemp("plant") / "plant.csv"
    t, u, y = plant_data(RATE, 40.0, FN, ZETA, TAU, seed=3)
    return write_csv(path, t, u, y)


def test_second_order_plant_gives_back_delay_and_frf(plant_csv, tmp_path):
    doc = identify_json(tmp_path, [plant_csv])
    for key in ("rate_hz", "delay_s", "num", "den", "dc_gain", "bandwidth_hz", "quality"):
        assert key in doc
    assert doc["rate_hz"] == RATE
    assert doc["den"][0] == 1.0
    assert abs(doc["bandwidth_hz"] - BW) < 0.5
    assert abs(doc["dc_gain"] - 1.0) < 0.01
    assert_plant(doc)
    q = doc["quality"]
    assert q["nrmse_heldout"] < 0.03 and q["nrmse_heldout_samples"] > 0.25 * 40 * RATE
    assert q["frf_mag_error_max_below_bw"] < 0.03
    assert q["frf_phase_error_deg_max_below_bw"] < 3.0
    assert doc["order"]["chosen_by"] == "BIC"
    assert doc["validation"] and doc["estimation"] != doc["validation"]


def test_step_info_is_the_true_plants(plant_csv, tmp_path):
    """python-control's step info of the fitted model against the true plant's step
    (ζ = 0.7: 4.60 % overshoot, 22.56 ms 10-90 % rise, from scipy on a fine grid): read on the
    tick grid (0.98 ms) of a fit within 3 % and 3° of the plant, so two ticks of rise time
    and one point of overshoot."""
    from scipy.signal import step

    wn = 2 * math.pi * FN
    t = np.linspace(0.0, 0.5, 200001)
    _, y = step(([wn**2], [1.0, 2 * ZETA * wn, wn**2]), T=t)
    overshoot = (y.max() - 1.0) * 100
    rise = t[np.argmax(y >= 0.9)] - t[np.argmax(y >= 0.1)]
    doc = identify_json(tmp_path, [plant_csv])
    got = doc["step"]
    assert abs(got["overshoot_pct"] - overshoot) < 1.0, (got, overshoot)
    assert abs(got["rise_time_s"] - rise) < 2.0 / RATE, (got, rise)
    assert got["settling_time_s"] > got["rise_time_s"]
    # the peak is the overshoot over the model's own final value, its DC gain
    assert got["peak"] == pytest.approx((1.0 + got["overshoot_pct"] / 100) * doc["dc_gain"],
                                        rel=1e-6)


def test_json_convention_is_the_models_own_frf(plant_csv, tmp_path):
    """The JSON's num/den/delay, evaluated by the documented formula, are the fitted model:
    the report's FRF error recomputed from them agrees with what the command reports."""
    from vcontroller.ident import identify

    ident = identify([plant_csv], "Ch 1 Command", "Ch 1 Displacement")
    doc = json.loads(json.dumps(ident.to_json()))
    f = ident.frf.f[ident.band]
    Hm = ident.frf.H[ident.band]
    rel = np.abs(evaluate(doc, f) - Hm) / np.abs(Hm)
    assert math.isclose(float(np.sqrt(np.mean(rel**2))), doc["quality"]["frf_rel_error_rms"],
                        rel_tol=1e-9)
    # a sign slip (z instead of z^-1, or e^{+jωτ}) would miss the true FRF by far
    wrong = dict(doc, delay_s=-doc["delay_s"])
    assert np.max(np.abs(evaluate(wrong, f[:40]) / true_frf(f[:40], FN, ZETA, TAU) - 1)) > 0.1


def test_given_order_and_delay(plant_csv, tmp_path):
    doc = identify_json(tmp_path, [plant_csv], "--order", "2,2", "--delay", "0.0073")
    assert (doc["order"]["nb"], doc["order"]["na"]) == (2, 2)
    assert len(doc["num"]) == 3 and len(doc["den"]) == 3
    assert doc["delay_s"] == 0.0073
    assert doc["order"]["chosen_by"] == "given"
    assert_plant(doc)


def test_tab_separated_units_in_second_row(tmp_path):
    t, u, y = plant_data(RATE, 30.0, FN, ZETA, TAU, seed=4)
    path = write_csv(tmp_path / "run.txt", t * 1e3, u, y, delim="\t",
                     names=("Time", "Ch 1 Command", "Ch 1 Displacement"),
                     units_row=("ms", "mm", "mm"))
    doc = identify_json(tmp_path, [path])
    assert doc["rate_hz"] == RATE
    assert doc["input"]["unit"] == "mm" and doc["output"]["unit"] == "mm"
    assert_plant(doc)


def test_uneven_time_stamps_are_resampled(tmp_path):
    """Stamps jitter by up to ±20 % of a period; values are the signals at those instants."""
    over = 8
    t8, u8, y8 = plant_data(RATE * over, 30.0, FN, ZETA, TAU, seed=5, band=80.0)
    rng = np.random.default_rng(7)
    k = np.arange(int(30.0 * RATE) - 1)
    ts = (k + rng.uniform(-0.2, 0.2, len(k))) / RATE
    ts[0] = 0.0
    path = write_csv(tmp_path / "uneven.csv", ts, np.interp(ts, t8, u8), np.interp(ts, t8, y8))
    doc = identify_json(tmp_path, [path])
    assert any("uneven time stamps" in w for w in doc["warnings"])
    assert doc["rate_hz"] == RATE
    assert_plant(doc)


def test_dropouts_nan_and_missing_rows(tmp_path):
    t, u, y = plant_data(RATE, 40.0, FN, ZETA, TAU, seed=6)
    y = y.copy()
    y[5000:5100] = np.nan  # a NaN burst
    u[20000] = np.nan
    keep = np.ones(len(t), bool)
    keep[30000:30500] = False  # half a second of missing rows
    path = write_csv(tmp_path / "gaps.csv", t[keep], u[keep], y[keep])
    doc = identify_json(tmp_path, [path])
    note = next(w for w in doc["warnings"] if "dropout" in w)
    assert int(re.search(r"(\d+) dropout", note).group(1)) == 3
    assert int(re.search(r"(\d+) sample", note).group(1)) == 100 + 1 + 500
    assert_plant(doc)


def test_offsets_and_trend_are_removed(tmp_path):
    t, u, y = plant_data(RATE, 40.0, FN, ZETA, TAU, seed=8)
    path = write_csv(tmp_path / "drift.csv", t, u - 3.0, y + 5.0 + 0.05 * t)
    doc = identify_json(tmp_path, [path])
    assert abs(doc["dc_gain"] - 1.0) < 0.02
    assert_plant(doc)
    assert doc["quality"]["nrmse_heldout"] < 0.03


def test_clipped_output_is_excluded(tmp_path):
    t, u, y = plant_data(RATE, 60.0, FN, ZETA, TAU, seed=9)
    top = 0.9 * y.max()
    clipped = np.minimum(y, top)
    path = write_csv(tmp_path / "clip.csv", t, u, clipped)
    doc = identify_json(tmp_path, [path])
    assert any("output clipped" in w for w in doc["warnings"])
    assert_plant(doc)


def test_clip_rule_spares_a_slow_quantised_peak():
    """An LVDT's last bit makes a slow sine dwell on its top level: that is not clipping."""
    from vcontroller.ident.data import clipped_mask

    t = np.arange(8192) / 1024.0
    lsb = 500.0 / 65536
    slow = np.round(10.0 * np.sin(2 * np.pi * 0.5 * t) / lsb) * lsb
    assert not clipped_mask(slow).any()
    clipped = np.clip(10.0 * np.sin(2 * np.pi * 0.5 * t), -8.0, 8.0)
    m = clipped_mask(clipped)
    assert m.any() and np.all(np.abs(clipped[m]) > 7.9)


def test_wrong_rate_is_refused(plant_csv, capsys):
    rc = identify_main([str(plant_csv), "--input", "Ch 1 Command", "--output",
                        "Ch 1 Displacement", "--rate", "1000"])
    err = capsys.readouterr().err
    assert rc == 1
    assert "--rate 1000 Hz disagrees with the time column (1024 Hz" in err


def test_rate_without_time_column(tmp_path):
    _, u, y = plant_data(RATE, 30.0, FN, ZETA, TAU, seed=10)
    path = tmp_path / "notime.csv"
    np.savetxt(path, np.column_stack([u, y]), delimiter=",", header="Command,Displacement",
               comments="", fmt="%.9g")
    doc = identify_json(tmp_path, [path], "--rate", "1024", inp="Command", out="Displacement")
    assert_plant(doc)
    rc = identify_main([str(path), "--input", "Command", "--output", "Displacement"])
    assert rc == 1


def test_too_little_excitation_is_refused(tmp_path, capsys):
    """Output noise 50 times the response: no usable band."""
    t, u, y = plant_data(RATE, 30.0, FN, ZETA, TAU, seed=11, noise=50.0)
    path = write_csv(tmp_path / "weak.csv", t, u, y)
    rc = identify_main([str(path), "--input", "Ch 1 Command", "--output", "Ch 1 Displacement"])
    assert rc == 1
    assert "too little excitation" in capsys.readouterr().err


def test_narrow_excitation_warns_with_the_usable_band(tmp_path):
    """Noise up to 3 Hz only: the usable band stops below the plant's bandwidth, which the
    fit then extrapolates: reported, with the band, and the data still identified in it."""
    t, u, y = plant_data(RATE, 40.0, FN, ZETA, TAU, seed=12, band=3.0, noise=0.02)
    path = write_csv(tmp_path / "narrow.csv", t, u, y)
    doc = identify_json(tmp_path, [path])
    lo, hi = doc["frf"]["band_hz"]
    assert lo < 1.0 and 3.0 < hi < BW
    assert any("extrapolated" in w and f"to {hi:.3g} Hz" in w for w in doc["warnings"])
    f = np.linspace(0.5, 3.0, 20)
    assert np.max(np.abs(evaluate(doc, f) / true_frf(f, FN, ZETA, TAU) - 1)) < 0.03


def test_bad_input_never_a_traceback(tmp_path, plant_csv):
    bad = tmp_path / "bad.csv"
    bad.write_text("Time,Ch 1 Command,Ch 1 Displacement\n0,1,2\n0.001,x,3\n")
    const = tmp_path / "const.csv"
    tt = np.arange(4096) / RATE
    write_csv(const, tt, np.ones_like(tt), np.ones_like(tt))
    back = tmp_path / "back.csv"
    back.write_text("Time,Ch 1 Command,Ch 1 Displacement\n" +
                    "".join(f"{v},{i},{i}\n" for i, v in enumerate([0, 0.1, 0.05, 0.2] * 30)))
    junk = tmp_path / "junk.h5"
    junk.write_bytes(b"\x89HDF\r\n\x1a\nnot really")
    binary = tmp_path / "binary.csv"
    binary.write_bytes(bytes(range(256)) * 8)
    cases = [
        ([str(tmp_path / "missing.csv")], "no such file"),
        ([str(binary)], "neither a recording (HDF5) nor a text export"),
        ([str(bad)], "is not a number"),
        ([str(plant_csv), "--rate", "2048"], "disagrees with the time column"),
        ([str(const)], "does not move"),
        ([str(back)], "does not increase"),
        ([str(junk)], "junk.h5"),
    ]
    for args, message in cases:
        p = identify_process(*args, "--input", "Ch 1 Command", "--output", "Ch 1 Displacement")
        assert p.returncode == 1, (args, p.stderr)
        assert "Traceback" not in p.stderr and message in p.stderr, (args, p.stderr)
    p = identify_process(str(plant_csv), "--input", "Ch 1 Force", "--output",
                         "Ch 1 Displacement")
    assert p.returncode == 1 and "no input column 'Ch 1 Force'" in p.stderr
    p = identify_process(str(plant_csv), "--input", "Ch 1 Command", "--output",
                         "Ch 1 Displacement", "--order", "two")
    assert p.returncode == 2 and "expected NB,NA" in p.stderr


def _station_like(seconds: float, trip_at: float | None, seed: int, rate: int = 1024):
    """Columns of a recording: hydraulics on at 0.5 s, an interlock at ``trip_at``."""
    t, u, y = plant_data(float(rate), seconds, FN, ZETA, TAU, seed=seed)
    hsm = (t >= 0.5).astype(float)
    inter = np.zeros_like(t)
    y = y.copy()
    y[t < 0.5] = 0.0
    if trip_at is not None:
        after = t >= trip_at
        inter[after] = 1.0
        hsm[after] = 0.0
        k = int(np.argmax(after))
        y[after] = y[k - 1] * np.exp(-(t[after] - trip_at) * 3.0)  # the actuator sags
    return t, {"Ch 1 Command": ("mm", u), "Ch 1 Displacement": ("mm", y),
               "Interlock": ("", inter), "HSM On": ("", hsm)}


def test_recording_of_a_station_that_tripped(tmp_path):
    t, cols = _station_like(40.0, 25.0, seed=13)
    path = write_recording(tmp_path / "tripped.h5", 1024, t, cols)
    doc = identify_json(tmp_path, [path])
    note = next(w for w in doc["warnings"] if "tripped" in w)
    assert "interlock" in note and re.search(r"t = 25(\.0+)? s", note), note
    assert_plant(doc)
    # the same recording read to its end would be wrong: the trip is what the rule removes
    from vcontroller.ident.data import load_run

    run = load_run(path, "Ch 1 Command", "Ch 1 Displacement")
    assert math.isclose(run.t0, 0.5, abs_tol=1e-9)
    assert math.isclose(run.duration, 24.5, abs_tol=2 / 1024)


def test_output_freezing_ends_the_data(tmp_path):
    t, u, y = plant_data(RATE, 40.0, FN, ZETA, TAU, seed=14)
    y = y.copy()
    y[t >= 30.0] = y[int(30.0 * RATE) - 1]
    path = write_csv(tmp_path / "frozen.csv", t, u, y)
    doc = identify_json(tmp_path, [path])
    assert any("output frozen" in w and "t = 30" in w for w in doc["warnings"])
    assert_plant(doc)


def test_nan_to_the_end_ends_the_data(tmp_path):
    """A controller export that goes on writing rows after its feedback was lost."""
    t, u, y = plant_data(RATE, 40.0, FN, ZETA, TAU, seed=16)
    y = y.copy()
    y[t >= 28.0] = np.nan
    path = write_csv(tmp_path / "lost.csv", t, u, y)
    doc = identify_json(tmp_path, [path])
    assert any("output NaN to the end" in w and "t = 28" in w for w in doc["warnings"])
    assert not any("dropout" in w for w in doc["warnings"])
    assert_plant(doc)


def test_decimated_recording_rate(tmp_path):
    t, cols = _station_like(40.0, None, seed=15, rate=2048)
    path = write_recording(tmp_path / "dec.h5", 2048, t, cols, decimation=2)
    doc = identify_json(tmp_path, [path])
    assert doc["rate_hz"] == 1024.0
    assert_plant(doc)


def test_multi_file_study_holds_the_last_run_out(tmp_path):
    paths = []
    for i in range(3):
        t, u, y = plant_data(RATE, 20.0, FN, ZETA, TAU, seed=20 + i)
        paths.append(write_csv(tmp_path / f"run{i}.csv", t, u, y))
    doc = identify_json(tmp_path, paths)
    assert doc["estimation"] == [str(paths[0]), str(paths[1])]
    assert doc["validation"] == [str(paths[2])]
    assert doc["frf"]["averages"] >= 2 * 18
    assert doc["quality"]["nrmse_heldout"] < 0.03
    assert doc["quality"]["nrmse_heldout_samples"] > 19 * RATE
    assert_plant(doc)


def test_sine_dwells(tmp_path):
    """One sine per run: the FRF is the dwell ratios at those frequencies."""
    freqs = [0.5, 1.0, 2.0, 4.0, 6.0, 8.0, 10.0, 12.0, 14.0, 16.0, 20.0, 25.0]
    paths = []
    rng = np.random.default_rng(30)
    for i, f in enumerate([*freqs, 9.0]):
        t = np.arange(int(8 * RATE)) / RATE
        u = 2.0 * np.sin(2 * np.pi * f * t + 0.3 * i)
        y = respond(u, RATE, FN, ZETA, TAU)
        y = y + 0.01 * np.std(y) * rng.standard_normal(len(y))
        keep = t >= 1.0  # drop the start transient
        paths.append(write_csv(tmp_path / f"sine{f:g}.csv", t[keep], u[keep], y[keep]))
    doc = identify_json(tmp_path, paths)
    assert doc["frf"]["method"] == "sine dwell"
    assert doc["frf"]["averages"] == len(freqs)
    assert_plant(doc, fmax=14.0)
    assert doc["quality"]["nrmse_heldout"] < 0.03


def _swap_filter_block(station_text: str, snippet: str) -> str:
    start = station_text.index('[[calculated]]\nname = "Loading train delay"')
    end = station_text.index("\n[[calculated]]", start + 1)
    return station_text[:start] + snippet.rstrip("\n") + "\n" + station_text[end:]


def test_station_snippet_passes_check_and_is_the_fit(plant_csv, tmp_path):
    snip = tmp_path / "filter.toml"
    doc = identify_json(tmp_path, [plant_csv], "--station-snippet", str(snip))
    text = snip.read_text()
    st = doc["station_snippet"]
    assert st["snippet_frf_error_max"] < 0.02
    # in a copy of the uniaxial station, with calcs/ beside it (script paths are relative)
    shutil.copytree(ROOT / "calcs", tmp_path / "calcs")
    (tmp_path / "stations").mkdir()
    dest = tmp_path / "stations" / "uniaxial.toml"
    original = (ROOT / "stations" / "uniaxial.toml").read_text()
    dest.write_text(_swap_filter_block(original, text))
    assert dest.read_text() != original and text.strip() in dest.read_text()
    p = vcontroller("check", str(dest))
    assert p.returncode == 0, p.stdout + p.stderr
    # the script with these parameters, run by the calculation engine, is the fitted model
    from vcontroller.calc import compile_file
    from vcontroller.calc.program import CalcProgram
    from vcontroller.ident.estimate import simulate

    u = excitation(RATE, 4.0, 80.0, seed=40)
    params = {"b": tuple(st["b"]), "a": tuple(st["a"]), "n": float(st["n"])}
    res = compile_file(str(ROOT / "calcs/plant/delay_filter.calc"), rate=1024, params=params)
    assert res.ok, res.bag.render()
    prog = CalcProgram(res.unit, 1024, inputs={"Command": list(u)}, outputs=["Displacement"])
    rows = prog.run(len(u), 1)
    got = np.array([r[-1] for r in rows]) if not isinstance(rows, np.ndarray) else rows[:, -1]
    want = simulate(doc["num"], doc["den"], doc["delay_s"], RATE, u, pad=4096)
    skip = 512
    e = got[skip:] - want[skip:]
    assert np.sqrt(np.mean(e**2)) / np.std(want[skip:]) < 0.02


def test_plot_png(plant_csv, tmp_path):
    png = tmp_path / "ident.png"
    rc = identify_main([str(plant_csv), "--input", "Ch 1 Command", "--output",
                        "Ch 1 Displacement", "--plot", str(png)])
    assert rc == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20000


def test_the_command_module_imports_no_numpy():
    """`vcontroller identify --help` must start fast: argument definitions only."""
    import subprocess
    import sys

    code = ("import sys, argparse; from vcontroller.commands import identify; "
            "identify.add_arguments(argparse.ArgumentParser()); "
            "print('numpy' in sys.modules, 'scipy' in sys.modules)")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env(),
                       timeout=60, check=False)
    assert p.stdout.split() == ["False", "False"], p.stderr


def test_recording_of_the_uniaxial_station(tmp_path):
    """`vcontroller run --record` of stations/uniaxial.toml driven by band-limited noise (a
    profile command), identified from the HDF5 file: its closed displacement loop has DC gain
    1 (P control of an integrating actuator), and the fit predicts held-out data to within
    its 5 µm LVDT noise and quantisation (~1 % of this 0.5 mm rms motion), allowed 3 %."""
    shutil.copytree(ROOT / "calcs", tmp_path / "calcs")
    (tmp_path / "stations").mkdir()
    u = excitation(RATE, 30.0, 10.0, seed=5, rms=0.5)
    t = 1.5 + np.arange(len(u)) / RATE
    u = u * np.minimum(1.0, (t - 1.5) / 0.5)  # fade in: the error detector holds at 5 mm
    with open(tmp_path / "stations" / "noise.csv", "w") as fh:
        fh.write("time,value\n0,0\n")
        np.savetxt(fh, np.column_stack([t, u]), delimiter=",", fmt="%.9g")
    text = (ROOT / "stations" / "uniaxial.toml").read_text()
    cyclic = text[text.index('  type = "cyclic"'):text.index("  cycles = 0")]
    station = tmp_path / "stations" / "noise.toml"
    station.write_text(text.replace(cyclic, '  type = "profile"\n  file = "noise.csv"\n'))
    rec = tmp_path / "run.h5"
    p = vcontroller("run", str(station), "--clock", "fast", "--duration", "32", "--record",
                    str(rec), "--quiet", "--no-ports")
    assert p.returncode == 0, p.stderr
    doc = identify_json(tmp_path, [rec])
    assert doc["rate_hz"] == 1024
    assert not [w for w in doc["warnings"] if "clipped" in w or "tripped" in w]
    assert abs(doc["dc_gain"] - 1.0) < 0.02
    assert doc["quality"]["nrmse_heldout"] < 0.03
    assert doc["frf"]["band_hz"][1] > 10.0


def test_into_writes_the_station_with_the_filter_replaced(plant_csv, tmp_path, capsys):
    """A fit of the filter's own path (its bound input -> output) replaces its params only."""
    import tomllib

    shutil.copytree(ROOT / "calcs", tmp_path / "calcs")
    (tmp_path / "stations").mkdir()
    station = tmp_path / "stations" / "uniaxial.toml"
    shutil.copy(ROOT / "stations" / "uniaxial.toml", station)
    t, u, y = plant_data(RATE, 40.0, FN, ZETA, TAU, seed=3)
    train = write_csv(tmp_path / "train.csv", t, u, y, names=(
        "Time (s)", "Piston Displacement (mm)", "Actuator Displacement (mm)"))
    doc = identify_json(tmp_path, [train], "--into", str(station), "--station-snippet",
                        str(tmp_path / "snip.toml"), inp="Piston Displacement",
                        out="Actuator Displacement")
    dest = tmp_path / "stations" / "uniaxial.identified.toml"
    assert doc["into"] == str(dest)
    new, old = tomllib.loads(dest.read_text()), tomllib.loads(station.read_text())
    filt = [c for c in new["calculated"] if c["script"].endswith("delay_filter.calc")]
    assert len(filt) == 1 and filt[0]["name"] == "Loading train delay"
    assert filt[0]["bind"] == next(c["bind"] for c in old["calculated"]
                                   if c["script"].endswith("delay_filter.calc"))
    st = doc["station_snippet"]
    assert filt[0]["params"] == {"b": st["b"], "a": st["a"], "n": st["n"]}
    others = [c for c in new["calculated"] if c is not filt[0]]
    assert others == [c for c in old["calculated"] if not c["script"].endswith("delay_filter.calc")]
    p = vcontroller("check", str(dest))
    assert p.returncode == 0, p.stdout + p.stderr


def test_into_a_closed_loop_fit_stands_for_the_servo_hydraulics(plant_csv, tmp_path):
    """A command -> displacement fit: the filter reads the command, the blocks that computed
    its old input (servovalve, actuator) go, what only they made reads 0; the rest stays."""
    import tomllib

    shutil.copytree(ROOT / "calcs", tmp_path / "calcs")
    (tmp_path / "stations").mkdir()
    station = tmp_path / "stations" / "uniaxial.toml"
    shutil.copy(ROOT / "stations" / "uniaxial.toml", station)
    doc = identify_json(tmp_path, [plant_csv], "--into", str(station), "--station-snippet",
                        str(tmp_path / "snip.toml"))
    dest = tmp_path / "stations" / "uniaxial.identified.toml"
    new, old = tomllib.loads(dest.read_text()), tomllib.loads(station.read_text())
    assert [c["name"] for c in new["calculated"]] == [
        "Loading train delay", "Swivel friction", "Specimen", "Load cell"]
    filt = new["calculated"][0]
    assert filt["bind"] == {"Command": "Ch 1 Command", "Displacement": "Actuator Displacement"}
    st = doc["station_snippet"]
    assert filt["params"] == {"b": st["b"], "a": st["a"], "n": st["n"]}
    assert new["calculated"][1]["bind"] == {"Velocity": 0.0, "Friction Force": "Swivel Friction"}
    assert new["calculated"][2]["bind"]["Velocity"] == 0.0
    assert new["calculated"][3] == old["calculated"][5]
    for key in ("station", "channels", "sensors", "limits", "ports", "record", "signals"):
        assert new[key] == old[key], key
    p = vcontroller("check", str(dest))
    assert p.returncode == 0, p.stdout + p.stderr


def test_into_refuses_another_rate(plant_csv, tmp_path, capsys):
    shutil.copytree(ROOT / "calcs", tmp_path / "calcs")
    (tmp_path / "stations").mkdir()
    station = tmp_path / "stations" / "uniaxial.toml"
    shutil.copy(ROOT / "stations" / "uniaxial.toml", station)
    # data at another rate do not go into a 1024 Hz station
    t, u, y = plant_data(2048.0, 20.0, FN, ZETA, TAU, seed=50)
    fast = write_csv(tmp_path / "fast.csv", t, u, y)
    capsys.readouterr()
    rc = identify_main([str(fast), "--input", "Ch 1 Command", "--output", "Ch 1 Displacement",
                        "--into", str(station)])
    assert rc == 1
    assert "the station runs at 1024 Hz, the data at 2048 Hz" in capsys.readouterr().err


@pytest.mark.parametrize("inp", ["Ch 1 Command", "Ch 1 Output"])
def test_a_steady_station_recording_is_refused(tmp_path, inp):
    """`vcontroller run --record` of stations/uniaxial.toml holding still: the command never
    moves, yet the valve Output answers the LVDT noise and fits the displacement coherently
    (it is the controller's own P path, not the plant); refused as no excitation."""
    rec = tmp_path / "steady.h5"
    p = vcontroller("run", str(ROOT / "stations" / "uniaxial.toml"), "--clock", "fast",
                    "--duration", "10", "--record", str(rec), "--quiet", "--no-ports",
                    "--set", "channels[0].command.amplitude=0.0")
    assert p.returncode == 0, p.stderr
    p = identify_process(str(rec), "--input", inp, "--output", "Ch 1 Displacement",
                         "--json", str(tmp_path / "steady.json"))
    assert p.returncode == 1 and p.stdout == ""
    assert p.stderr.startswith(f"vcontroller identify: error: {rec}: no excitation: no "
                               "channel's command moves in this recording"), p.stderr
    assert "Traceback" not in p.stderr and len(p.stderr.splitlines()) == 1
    assert not (tmp_path / "steady.json").exists()


def test_into_refuses_an_input_the_station_does_not_have(tmp_path, capsys):
    """The filter would be bound to a signal the station never computes."""
    shutil.copytree(ROOT / "calcs", tmp_path / "calcs")
    (tmp_path / "stations").mkdir()
    station = tmp_path / "stations" / "uniaxial.toml"
    shutil.copy(ROOT / "stations" / "uniaxial.toml", station)
    t, u, y = plant_data(RATE, 40.0, FN, ZETA, TAU, seed=3)
    other = write_csv(tmp_path / "other.csv", t, u, y, names=(
        "Time (s)", "Actuator 1 Cmd (mm)", "Actuator 1 Disp (mm)"))
    capsys.readouterr()
    rc = identify_main([str(other), "--input", "Actuator 1 Cmd", "--output", "Actuator 1 Disp",
                        "--into", str(station)])
    assert rc == 1
    assert ("the fit's input 'Actuator 1 Cmd' is no signal of this station"
            in capsys.readouterr().err)
    assert not (tmp_path / "stations" / "uniaxial.identified.toml").exists()
