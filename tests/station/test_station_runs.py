"""`vcontroller run` as a user runs it: determinism of the fast clock, a recording that survives
kill -9 of the station, the real-time clock's summary and clean ends on SIGTERM and SIGINT,
and `vcontroller plot` of a station recording.  Real subprocesses, real HDF5 files.

No wall-time assertions: the machine is shared.  The kill -9 test bounds what it lost by the
last status line the station printed before the kill (the status shows simulated time).
"""

from __future__ import annotations

import os
import re
import shlex
import signal
import subprocess
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
from station_helpers import ROOT, STATIONS, VC, read_json, run_cli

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
def last_status_time(text: str) -> float:
    """Simulated time of the last status line (``t=   1.234s ...``) in a run's stderr."""
    times = [float(m) for m in re.findall(r"\bt=\s*([0-9.]+)s\s", text)]
    assert times, text
    return times[-1]


def test_recording_survives_kill_9_of_the_station(tmp_path):
    h5 = tmp_path / "r.h5"
    proc = subprocess.Popen([*VC, "run", UNIAXIAL, "--clock", "realtime", "--no-ports",
                             "--record", h5], stderr=subprocess.PIPE, text=True)
    try:
        first = proc.stderr.readline()  # the status line of the first tick
        assert "t=" in first, first
        time.sleep(3.0)
        proc.kill()
        proc.wait(timeout=10)
        rest = proc.stderr.read()  # every line the station printed before it died
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL
    ran = last_status_time(first + rest)  # the station had run this far, at least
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
    # every tick up to the last status line is there but for at most the one 0.25 s block
    # the loop had in hand (the status shows the time to 1 ms)
    assert t[-1] >= ran - 0.25 - 2 / rate - 0.0005, (t[-1], ran)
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


# ------------------------------------------------------------------ documented commands
def documented_runs(text: str) -> list[str]:
    """The `vcontroller run ... --duration ...` commands of a doc or a station file's comment."""
    out = []
    for line in text.splitlines():
        line = line.strip().lstrip("#").strip()
        if line.startswith("vcontroller run ") and "--duration" in line:
            out.append(line.split("  #")[0].strip())
    return out


def run_as_documented(command: str, cwd) -> subprocess.CompletedProcess:
    """Run a documented command from a directory where its relative paths hold (stations/
    and calcs/ linked in), so its outputs land there; retried while another test holds the
    station's port (the command names a fixed one)."""
    for name in ("stations", "calcs"):
        if not (cwd / name).exists():
            (cwd / name).symlink_to(ROOT / name)
    argv = shlex.split(command)
    assert argv[0] == "vcontroller"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    for _attempt in range(10):
        proc = subprocess.run([*VC, *argv[1:]], capture_output=True, text=True, timeout=120,
                              cwd=cwd, env=env)
        if "cannot open the ports" not in proc.stderr:
            return proc
        time.sleep(2.0)
    return proc


def check_documented_fast_run(command: str, cwd) -> None:
    proc = run_as_documented(command, cwd)
    assert proc.returncode == 0, proc.stderr
    argv = shlex.split(command)
    seconds = float(argv[argv.index("--duration") + 1])
    ticks = round(seconds * 1024)
    assert f"{ticks} ticks, {seconds:.3f} s simulated" in proc.stderr
    assert "(duration)" in proc.stderr and "Traceback" not in proc.stderr
    # the station's port is open and nobody connects: the fast clock says it runs freely
    assert "no client connected; simulated time runs freely to the end of --duration" \
        in proc.stderr
    assert "the channels hold their command" in proc.stderr
    rec = read_recording(cwd / argv[argv.index("--record") + 1])
    assert len(rec) == ticks and rec.state == "closed"


def test_the_documented_fast_run_ends_after_its_duration(tmp_path):
    (command,) = documented_runs((ROOT / "docs" / "running.md").read_text())
    assert command == ("vcontroller run stations/uniaxial.toml --clock fast --duration 2 "
                       "--record x.h5")
    check_documented_fast_run(command, tmp_path)


