"""`vcontroller run` as a user runs it: determinism of the fast clock, a recording that survives
kill -9 of the station, the real-time clock's summary and clean ends on SIGTERM and SIGINT,
and `vcontroller plot` of a station recording.  Real subprocesses, real HDF5 files.

No wall-time assertions: the machine is shared.  The kill -9 test measures the run it kills
from the station's first status line (printed at its first tick) to the kill.
"""

from __future__ import annotations

import signal
import subprocess
import time

import h5py
import numpy as np
import pytest
from station_helpers import STATIONS, VC, read_json, run_cli

from vcontroller.record.reader import read_recording

UNIAXIAL = STATIONS / "uniaxial.toml"


def arrays(path) -> dict[str, np.ndarray]:
    with h5py.File(path, "r") as f:
        return {k: f[k][:] for k in f}


# ------------------------------------------------------------------ determinism
def test_fast_clock_runs_are_identical_for_a_seed_and_differ_across_seeds(tmp_path):
    runs = {}
    for name, seed in (("a", 7), ("b", 7), ("c", 8)):
        h5, js = tmp_path / f"{name}.h5", tmp_path / f"{name}.json"
        run_cli("run", UNIAXIAL, "--clock", "fast", "--no-ports", "--duration", "5",
                "--record", h5, "--seed", seed, "--summary-json", js, "-q", check=True)
        summary = read_json(js)
        assert summary["ticks"] == 5 * 1024 and summary["stopped_by"] == "duration"
        assert summary["recording"]["rows"] == 5 * 1024
        assert summary["recording"]["dropped_rows"] == 0
        runs[name] = arrays(h5)
    a, b, c = runs["a"], runs["b"], runs["c"]
    assert set(a) == set(b) == set(c)
    assert len(a) > 10 and "Ch 1 Displacement" in a
    for key in a:
        assert a[key].dtype == b[key].dtype and a[key].shape == (5 * 1024,)
        assert a[key].tobytes() == b[key].tobytes(), key  # bit for bit
    np.testing.assert_array_equal(a["time"], np.arange(5 * 1024) / 1024)
    # another seed: other sensor noise, the same command
    assert np.array_equal(a["Ch 1 Command"], c["Ch 1 Command"])
    for noisy in ("Ch 1 Displacement", "Ch 1 Force"):
        assert not np.array_equal(a[noisy], c[noisy])
    # but the same test: the displacement within the noise's effect on the loop; the force
    # too, except around the reversals where the swivel friction flips (by 2 x 3.75 kN) a few
    # ticks earlier or later
    assert np.max(np.abs(a["Ch 1 Displacement"] - c["Ch 1 Displacement"])) < 0.2
    assert np.median(np.abs(a["Ch 1 Force"] - c["Ch 1 Force"])) < 0.5
    with h5py.File(tmp_path / "a.h5") as f:
        assert f.attrs["seed"] == 7 and f.attrs["state"] == "closed"


# ------------------------------------------------------------------ kill -9
def test_recording_survives_kill_9_of_the_station(tmp_path):
    h5 = tmp_path / "r.h5"
    proc = subprocess.Popen([*VC, "run", UNIAXIAL, "--clock", "realtime", "--no-ports",
                             "--record", h5], stderr=subprocess.PIPE, text=True)
    try:
        first = proc.stderr.readline()  # the status line of the first tick
        t0 = time.monotonic()
        assert "t=" in first, first
        time.sleep(3.0)
        proc.kill()
        ran = time.monotonic() - t0
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL
    # the writer finishes the file on its own once the station is gone
    deadline = time.monotonic() + 20
    while True:
        try:
            f = h5py.File(h5, "r")  # plain h5py, not SWMR
            break
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.1)
    with f:
        assert f.attrs["state"] == "station lost"
        t = f["time"][:]
        x = f["Ch 1 Displacement"][:]
        cmd = f["Ch 1 Command"][:]
        for dataset in f.attrs["signal_datasets"]:
            assert f[dataset].shape == t.shape
    assert len(t) > 0 and not np.isnan(t).any()
    rate = 1024
    np.testing.assert_array_equal(t, np.arange(len(t)) / rate)  # every tick, in order
    # all but at most one 0.25 s block (and the status line's scheduling slack) is there
    assert t[-1] >= ran - 0.25 - 0.1, (t[-1], ran)
    assert t[-1] <= ran + 0.1
    # sane values: the 10 mm, 0.5 Hz sine and an actuator following it
    assert np.all(np.isfinite(x)) and np.max(np.abs(x)) < 12.0
    k = np.arange(len(t))
    np.testing.assert_allclose(cmd, 10.0 * np.sin(2 * np.pi * 0.5 * k / rate), atol=1e-9)
    late = t > 2.0  # hydraulics are high after 1.7 s
    if late.any():
        assert np.max(np.abs(x[late] - cmd[late])) < 2.0
    rec = read_recording(h5)
    assert len(rec) == len(t)


