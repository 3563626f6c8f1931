"""The MAST example (examples/mast/model.toml) rehearsed on stations/mast-6dof.toml: with the
swivel friction off the quasi-static test is stable and follows the reference response; at the
nominal friction the rotational DOFs' measured moments jump from step to step and the test is
unstable in the rotational DOFs (a step oscillation, docs/mast.md); the force-rate
compensation with the gain docs/mast.md gives makes it stable again."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from mast_helpers import ROOT

COMMAND = ["rehearse", "stations/mast-6dof.toml", "--model", "examples/mast/model.toml", "-q"]
FORCE_RATE = ["--set", "compensator.type=force-rate", "--set", "compensator.gain=-3e-11"]
CASES = {0.0: ["--set", "friction.level=0"], 1.0: ["--set", "friction.level=1"],
         "force-rate": ["--set", "friction.level=1", *FORCE_RATE]}


@pytest.fixture(scope="module")
def rehearsals(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """{friction level or "force-rate": (summary, history columns)}, each rehearsed once (the
    commands docs/mast.md shows, with --summary and --history)."""
    tmp = tmp_path_factory.mktemp("mast")
    out = {}
    for level, sets in CASES.items():
        summary, history = tmp / f"s{level}.json", tmp / f"h{level}.csv"
        proc = subprocess.run([sys.executable, "-m", "vcontroller", *COMMAND, *sets,
                               "--summary", str(summary), "--history", str(history)],
                              cwd=ROOT, capture_output=True, text=True, timeout=900)
        assert proc.returncode == 0, proc.stdout + proc.stderr
        cols = np.genfromtxt(history, delimiter=",", names=True)
        out[level] = (json.loads(summary.read_text()), cols)
    return out


def test_friction_off_is_stable_and_tracks(rehearsals) -> None:
    """The command docs/mast.md shows.  J2 (the measured X against its command) is the loop's
    tracking, 2 % when written; J4 (against the exact full-structure reference) adds the
    hybrid loop's own error, 3.7 %: bounds twice those, so a loop that drifts or a DOF map
    that mixes DOFs fails."""
    s, _ = rehearsals[0.0]
    assert s["stable"], s
    assert s["unstable_dofs"] == []
    assert s["steps_done"] == s["steps"] == 600
    assert s["experimental_dofs"] == ["X", "Y", "Z", "RX", "RY", "RZ"]
    assert s["J2"] < 4.0 and s["J4"] < 8.0, (s["J2"], s["J4"])


def step_jumps(cols, dof: str, what: str) -> float:
    """rms of the measured DOF force's change from one model step to the next."""
    return float(np.sqrt(np.mean(np.diff(cols[f"{dof}_{what}"]) ** 2)))


def test_nominal_friction_makes_the_moments_jump(rehearsals) -> None:
    """At friction.level=1 the vertical swivels' friction flips with the actuators' small
    step-to-step reversals, and RX and RY moments jump by about what one vertical actuator's
    reversal makes (2 x 10 kN on a 2 m arm: 4e4 kN mm) each step: tens of times their jumps
    without friction, while the translational forces' jumps stay of the order of their
    frictionless ones (the horizontal swivels' 5 kN against forces of tens of kN)."""
    _, off = rehearsals[0.0]
    _, on = rehearsals[1.0]
    for dof in ("RX", "RY"):
        jump = step_jumps(on, dof, "force_kN")
        assert jump > 2e4 and jump > 20 * step_jumps(off, dof, "force_kN"), dof
    for dof in ("X", "Y"):
        assert step_jumps(on, dof, "force_kN") < 5 * step_jumps(off, dof, "force_kN"), dof