def test_the_run_in_the_uniaxial_station_comment_ends(tmp_path):
    (command,) = documented_runs(UNIAXIAL.read_text())
    assert "--clock fast" in command and "--record" in command
    check_documented_fast_run(command, tmp_path)


def test_run_help_says_how_a_run_ends_and_its_exit_status():
    proc = run_cli("run", "--help", check=True)
    text = " ".join(proc.stdout.split())
    assert "while no client is connected the fast clock runs freely to the end of the " \
        "duration" in text
    for code in ("0 the run ended as asked", "1 the station file", "3 a station fault",
                 "4 the recording was lost"):
        assert code in text


# ------------------------------------------------------------------ exit status
FAULT_CALC = """\
// divides by zero at tick 100: 0/0 is NaN, assigned to an output signal (a run-time fault)
// @output "Out"  -
"Out" = 0.0 / (real("System Tick Count") - 100.0);
"""


@pytest.mark.parametrize("cause", ["calculation", "interlock"])
def test_a_station_fault_exits_3(tmp_path, scripts, cause):
    from station_helpers import header, valve_loop, write_station

    text = header(startup="high") + valve_loop(scripts, P=1.0, command="""\
  type = "cyclic"
  shape = "sine"
  amplitude = 2.0
  frequency = 1.0
""")
    if cause == "calculation":
        (tmp_path / "divide.calc").write_text(FAULT_CALC)
        text += f"""
[[calculated]]
name = "Divider"
script = "{tmp_path / 'divide.calc'}"
bind = {{ "Out" = "Quotient" }}
"""
    else:
        text += """
[[limits]]
signal = "Pos"
upper = 1.0
action = "interlock"
"""
    station = write_station(tmp_path, text)
    js = tmp_path / "s.json"
    proc = run_cli("run", station, "--clock", "fast", "--duration", "1", "-q",
                   "--summary-json", js)
    assert proc.returncode == 3, proc.stderr
    assert "Traceback" not in proc.stderr
    assert "1000 ticks, 1.000 s simulated" in proc.stderr  # the summary line
    s = read_json(js)
    assert s["exit_status"] == 3
    if cause == "calculation":
        assert 'run-time fault: NaN assigned to output signal "Out"' in proc.stderr
        assert "station fault: 1 calculation fault(s)" in proc.stderr
        (fault,) = s["faults"]
        assert "divide.calc:3:" in fault
    else:
        (cause_text,) = s["interlocks_during_run"]
        assert '"Pos" crossed its upper limit 1' in cause_text
        assert "station fault: interlock (" in proc.stderr


def test_a_killed_recording_writer_ends_the_run_with_a_summary_and_exit_4(tmp_path):
    h5, js = tmp_path / "w.h5", tmp_path / "w.json"
    proc = subprocess.Popen([*VC, "run", UNIAXIAL, "--clock", "realtime", "--no-ports",
                             "--duration", "5", "--record", h5, "--summary-json", js],
                            stderr=subprocess.PIPE, text=True)
    try:
        assert "t=" in proc.stderr.readline()  # running, the writer started before
        (writer,) = (int(p) for p in
                     Path(f"/proc/{proc.pid}/task/{proc.pid}/children").read_text().split())
        deadline = time.monotonic() + 60
        while len(read_recording(h5)) < 512:  # the writer has written something
            assert time.monotonic() < deadline and proc.poll() is None
            time.sleep(0.05)
        before = read_recording(h5)
        os.kill(writer, signal.SIGKILL)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 4, err
    assert "Traceback" not in err and "RecorderError" not in err
    assert "5120 ticks, 5.000 s simulated" in err  # the summary, and the run went on
    assert "recording lost: recording writer for" in err and "killed by SIGKILL" in err
    s = read_json(js)
    assert s["exit_status"] == 4 and s["ticks"] == 5120
    assert "SIGKILL" in s["recording"]["error"]
    # what the writer had written before the kill is kept, whole rows, every tick in order
    after = read_recording(h5)
    assert len(after) >= len(before) > 0
    np.testing.assert_array_equal(after.time, np.arange(len(after)) / 1024)
    np.testing.assert_array_equal(after["Ch 1 Command"][: len(before)],
                                  before["Ch 1 Command"])


