"""`vcontroller sweep` run as a user runs it: grid and Latin hypercube sweeps of the SDOF
model on the ideal station (each case a few hundred steps), failed and hanging cases, a
sweep killed with SIGKILL and resumed, and bad input refused before any case runs."""

from __future__ import annotations

import json
import os
import select
import signal
import subprocess
import time
from pathlib import Path

import pytest
from sweep_helpers import REPO, kill_group, rows, run_sweep, sweep_command, without_timing

from vcontroller.hybrid.sweep import METRICS


def test_a_grid_over_two_keys(tmp_path: Path) -> None:
    out = tmp_path / "grid"
    done = run_sweep("--vary", "actuator.delay=0,0.004",
                     "--vary", "model.excitation.initial_displacement=[0.005],[0.01]",
                     "--out", str(out), "--jobs", "2")
    assert done.returncode == 0, done.stderr
    assert done.stdout == (f"sweep: 4 cases in {out}/results.csv: 4 ok (0 unstable), "
                           "0 failed; 1 plot(s)\n")
    got = rows(out)
    assert list(got[0]) == ["case", "actuator.delay", "model.excitation.initial_displacement",
                            *METRICS, "status"]
    assert [(r["case"], r["actuator.delay"], r["model.excitation.initial_displacement"])
            for r in got] == [("0", "0", "[0.005]"), ("1", "0", "[0.01]"),
                              ("2", "0.004", "[0.005]"), ("3", "0.004", "[0.01]")]
    assert all(r["status"] == "ok" and r["stable"] == "true" for r in got)
    # the ideal station without delay: no tracking error, the force is k_e x (5 kN at 5 mm)
    assert float(got[0]["J2"]) == 0.0 and float(got[0]["peak_force"]) == pytest.approx(5.0)
    assert float(got[1]["peak_force"]) == pytest.approx(10.0)
    # with 4 ms of delay the measured displacement lags: J1 is the delay (to a tick)
    assert float(got[2]["J1"]) == pytest.approx(4.0, abs=1000 / 1024)
    assert float(got[2]["J2"]) > 0 and got[2]["J2"] == got[3]["J2"]  # linear: scale-free
    definition = json.loads((out / "sweep.json").read_text())
    assert definition["vary"] == [
        {"key": "actuator.delay", "spec": "0,0.004"},
        {"key": "model.excitation.initial_displacement", "spec": "[0.005],[0.01]"}]
    assert definition["cases"] == [[0, [0.005]], [0, [0.01]], [0.004, [0.005]],
                                   [0.004, [0.01]]]
    assert definition["design"] == "grid" and definition["seed"] == 0
    # plots over the numeric keys only (a map needs two of them)
    assert sorted(p.name for p in out.glob("*.png")) == ["J2-vs-actuator.delay.png"]
    # the same command again: every case is there, nothing runs, the file is unchanged
    before = (out / "results.csv").read_bytes()
    again = run_sweep("--vary", "actuator.delay=0,0.004",
                      "--vary", "model.excitation.initial_displacement=[0.005],[0.01]",
                      "--out", str(out))
    assert again.returncode == 0 and "sweep: case" not in again.stderr
    assert (out / "results.csv").read_bytes() == before


def test_a_latin_hypercube_is_reproducible(tmp_path: Path) -> None:
    args = ["--vary", "actuator.delay=uniform(0,0.006)",
            "--vary", "model.model.damping=normal(10000,1000)",
            "--design", "lhs", "--samples", "4", "--seed", "3", "--jobs", "2",
            "--metric", "rms_error"]
    first = run_sweep(*args, "--out", str(tmp_path / "a"))
    assert first.returncode == 0, first.stderr
    second = run_sweep(*args, "--out", str(tmp_path / "b"))
    assert second.returncode == 0, second.stderr
    a, b = rows(tmp_path / "a"), rows(tmp_path / "b")
    assert without_timing((tmp_path / "a" / "results.csv").read_text()) == \
        without_timing((tmp_path / "b" / "results.csv").read_text())
    delays = sorted(float(r["actuator.delay"]) for r in a)
    assert [int(d / 0.0015) for d in delays] == [0, 1, 2, 3]  # one case per quarter
    assert all(r["status"] == "ok" for r in b)
    cases = json.loads((tmp_path / "a" / "sweep.json").read_text())["cases"]
    assert [[float(r["actuator.delay"]), float(r["model.model.damping"])] for r in a] == cases
    assert (tmp_path / "a" / "stability-map.png").exists()
    assert (tmp_path / "a" / "rms_error-vs-actuator.delay.png").exists()


def test_a_failing_case_and_a_hanging_one_do_not_stop_the_sweep(tmp_path: Path) -> None:
    out = tmp_path / "fail"
    done = run_sweep("--vary", "model.excitation.duration=0.2,-1,1000,0.3", "--out", str(out),
                     "--jobs", "2", "--timeout", "20")
    assert done.returncode == 0, done.stderr
    got = {r["case"]: r for r in rows(out)}
    assert got["0"]["status"] == "ok" and got["3"]["status"] == "ok"
    assert got["1"]["status"] == ("error: ModelError: --set excitation.duration=-1: key "
                                  "'excitation.duration': must be > 0, got -1")
    assert got["2"]["status"] == "timeout after 20 s"
    assert got["1"]["J2"] == got["2"]["J2"] == ""
    assert "4 cases" in done.stdout and "2 ok (0 unstable), 2 failed" in done.stdout


def _lines(path: Path) -> int:
    try:
        return path.read_bytes().count(b"\n")
    except FileNotFoundError:
        return 0


