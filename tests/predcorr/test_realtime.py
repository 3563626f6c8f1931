"""The predictor-corrector port under ``--clock realtime`` with a real openseespy model
(tests/predcorr/sdof_explicit.py, one trial per step) on the ideal station.

On the ideal station a step's reply is K times its target exactly, whatever the command did
between the targets, so the model's response must equal the fast clock's bit for bit; what
differs is how the station got there: extrapolated and interpolated substeps, deadline misses
and holds.
"""

from __future__ import annotations

import itertools
import json
import subprocess
import sys
from pathlib import Path

import pytest
from hybrid_helpers import IDEAL, PY, REPO, WATCHDOG, Station, kill

pytest.importorskip("openseespy.opensees")

CLIENT = Path(__file__).with_name("sdof_explicit.py")
PC = 'ports[0].command="predictor-corrector"'
STEPS = 100


def model(port: int, out: Path, *extra: str, timeout: float = 40.0) -> dict:
    cmd = [PY, str(CLIENT), "--port", str(port), "--steps", str(STEPS), "--out", str(out),
           *extra]
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(out.read_text())


def run_station(tmp_path: Path, name: str, *args: str, sleep: str = "0") -> tuple[dict, dict, str]:
    """``vcontroller run`` (no -q: the status line is on) and the model; returns the model's
    result, the station's summary JSON and its stderr."""
    summary = tmp_path / f"{name}.json"
    cmd = [PY, "-m", "vcontroller", "run", str(IDEAL), "--port", "0", "--until-done",
           "--set", PC, "--summary-json", str(summary), *args]
    st = subprocess.Popen(cmd, cwd=REPO, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                          stderr=subprocess.PIPE, text=True)
    WATCHDOG.register(st)
    try:
        line = st.stdout.readline()  # type: ignore[union-attr]
        assert line.startswith("listening genericclient"), line
        port = int(line.split()[2])
        result = model(port, tmp_path / f"{name}-model.json", "--sleep", sleep)
        _, err = st.communicate(timeout=30)
    finally:
        kill(st)
    assert st.returncode == 0, err[-3000:]
    return result, json.loads(summary.read_text()), err


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """The same model on the fast clock (no time passes while the model computes)."""
    tmp = tmp_path_factory.mktemp("ref")
    with Station(IDEAL, sets=[PC]) as st:
        return model(st.port, tmp / "fast.json")


def figures(summary: dict) -> dict:
    (pc,) = summary["predictor_corrector"]
    return pc


def test_fast_clock_never_extrapolates(tmp_path: Path) -> None:
    _, summary, err = run_station(tmp_path, "fast", "--clock", "fast", "-q")
    pc = figures(summary)
    assert pc["steps"] == STEPS + 1  # the element's first trial, then one per step
    assert pc["deadline_misses"] == pc["extrapolated_substeps"] == pc["held_ticks"] == 0
    assert pc["interpolated_substeps"] == pc["steps"] * pc["substeps"]
    assert "predictor-corrector, 10 substeps a step" in err


def test_a_client_that_keeps_up(tmp_path: Path, reference: dict) -> None:
    """--time-scale 5: 50 substeps (49 ms) a 10 ms model step, far more than the model needs."""
    result, summary, err = run_station(tmp_path, "keeps-up", "--clock", "realtime",
                                       "--time-scale", "5")
    pc = figures(summary)
    assert pc["substeps"] == 50
    assert result["disp"] == reference["disp"]  # the reply is K x target: exactly
    assert result["force"] == reference["force"]
    assert pc["extrapolated_substeps"] > 0 and pc["interpolated_substeps"] > 0
    # a shared machine may deschedule the model for a step now and then, no more
    assert pc["deadline_misses"] <= 0.02 * pc["steps"]
    assert pc["tracking_error_peak"] == 0.0  # the ideal station follows its command exactly
    assert "pc miss" in err  # the status line


def test_a_slow_client_holds_rather_than_jumps(tmp_path: Path, reference: dict) -> None:
    """The model sleeps 30 ms a step; a step is 10 substeps (9.8 ms): every step is late."""
    result, summary, err = run_station(tmp_path, "slow", "--clock", "realtime", sleep="0.03")
    pc = figures(summary)
    assert result["disp"] == reference["disp"]  # slower, never wrong
    assert pc["deadline_misses"] >= 0.9 * STEPS
    assert pc["held_ticks"] > pc["deadline_misses"]
    assert "deadline misses" in err and "held" in err
    # the command never jumps: no tick moves it more than a few substeps of the model's motion
    d = [0.0, *reference["disp"]]
    per_substep = max(abs(b - a) for a, b in itertools.pairwise(d)) / pc["substeps"]
    assert pc["max_command_change"] <= 3 * per_substep, (pc, per_substep)
    assert pc["max_command_change"] > 0


def test_bad_command_and_substeps_refused(tmp_path: Path) -> None:
    for bad, what in (('ports[0].command="spline"', "ports[0].command"),
                      ("ports[0].substeps=5", "ports[0].substeps")):
        proc = subprocess.run([PY, "-m", "vcontroller", "run", str(IDEAL), "--clock", "fast",
                               "--duration", "0.1", "-q", "--set", PC, "--set", bad],
                              cwd=REPO, capture_output=True, text=True, timeout=60)
        assert proc.returncode == 1
        assert what in proc.stderr


def test_time_scale_must_be_positive() -> None:
    proc = subprocess.run([PY, "-m", "vcontroller", "run", str(IDEAL), "--clock", "fast",
                           "--duration", "0.1", "-q", "--time-scale", "0"],
                          cwd=REPO, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 1
    assert "--time-scale must be a positive number" in proc.stderr


if __name__ == "__main__":  # pragma: no cover
    sys.exit(pytest.main([__file__, "-q"]))