# ------------------------------------------------------------------ real time
def check_lateness(lat: dict, rate: int, ticks: int) -> None:
    assert lat["system_rate"] == rate and lat["ticks"] == ticks
    assert 0 <= lat["late_ticks"] <= ticks
    assert lat["late_fraction"] == pytest.approx(lat["late_ticks"] / ticks)
    assert 0.0 <= lat["lateness_p50_us"] <= lat["lateness_p99_us"]
    assert lat["lateness_p99_us"] <= lat["lateness_max_us"] + 1.0
    assert lat["strategy"] in ("sleep", "sleep-spin", "spin")


def test_realtime_run_ends_cleanly_with_its_lateness(tmp_path):
    js = tmp_path / "s.json"
    proc = run_cli("run", UNIAXIAL, "--clock", "realtime", "--duration", "2", "--no-ports",
                   "-q", "--summary-json", js)
    assert proc.returncode == 0, proc.stderr
    s = read_json(js)
    assert s["clock"] == "realtime" and s["stopped_by"] == "duration"
    assert s["ticks"] == 2048 and s["simulated_s"] == 2.0
    check_lateness(s["lateness"], 1024, 2048)
    assert s["faults"] == [] and s["interlocks"] == []
    assert "late ticks of 2048" in proc.stderr  # the summary line on stderr
    assert "Traceback" not in proc.stderr


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_realtime_run_ends_cleanly_on_a_signal(tmp_path, sig):
    js = tmp_path / "s.json"
    h5 = tmp_path / "s.h5"
    proc = subprocess.Popen([*VC, "run", UNIAXIAL, "--clock", "realtime", "--no-ports",
                             "--summary-json", js, "--record", h5],
                            stderr=subprocess.PIPE, text=True)
    try:
        assert "t=" in proc.stderr.readline()  # running
        time.sleep(1.0)
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert "Traceback" not in err
    s = read_json(js)
    assert s["stopped_by"] == sig.name
    assert s["ticks"] > 0
    check_lateness(s["lateness"], 1024, s["ticks"])
    # the recording was closed properly and holds every tick that ran
    with h5py.File(h5, "r") as f:
        assert f.attrs["state"] == "closed"
        assert f["time"].shape[0] == s["ticks"] == s["recording"]["rows"]


# ------------------------------------------------------------------ plot
def test_plot_of_a_station_recording_writes_pngs(tmp_path):
    h5 = tmp_path / "run.h5"
    run_cli("run", UNIAXIAL, "--clock", "fast", "--no-ports", "--duration", "4", "--record",
            h5, "-q", check=True)
    out = tmp_path / "plots"
    proc = run_cli("plot", h5, "--signals", "Ch 1 Displacement", "Ch 1 Command", "Ch 1 Force",
                   "--xy", "Ch 1 Displacement,Ch 1 Force", "--out", out)
    assert proc.returncode == 0, proc.stderr
    written = [line for line in proc.stdout.splitlines() if line]
    assert len(written) == 2
    time_png = out / "run_time.png"
    xy_png = out / "run_xy_ch-1-force_vs_ch-1-displacement.png"
    assert {str(time_png), str(xy_png)} == set(written)
    import matplotlib.image as mpimg

    for png in (time_png, xy_png):
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        img = mpimg.imread(png)
        assert img.shape[0] > 300 and img.shape[1] > 300
        assert float(np.std(img[..., :3])) > 0.05  # something is drawn
    # an unknown signal is refused with the names there are, and nothing crashes
    proc = run_cli("plot", h5, "--xy", "Ch 1 Displacement,Ch 1 Forse", "--out", out)
    assert proc.returncode == 2 and "Ch 1 Forse" in proc.stderr and "Traceback" not in proc.stderr
