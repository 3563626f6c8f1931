"""The README's commands: exactly two set-up commands, the main job, and the first try.

Every command the README shows is run here (``sh tools/test.sh`` is this suite itself: CI runs
it through .ci/run).  ``sh tools/main.sh`` is the set-up (tools/setup.sh, which the test
command has just run) followed by ``examples/rehearsal_demo.py``; the demo is run here with
its output in a temporary folder.
"""

from __future__ import annotations

import os
import re
import socket
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def sh_blocks() -> list[str]:
    return re.findall(r"```sh\n(.*?)```", README, re.S)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_exactly_two_setup_commands_and_ci_runs_the_second() -> None:
    first = [line.split("#")[0].strip() for line in sh_blocks()[0].splitlines()]
    assert first == ["sh tools/main.sh", "sh tools/test.sh"]
    assert "tools/test.sh" in (ROOT / ".ci" / "run").read_text()
    main = (ROOT / "tools" / "main.sh").read_text()
    assert "setup.sh" in main and "examples/rehearsal_demo.py" in main


def test_the_main_job_runs_and_reports_the_rehearsal(tmp_path: Path) -> None:
    env = dict(os.environ, VCONTROLLER_OUT=str(tmp_path), MPLBACKEND="Agg")
    proc = subprocess.run([sys.executable, "examples/rehearsal_demo.py"], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "The ideal station reproduces the elastic model exactly" in proc.stdout
    assert (tmp_path / "uniaxial.h5").exists()
    assert (tmp_path / "hybrid-uniaxial.json").exists()
    assert "tuned with: vcontroller tune stations/uniaxial.toml" in proc.stdout
    assert (tmp_path / "tune.json").exists() and (tmp_path / "tune.png").exists()
    # the README's table of the rehearsal is this run's: same rows, same figures.  The
    # uniaxial rows go through the swivel friction's stick-slip, which magnifies small
    # differences (a 0.5 % change of P moved the tuned peak by 5 %), and openseespy's
    # arithmetic, so another machine's rounding may move them: 3 % of the peak, 3 points
    rows = {}
    for m in re.finditer(r"(?m)^(reference|ideal|untuned|tuned|frictionless) +([\d.]+) "
                         r"+(?:([+-][\d.]+)%)?", proc.stdout):
        rows[m[1]] = (float(m[2]), float(m[3]) if m[3] else 0.0)
    table = {}
    names = {"reference (elastic element)": "reference", "ideal": "ideal",
             "uniaxial, untuned": "untuned", "uniaxial, tuned (as shipped)": "tuned",
             "uniaxial, tuned, no swivel friction": "frictionless"}
    readme = (ROOT / "README.md").read_text()
    for m in re.finditer(r"(?m)^\| ([^|]+?) \| ([\d.]+) \|\s*([^|]*?)\s*\| [\d.]+ \|$", readme):
        if m[1] in names:
            change = m[3].replace("\u2212", "-").rstrip(" %")
            table[names[m[1]]] = (float(m[2]), float(change) if change else 0.0)
    assert set(table) == set(names.values()) == set(rows), (table, rows)
    for name, (peak, change) in rows.items():
        assert peak == pytest.approx(table[name][0], rel=0.03), name
        assert abs(change - table[name][1]) <= 3.0, name
    # the benchmark table: the main job's rows, same verdicts; the figures through the
    # seeded sensor noise and the plant's RK4, this project's arithmetic throughout, but J4-J9
    # of the diverging case magnify any difference: 2 % of each figure, 0.05 ms of J1
    printed = [ln.split() for ln in proc.stdout.splitlines()
               if re.match(r"^case \d +(lead \+ PI|PI alone|direct) ", ln)]
    shown = [[c.strip() for c in ln.strip("|").split("|")] for ln in readme.splitlines()
             if re.match(r"^\| \d \| (lead \+ PI|PI alone|direct) \|", ln)]
    assert len(printed) == len(shown) == 6, (printed, shown)
    for got, want in zip(printed, shown, strict=True):
        case, rest = got[1], " ".join(got[2:])
        config = "lead + PI" if rest.startswith("lead + PI") else rest.split()[0] + (
            " alone" if rest.startswith("PI alone") else "")
        figures = rest.removeprefix(config).split()
        assert [case, config, figures[0]] == want[:3], (got, want)
        assert abs(float(figures[1]) - float(want[3])) <= 0.05, (got, want)
        for a, b in zip(figures[2:], want[4:], strict=True):
            assert float(a) == pytest.approx(float(b), rel=0.02), (got, want)


def test_the_first_try_with_the_ideal_station_ends_by_itself() -> None:
    """The station and the model of the README's ideal-station block, as a user runs them
    (the port number swapped for a free one, the venv's programs for this interpreter)."""
    (block,) = [b for b in sh_blocks() if "stations/ideal.toml" in b]
    script = block.replace("8090", str(free_port()))
    script = re.sub(r"(?m)^\.venv/bin/vcontroller", f"{sys.executable} -m vcontroller", script)
    script = re.sub(r"(?m)^\.venv/bin/python", sys.executable, script)
    proc = subprocess.run(["bash", "-e", "-c", script + "\nwait $!\n"], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "peak" in proc.stdout.lower()