def test_nominal_friction_is_unstable_in_the_rotational_dofs(rehearsals) -> None:
    """At friction.level=1 the swivels' pre-sliding stiffness puts the rotational DOFs beyond
    central difference's limit (docs/mast.md): their trials reverse at every step or two, the
    verdict's step oscillation.  Only rotations are named: the translations' swivel
    stiffness is of the order of the column's, far inside the limit."""
    s, _ = rehearsals[1.0]
    assert not s["stable"], s
    assert s["unstable_dofs"] and set(s["unstable_dofs"]) <= {"RX", "RY", "RZ"}, s
    assert s["instability"].startswith("step oscillation"), s
    assert s["steps_done"] == 600  # a step oscillation does not stop the rehearsal
    assert s["onset_s"] < 0.5, s  # it sets in within the first steps


def test_force_rate_makes_it_stable_again(rehearsals) -> None:
    """compensator.type=force-rate, gain -3e-11 rad s/(kN mm) (docs/mast.md: the rotations'
    apparent stiffness brought under the integrator's limit; the same number in mm s/kN on
    the translations is nothing): stable, and the response much nearer the reference than without
    it (J4 22 % when written, against 68 %)."""
    s, _ = rehearsals["force-rate"]
    s1, _ = rehearsals[1.0]
    assert s["stable"] and s["unstable_dofs"] == [], s
    assert s["steps_done"] == 600
    assert s["J4"] < 0.6 * s1["J4"], (s["J4"], s1["J4"])


def test_the_figure_script_draws_the_figures(tmp_path) -> None:
    """The command docs/mast.md shows for its figures (four rehearsals of its own)."""
    out = tmp_path / "figures"
    proc = subprocess.run([sys.executable, "examples/mast/figures.py", "--out", str(out)],
                          cwd=ROOT, capture_output=True, text=True, timeout=230)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    for name in ("mast-moments.png", "mast-reversals.png"):
        assert (out / name).stat().st_size > 10_000, name


def test_the_openseespy_model_gives_the_same_response(rehearsals, tmp_path) -> None:
    """examples/mast/opensees_mast.py, the same model with a 6-DOF genericClient element, run
    by ``vcontroller rehearse --client`` (the command docs/mast.md shows, with --out): stable,
    and the peaks of the DOFs the earthquake drives (X, Y, RX, RY) are the in-process
    rehearsal's (the same scheme and station; OpenSees's round-off and its own message
    sequence: 0.3 % when written, bound 2 %)."""
    pytest.importorskip("openseespy.opensees")
    peaks, summary = tmp_path / "peaks.json", tmp_path / "s.json"
    client = (f"{sys.executable} examples/mast/opensees_mast.py --port {{port}} "
              f"--out {peaks}")
    proc = subprocess.run([sys.executable, "-m", "vcontroller", "rehearse",
                           "stations/mast-6dof.toml", "--set", "friction.level=0", "-q",
                           "--summary", str(summary), "--client", client],
                          cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    s = json.loads(summary.read_text())
    assert s["stable"] and s["steps_done"] == 600, s
    got = json.loads(peaks.read_text())["peaks"]
    _, cols = rehearsals[0.0]
    for j in (0, 1, 3, 4):
        want = float(np.max(np.abs(cols[f"u{j}_mm"])))
        assert abs(got[j] - want) <= 0.02 * want, (j, got[j], want)


def test_the_openseespy_model_sees_the_instability_too(tmp_path) -> None:
    """The same model as an openseespy genericClient (``--client``) at the nominal friction:
    the client rehearsal's verdict watches its trials step by step too, and names the
    rotational DOFs."""
    pytest.importorskip("openseespy.opensees")
    summary = tmp_path / "s.json"
    client = f"{sys.executable} examples/mast/opensees_mast.py --port {{port}}"
    proc = subprocess.run([sys.executable, "-m", "vcontroller", "rehearse",
                           "stations/mast-6dof.toml", "--set", "friction.level=1", "-q",
                           "--summary", str(summary), "--client", client],
                          cwd=ROOT, capture_output=True, text=True, timeout=230)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    s = json.loads(summary.read_text())
    assert not s["stable"] and s["instability"].startswith("step oscillation"), s
    assert s["unstable_dofs"] and set(s["unstable_dofs"]) <= {"RX", "RY", "RZ"}, s