# ------------------------------------------------------------------ provenance
def test_a_recording_keeps_its_provenance_and_reruns_from_it(tmp_path):
    import tomllib

    from vcontroller import __version__
    from vcontroller.station.config import load_station

    h5 = tmp_path / "p.h5"
    sets = ["channels[0].modes[0].P=1.25", "sensors[0].noise=0.01"]
    args = ["run", str(UNIAXIAL), "--clock", "fast", "--no-ports", "--duration", "1",
            "--record", str(h5), "--set", sets[0], "--set", sets[1], "--seed", "9", "-q"]
    run_cli(*args, check=True)
    prov = read_recording(h5).provenance
    applied = [*sets, "station.seed=9"]
    assert prov.overrides == applied
    assert prov.seed == 9 and prov.version == __version__
    assert prov.command_line == shlex.join(["vcontroller", *args])
    assert prov.station_file == UNIAXIAL.read_text()
    assert prov.station_path == str(UNIAXIAL)
    effective = tomllib.loads(prov.effective_station)
    assert effective == load_station(UNIAXIAL, applied).raw
    assert effective["channels"][0]["modes"][0]["P"] == 1.25
    assert effective["station"]["seed"] == 9

    # the effective station, beside a calcs/ as the original has one, reruns the recording
    (tmp_path / "stations").mkdir()
    (tmp_path / "calcs").symlink_to(ROOT / "calcs")
    again = tmp_path / "stations" / "again.toml"
    again.write_text(prov.effective_station)
    run_cli("run", again, "--clock", "fast", "--no-ports", "--duration", "1", "--record",
            tmp_path / "again.h5", "-q", check=True)
    a, b = arrays(h5), arrays(tmp_path / "again.h5")
    assert a.keys() == b.keys()
    for key in a:
        assert a[key].tobytes() == b[key].tobytes(), key

    # vcontroller plot --info prints it, plotting nothing
    proc = run_cli("plot", h5, "--info", "--out", tmp_path / "none", check=True)
    out = proc.stdout
    assert f"command line:  {prov.command_line}" in out
    assert "overrides:     --set channels[0].modes[0].P=1.25 --set sensors[0].noise=0.01 " \
        "--set station.seed=9" in out
    assert "seed:          9" in out and f"vcontroller:   {__version__}" in out
    assert "\nP = 1.25\n" in out  # the station as it ran
    assert not (tmp_path / "none").exists()


# ------------------------------------------------------------------ growing oscillation
def test_an_unstable_loop_gets_a_log_line_and_a_stable_one_none(tmp_path):
    js = tmp_path / "u.json"
    proc = run_cli("run", UNIAXIAL, "--clock", "fast", "--no-ports", "--duration", "4", "-q",
                   "--set", "channels[0].modes[0].P=6", "--set", "channels[0].modes[0].D=0",
                   "--summary-json", js)  # P alone, far above its stability limit
    assert proc.returncode == 0, proc.stderr  # a warning, not a fault (the error detector
    lines = [x for x in proc.stderr.splitlines() if "oscillation growing" in x]  # holds it)
    assert len(lines) == 1 and lines[0].startswith('vcontroller: control channel "Ch 1"')
    assert read_json(js)["growing_oscillations"] == 1
    proc = run_cli("run", UNIAXIAL, "--clock", "fast", "--no-ports", "--duration", "10", "-q",
                   "--summary-json", js, check=True)
    assert "oscillation growing" not in proc.stderr
    assert read_json(js)["growing_oscillations"] == 0