def test_a_sweep_killed_with_sigkill_resumes_to_the_uninterrupted_result(tmp_path: Path
                                                                         ) -> None:
    args = ["--vary", "actuator.delay=0:0.006:4", "--vary", "model.model.damping=8000,12000",
            "--set", "model.excitation.duration=0.5", "--jobs", "1"]
    whole = run_sweep(*args, "--out", str(tmp_path / "whole"))
    assert whole.returncode == 0, whole.stderr
    out = tmp_path / "cut"
    proc = subprocess.Popen(sweep_command(*args, "--out", str(out)), cwd=REPO,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 180
        while _lines(out / "results.csv") < 4 and time.monotonic() < deadline:  # 3 cases
            assert proc.poll() is None, "the sweep ended before it was killed"
            time.sleep(0.05)
    finally:
        kill_group(proc, signal.SIGKILL)  # the sweep and its workers, mid-run
    kept = _lines(out / "results.csv") - 1
    assert 3 <= kept < 8
    with open(out / "results.csv", "ab") as f:  # as if the kill had cut a write short
        f.write(b"7,0.006,12000,tr")
    resumed = run_sweep(*args, "--out", str(out))
    assert resumed.returncode == 0, resumed.stderr
    ran = [line for line in resumed.stderr.splitlines() if line.startswith("sweep: case")]
    assert len(ran) == 8 - kept  # no finished case run twice
    assert without_timing((out / "results.csv").read_text()) == \
        without_timing((tmp_path / "whole" / "results.csv").read_text())


def test_a_different_sweep_in_the_same_folder_is_refused(tmp_path: Path) -> None:
    out = tmp_path / "one"
    assert run_sweep("--vary", "actuator.delay=0,0.002", "--out", str(out)).returncode == 0
    other = run_sweep("--vary", "actuator.delay=0,0.003", "--out", str(out))
    assert other.returncode == 1
    assert other.stderr.startswith(f"vcontroller sweep: {out}: holds a different sweep (its "
                                   "'vary' differs")
    seeded = run_sweep("--vary", "actuator.delay=0,0.002", "--seed", "1", "--out", str(out))
    assert seeded.returncode == 1 and "its 'seed' differs" in seeded.stderr


@pytest.mark.parametrize(("args", "message"), [
    (["--vary", "actuator.dely=0,0.01"],
     "--set actuator.dely=0: unknown key 'dely' (did you mean 'delay'?)"),
    (["--vary", "model.excitation.scael=1,2"],
     "key 'excitation.scael': unknown key in [excitation]; did you mean 'scale'?"),
    (["--vary", "actuator.delay=0:0.01"], "--vary actuator.delay=0:0.01: a range is a:b:n"),
    (["--vary", "actuator.delay=normal(0,1)"],
     "--vary actuator.delay=normal(0,1): a distribution needs --design lhs"),
    (["--vary", 'actuator.delay="x"'], "actuator.delay"),
    (["--vary", "actuator.delay=0", "--set", "compensator.tpye=1"], "compensator.tpye"),
    (["--vary", "actuator.delay=0", "--metric", "J22"], "--metric J22: not a results.csv"),
])
def test_bad_input_is_refused_before_any_case_runs(tmp_path: Path, args: list[str],
                                                   message: str) -> None:
    out = tmp_path / "bad"
    done = run_sweep(*args, "--out", str(out), timeout=120)
    assert done.returncode == 1
    assert done.stderr.startswith("vcontroller sweep: ") and message in done.stderr
    assert not os.path.exists(out / "results.csv")


def test_ctrl_c_stops_the_sweep_with_130_and_the_same_command_continues(tmp_path: Path
                                                                        ) -> None:
    args = ["--vary", "actuator.delay=0:0.006:6", "--jobs", "1"]
    out = tmp_path / "int"
    proc = subprocess.Popen(sweep_command(*args, "--out", str(out)), cwd=REPO,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 180
        while _lines(out / "results.csv") < 2 and time.monotonic() < deadline:
            time.sleep(0.05)
        os.kill(proc.pid, signal.SIGINT)  # the sweep's own process, as Ctrl-C reaches it
        assert proc.wait(timeout=60) == 130
    finally:
        kill_group(proc)
    kept = _lines(out / "results.csv") - 1
    assert 1 <= kept < 6
    resumed = run_sweep(*args, "--out", str(out))
    assert resumed.returncode == 0, resumed.stderr
    assert [r["case"] for r in rows(out)] == [str(i) for i in range(6)]
    assert resumed.stderr.count("sweep: case") == 6 - kept


def test_on_a_terminal_the_progress_is_a_bar(tmp_path: Path) -> None:
    import pty

    parent, child = pty.openpty()
    proc = subprocess.Popen(sweep_command("--vary", "actuator.delay=0,0.002", "--out",
                                          str(tmp_path / "tty"), "--jobs", "1"),
                            cwd=REPO, stdout=subprocess.DEVNULL, stderr=child,
                            start_new_session=True)
    os.close(child)
    seen = b""
    deadline = time.monotonic() + 180
    try:
        while time.monotonic() < deadline:
            if not select.select([parent], [], [], 1.0)[0]:
                continue
            try:
                chunk = os.read(parent, 4096)
            except OSError:  # EIO: the sweep closed its end
                break
            if not chunk:
                break
            seen += chunk
        assert proc.wait(timeout=120) == 0
    finally:
        kill_group(proc)
        os.close(parent)
    text = seen.decode("utf-8", "replace")
    assert "2/2" in text and "0 failed" in text and "ETA" in text
    assert "sweep: case" not in text  # no plain lines on a terminal
