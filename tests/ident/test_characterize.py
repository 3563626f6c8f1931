"""`vcontroller characterize`: each test on a real station, recorded to a real HDF5 file.

The command module is called directly (its own parser, as cli.py registers it); one test runs
it as a subprocess.  The station is stations/uniaxial.toml (servovalve, actuator, delay filter,
friction, LVDT noise), so the recorded responses are a real plant's.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from vcontroller import cli
from vcontroller.commands import characterize as cmd
from vcontroller.ident.characterize import read_characterization
from vcontroller.record import read_recording

REPO = Path(__file__).resolve().parents[2]
UNIAXIAL = str(REPO / "stations" / "uniaxial.toml")
IDEAL = str(REPO / "stations" / "ideal.toml")
RATE = 1024
CH = ["--channel", "Ch 1"]
SIGNALS = ["Ch 1 Command", "Ch 1 Output", "Ch 1 Displacement", "Ch 1 Force"]
TIMEOUT = 120.0
# LVDT: 5 um noise and a 7.6 um ADC step (uniaxial.toml); 0.05 mm is well above both
SETTLED_MM = 0.05


def characterize(capsys, *args: str) -> tuple[int, str, str]:
    """`vcontroller characterize ARGS` in this process, through the package's command line;
    (exit status, stdout, stderr)."""
    rc = cli.main(["characterize", *args])
    out, err = capsys.readouterr()
    assert "Traceback" not in err
    return rc, out, err


def window(path: Path) -> tuple[dict, object, int, int]:
    """(test info, recording, first tick of the excitation, ticks of one repeat)."""
    info = read_characterization(path)
    rec = read_recording(path)
    i0 = int(np.searchsorted(rec.time, info["start_s"]))
    assert rec.time[i0] == info["start_s"]
    return info, rec, i0, round(info["repeat_s"] * RATE)


def spectrum(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    x = x - np.mean(x)
    return np.fft.rfftfreq(len(x), 1.0 / RATE), np.abs(np.fft.rfft(x)) ** 2


def test_sine_dwell_peaks_at_its_frequency(tmp_path: Path, capsys) -> None:
    path = tmp_path / "sine.h5"
    rc, out, _ = characterize(capsys, UNIAXIAL, *CH, "--test", "sine", "--frequency", "3",
                              "--amplitude", "2", "--duration", "4", "--record", str(path))
    assert rc == 0
    info, rec, i0, n = window(path)
    assert info["test"] == "sine" and info["completed"] and info["cycles"] == 12
    assert n == 4 * RATE
    for name in SIGNALS:
        assert name in rec.signals
    t = np.arange(n) / RATE
    cmd_x = rec["Ch 1 Command"][i0:i0 + n]
    np.testing.assert_allclose(cmd_x, 2.0 * np.sin(2 * np.pi * 3.0 * t), rtol=0, atol=1e-12)
    for name in ("Ch 1 Command", "Ch 1 Output", "Ch 1 Displacement"):
        f, p = spectrum(rec[name][i0:i0 + n])
        assert f[np.argmax(p)] == 3.0, name
    # held before, back at the centre after
    assert np.all(rec["Ch 1 Command"][:i0] == 0.0)
    assert np.all(rec["Ch 1 Command"][i0 + n:] == 0.0)
    assert out.splitlines()[-1] == (f'next: vcontroller identify {path} --input "Ch 1 Command" '
                                    f'--output "Ch 1 Displacement" --into {UNIAXIAL}')


def test_square_wave_levels_and_settled_response(tmp_path: Path, capsys) -> None:
    path = tmp_path / "square.h5"
    rc, _, _ = characterize(capsys, UNIAXIAL, *CH, "--test", "square", "--frequency", "1",
                            "--amplitude", "2", "--duration", "3", "--record", str(path))
    assert rc == 0
    _, rec, i0, n = window(path)
    c = rec["Ch 1 Command"][i0:i0 + n]
    d = rec["Ch 1 Displacement"][i0:i0 + n]
    half = RATE // 2
    assert n == 6 * half
    for h in range(6):
        level = 2.0 if h % 2 == 0 else -2.0
        assert np.all(c[h * half:(h + 1) * half] == level)
        tail = d[h * half + 4 * half // 5:(h + 1) * half]  # the last fifth of the half period
        assert np.max(np.abs(tail - level)) < SETTLED_MM


LAWS = {"log": lambda t: 16.0 ** (t / 8.0), "linear": lambda t: 1.0 + 15.0 * t / 8.0}


@pytest.mark.parametrize("sweep", ["log", "linear"])
def test_sweep_covers_its_band(tmp_path: Path, capsys, sweep: str) -> None:
    path = tmp_path / f"sweep-{sweep}.h5"
    rc, out, _ = characterize(capsys, UNIAXIAL, *CH, "--test", "sweep", "--band", "1,16",
                              "--sweep", sweep, "--amplitude", "1", "--duration", "8",
                              "--record", str(path))
    assert rc == 0 and f"{sweep} sine sweep 1-16 Hz" in out
    info, rec, i0, n = window(path)
    assert info["band_hz"] == [1.0, 16.0] and info["sweep"] == sweep
    c = rec["Ch 1 Command"][i0:i0 + n]
    k = np.flatnonzero((c[:-1] < 0) & (c[1:] >= 0))
    up = (k + c[k] / (c[k] - c[k + 1])) / RATE  # upward zero crossings, interpolated
    assert c[0] == 0.0 and c[1] > 0.0
    up = np.concatenate([[0.0], up])  # the sweep starts rising from 0
    period_f = 1.0 / np.diff(up)
    mids = (up[:-1] + up[1:]) / 2
    # the local frequency follows the sweep's law from f1 to f2
    np.testing.assert_allclose(period_f, LAWS[sweep](mids), rtol=0.02)
    assert period_f[0] < 2.0 and period_f[-1] > 15.0  # from near f1 to near f2
    f, p = spectrum(c)
    assert p[(f >= 0.8) & (f <= 19.2)].sum() / p.sum() > 0.95
    fd, pd = spectrum(rec["Ch 1 Displacement"][i0:i0 + n])
    for lo, hi in ((1, 2), (7, 9), (14, 16)):  # the response has content across the band
        assert pd[(fd >= lo) & (fd <= hi)].sum() > 1e-3 * pd.sum()


def test_noise_is_band_limited_and_repeats(tmp_path: Path, capsys) -> None:
    path = tmp_path / "noise.h5"
    rc, out, _ = characterize(capsys, UNIAXIAL, *CH, "--test", "noise", "--band", "2,40",
                              "--amplitude", "2", "--duration", "4", "--repeats", "2",
                              "--seed", "7", "--record", str(path))
    assert rc == 0 and "noise 2-40 Hz for 4 s (seed 7) x 2" in out
    info, rec, i0, n = window(path)
    assert info["repeats"] == 2 and info["seed"] == 7
    assert info["repeat_starts_s"] == [info["start_s"], info["start_s"] + 4.0]
    c = rec["Ch 1 Command"][i0:i0 + 2 * n]
    assert np.max(np.abs(c)) <= 2.0
    f, p = spectrum(c)
    assert p[(f < 1.5) | (f > 42)].sum() / p.sum() < 0.01  # only the fades leak
    for lo, hi in ((2, 21), (21, 40)):  # spread over the band
        assert p[(f >= lo) & (f < hi)].sum() / p.sum() > 0.25
    fade = round(0.25 * RATE)
    # periodic noise: the second repeat is the first (apart from where the test fades)
    assert np.array_equal(c[fade:n - fade], c[n + fade:2 * n - fade])
    assert not np.array_equal(c[:fade], c[n:n + fade])  # the fade-in is the first's only
    _, pd = spectrum(rec["Ch 1 Displacement"][i0:i0 + 2 * n])
    assert pd[(f >= 2) & (f <= 40)].sum() / pd.sum() > 0.9


def test_repeats_run_back_to_back(tmp_path: Path, capsys) -> None:
    path = tmp_path / "rep.h5"
    rc, out, _ = characterize(capsys, UNIAXIAL, *CH, "--test", "sine", "--frequency", "2",
                              "--amplitude", "1", "--duration", "1", "--repeats", "3",
                              "--record", str(path))
    assert rc == 0 and "2 cycles x 3" in out
    info, rec, i0, n = window(path)
    assert n == RATE and info["repeats"] == 3
    s = info["start_s"]
    assert info["repeat_starts_s"] == [s, s + 1.0, s + 2.0]
    c = rec["Ch 1 Command"]
    reps = [c[i0 + k * n:i0 + (k + 1) * n] for k in range(3)]
    assert np.array_equal(reps[0], reps[1]) and np.array_equal(reps[1], reps[2])
    assert rec.time[-1] >= s + 3.0


def test_set_is_applied_and_the_test_runs_about_the_command(tmp_path: Path, capsys) -> None:
    """--set moves the setpoint (the centre) and narrows record.signals; the test's own
    signals are recorded all the same."""
    path = tmp_path / "set.h5"
    rc, out, _ = characterize(capsys, UNIAXIAL, *CH, "--test", "sine", "--frequency", "2",
                              "--amplitude", "1", "--duration", "1", "--record", str(path),
                              "--set", "channels[0].setpoint=3.0",
                              "--set", 'record.signals=["HSM High"]')
    assert rc == 0 and "about 3 mm" in out
    info, rec, i0, n = window(path)
    assert sorted(rec.signals) == sorted(["HSM High", *SIGNALS])
    assert info["center"] == 3.0 and info["setpoint"] == 3.0
    c = rec["Ch 1 Command"]
    assert np.all(c[:i0] == 3.0)
    assert np.max(c[i0:i0 + n]) == pytest.approx(4.0, abs=1e-3)
    assert np.min(c[i0:i0 + n]) == pytest.approx(2.0, abs=1e-3)
    assert np.max(np.abs(rec["Ch 1 Displacement"][:i0] - 3.0)) < SETTLED_MM
    assert np.all(rec["HSM High"] == 1.0)


def test_hydraulics_come_up_first(tmp_path: Path, capsys) -> None:
    path = tmp_path / "hsm.h5"
    rc, _, err = characterize(capsys, UNIAXIAL, *CH, "--test", "sine", "--frequency", "4",
                              "--amplitude", "1", "--duration", "0.5", "--record", str(path),
                              "--set", 'hydraulics.startup="off"')
    assert rc == 0 and "HSM high" in err
    _, rec, _, _ = window(path)
    assert np.all(rec["HSM High"] == 1.0)


@pytest.mark.parametrize(("sets", "amp", "freq", "why"), [
    (["limits[0].upper=1.0"], "2", "2", 'the station interlocked (limit limits[0]: '
     '"Ch 1 Displacement" crossed its upper limit 1 -> interlock)'),
    ([], "10", "20", 'the program went to hold (limit limits[2]: "Ch 1 Error" crossed its '
     "upper limit 5 -> program hold"),
], ids=["interlock", "program-hold"])
def test_a_trip_stops_the_test_and_keeps_the_recording(tmp_path: Path, capsys, sets, amp,
                                                       freq, why) -> None:
    path = tmp_path / "trip.h5"
    extra = [a for s in sets for a in ("--set", s)]
    rc, out, err = characterize(capsys, UNIAXIAL, *CH, "--test", "sine", "--frequency", freq,
                                "--amplitude", amp, "--duration", "5", "--record", str(path),
                                *extra)
    assert rc == cmd.EXIT_TRIPPED
    assert why in err and "the recording is kept up to there" in err
    assert out.splitlines()[-1].startswith(f"next: vcontroller identify {path}")
    info, rec, i0, _ = window(path)
    assert not info["completed"] and why in info["stopped_by"]
    tripped = (rec["Interlock"] == 1.0) | (rec["Hold"] == 1.0)
    first = int(np.argmax(tripped))
    assert tripped[first] and first > i0  # tripped during the excitation
    # kept up to the trip: a few ticks past it (the checks run every 1/32 s), not the test
    assert rec.time[-1] - rec.time[first] < 1.0 / 32 + 1.0 / RATE
    assert info["end_s"] == rec.time[-1]


@pytest.mark.parametrize(("args", "message"), [
    (["--test", "sine", "--frequency", "2", "--amplitude", "300"],
     'amplitude 300 mm about the command 0 mm reaches -300 .. 300 mm, beyond the full scale '
     'of "Ch 1 Displacement" (-250 .. 250 mm)'),
    (["--test", "sine", "--frequency", "2", "--amplitude", "1", "--set",
      "channels[0].setpoint=249.5"], 'beyond the full scale of "Ch 1 Displacement"'),
    (["--channel", "Ch 9", "--test", "sine", "--frequency", "2"],
     'no control channel "Ch 9"'),
    (["--test", "sine", "--amplitude", "1"], "a sine test needs --frequency HZ"),
    (["--test", "square", "--band", "1,2", "--amplitude", "1"], "needs --frequency"),
    (["--test", "sine", "--frequency", "2", "--band", "1,2", "--amplitude", "1"],
     "takes --frequency, not --band"),
    (["--test", "sweep", "--frequency", "2", "--amplitude", "1"], "needs --band F1,F2"),
    (["--test", "sine", "--frequency", "600", "--amplitude", "1"],
     "not below the Nyquist frequency 512 Hz"),
    (["--test", "sweep", "--band", "5", "--amplitude", "1"], "expected F1,F2"),
    (["--test", "sweep", "--band", "a,b", "--amplitude", "1"], "expected two numbers"),
    (["--test", "sweep", "--band", "10,5", "--amplitude", "1"],
     "the upper frequency must be above the lower"),
    (["--test", "sweep", "--band", "0,5", "--amplitude", "1"], "must be positive"),
    (["--test", "noise", "--band", "1,600", "--amplitude", "1"], "above the Nyquist"),
    (["--test", "sine", "--frequency", "2", "--amplitude", "1", "--duration", "-1"],
     "the duration must be a positive number of seconds"),
    (["--test", "sine", "--frequency", "2", "--amplitude", "1", "--repeats", "0"],
     "repeats must be at least 1"),
    (["--test", "sine", "--frequency", "2", "--amplitude", "-1"],
     "the amplitude must be a positive number"),
    (["--test", "sine", "--frequency", "2", "--amplitude", "nan"],
     "the amplitude must be a positive number"),
    (["--test", "sine", "--frequency", "2", "--set", "station.system_rate=-3"],
     "station.system_rate: must be a positive number"),
    (["--test", "sine", "--frequency", "2", "--set", "limits[0].lower=10.0"],
     "hydraulics did not reach high pressure (limit limits[0]"),
    (["--test", "sine", "--frequency", "2", "--set", "channels[0].setpoint=6.0"],
     'the program is in hold, not run (limit limits[2]: "Ch 1 Error" crossed its upper limit'),
    (["--test", "sine", "--frequency", "1", "--amplitude", "1", "--duration", "3000"],
     "longer than the longest test"),
    (["--test", "triangle", "--frequency", "2"], "invalid choice: 'triangle'"),
    (["--test", "sine", "--frequency", "x"], "invalid float value: 'x'"),
], ids=lambda v: v if isinstance(v, str) else None)
def test_bad_input_is_refused(tmp_path: Path, capsys, args, message) -> None:
    path = tmp_path / "never.h5"
    if "--channel" not in args:
        args = [*CH, *args]
    try:  # argparse's own refusals exit through SystemExit, with status 1 here too
        rc = cli.main(["characterize", UNIAXIAL, *args, "--record", str(path)])
    except SystemExit as exc:
        rc = exc.code
    err = capsys.readouterr().err
    assert rc == 1
    assert message in err and "Traceback" not in err
    assert not path.exists()


def test_station_file_problems_are_refused(tmp_path: Path, capsys) -> None:
    missing = str(tmp_path / "nope.toml")
    rc, _, err = characterize(capsys, missing, *CH, "--test", "sine", "--frequency", "2")
    assert rc == 1 and "cannot read the station file" in err
    rc, _, err = characterize(capsys, IDEAL, "--channel", "DOF 1", "--test", "sine",
                              "--frequency", "2")
    assert rc == 1 and '"DOF 1 Displacement" has no full scale' in err and "--amplitude" in err
    rc, _, err = characterize(capsys, UNIAXIAL, *CH, "--test", "sine", "--frequency", "2",
                              "--amplitude", "1", "--record", str(tmp_path / "no" / "x.h5"))
    assert rc == 1 and "cannot record to" in err


def test_realtime_clock(tmp_path: Path, capsys) -> None:
    path = tmp_path / "rt.h5"
    rc, _, _ = characterize(capsys, UNIAXIAL, *CH, "--test", "sine", "--frequency", "8",
                            "--amplitude", "1", "--duration", "0.25", "--clock", "realtime",
                            "--record", str(path))
    assert rc == 0
    info, rec, i0, n = window(path)
    assert info["clock"] == "realtime" and info["completed"]
    f, p = spectrum(rec["Ch 1 Command"][i0:i0 + n])
    assert f[np.argmax(p)] == 8.0


def test_registers_as_a_subcommand(tmp_path: Path, capsys) -> None:
    """add_arguments/run as cli.py calls them (the sub-parser pattern of the other commands)."""
    parser = argparse.ArgumentParser(prog="vcontroller")
    sub = parser.add_subparsers(dest="command")
    cmd.add_arguments(sub.add_parser("characterize", help=cmd.HELP,
                                     description=cmd.DESCRIPTION))
    path = tmp_path / "sub.h5"
    args = parser.parse_args(["characterize", UNIAXIAL, *CH, "--test", "square",
                              "--frequency", "2", "--amplitude", "1", "--duration", "1",
                              "--record", str(path)])
    assert cmd.run(args) == 0
    assert read_characterization(path)["test"] == "square"


def test_subprocess_default_recording_name(tmp_path: Path) -> None:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH")
                                     else "")
    proc = subprocess.run([sys.executable, "-m", "vcontroller", "characterize", UNIAXIAL,
                           *CH, "--test", "sine", "--frequency", "5", "--amplitude", "1",
                           "--duration", "0.4"], cwd=tmp_path, env=env, capture_output=True,
                          text=True, timeout=TIMEOUT)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "uniaxial-sine.h5").exists()
    assert proc.stdout.splitlines()[-1] == ('next: vcontroller identify uniaxial-sine.h5 '
                                            '--input "Ch 1 Command" --output '
                                            f'"Ch 1 Displacement" --into {UNIAXIAL}')


def test_force_mode_and_the_default_amplitude(tmp_path: Path, capsys) -> None:
    """The test runs in the active control mode: its feedback first, the amplitude in its
    unit, 2 % of its full scale by default (500 kN -> 10 kN; here 2 kN is asked)."""
    path = tmp_path / "force.h5"
    rc, out, _ = characterize(capsys, UNIAXIAL, *CH, "--test", "sine", "--frequency", "1",
                              "--amplitude", "2", "--duration", "2", "--record", str(path),
                              "--set", 'channels[0].mode="Force"')
    assert rc == 0 and "amplitude 2 kN about 0 kN" in out and "(Force mode)" in out
    assert out.splitlines()[-1].endswith('--input "Ch 1 Command" --output "Ch 1 Force"')
    info, rec, i0, n = window(path)
    assert info["feedbacks"] == ["Ch 1 Force", "Ch 1 Displacement"]
    assert info["control_mode"] == "Force"
    f, p = spectrum(rec["Ch 1 Force"][i0:i0 + n])
    assert f[np.argmax(p)] == 1.0
    path = tmp_path / "default.h5"
    rc, out, _ = characterize(capsys, UNIAXIAL, *CH, "--test", "sine", "--frequency", "0.5",
                              "--duration", "2", "--record", str(path))
    assert rc == 0 and "amplitude 5 mm" in out  # 2 % of 250 mm
    assert read_characterization(path)["amplitude"] == 5.0


def test_python_api_refusals(tmp_path: Path) -> None:
    from vcontroller import Station
    from vcontroller.ident.characterize import CharacterizeError, run_characterization
    from vcontroller.ident.excitation import make_excitation

    quiet = {"log": lambda line: None}
    ex = make_excitation("sine", RATE, 1.0, 1.0, frequency=2.0)
    st = Station.from_file(UNIAXIAL, overrides=['record.signals=["Ch 1 Force"]'], **quiet)
    with pytest.raises(CharacterizeError, match='does not record "Ch 1 Command", "Ch 1 Output"'):
        run_characterization(st, "Ch 1", ex, tmp_path / "a.h5")
    st = Station.from_file(UNIAXIAL, **quiet)
    with pytest.raises(CharacterizeError, match="sampled at 2048 Hz, the station runs at 1024"):
        run_characterization(st, "Ch 1", make_excitation("sine", 2048, 1.0, 1.0, frequency=2.0),
                             tmp_path / "b.h5")
    with pytest.raises(CharacterizeError, match='clock must be "fast" or "realtime"'):
        run_characterization(st, "Ch 1", ex, tmp_path / "c.h5", clock="slow")
    with st.serve(port=0), pytest.raises(CharacterizeError, match="being served"):
        run_characterization(st, "Ch 1", ex, tmp_path / "d.h5")
    assert not any((tmp_path / n).exists() for n in ("a.h5", "b.h5", "c.h5", "d.h5"))
    res = run_characterization(st, "Ch 1", ex, tmp_path / "e.h5")  # after the server stopped
    assert res.completed and res.center == 0.0
