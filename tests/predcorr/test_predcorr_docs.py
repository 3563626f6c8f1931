"""docs/methods/predictor-corrector.md, run: its shell block as a user would run it (each
station in the background, then its model), with the page's port swapped for free ones; the
summary lines the page shows, in form; the station-file keys it shows, accepted."""

from __future__ import annotations

import json
import re
import shlex
import socket
import subprocess
from pathlib import Path

import pytest
from hybrid_helpers import IDEAL, PY, REPO, WATCHDOG, kill

pytest.importorskip("openseespy.opensees")

DOC = REPO / "docs" / "methods" / "predictor-corrector.md"


def blocks(lang: str) -> list[str]:
    found = re.findall(r"^```(\w*)\n(.*?)^```$", DOC.read_text(), flags=re.S | re.M)
    return [body for kind, body in found if kind == lang]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def argv(line: str) -> list[str]:
    words = shlex.split(line)
    if words[0] == "python":
        words[0] = PY
    elif words[0] == "vcontroller":
        words[:1] = [PY, "-m", "vcontroller"]
    return [str(REPO / w) if w.startswith(("tests/", "stations/")) else w for w in words]


def test_the_pages_runs(tmp_path: Path) -> None:
    (block,) = blocks("sh")
    lines = block.strip().splitlines()
    assert len(lines) == 4
    summaries = []
    for station_line, model_line in zip(lines[::2], lines[1::2], strict=True):
        port = str(free_port())
        st = subprocess.Popen([*argv(station_line.rstrip("& ").replace("8090", port)), "-q"],
                              cwd=tmp_path, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True)
        WATCHDOG.register(st)
        try:
            assert st.stdout.readline().startswith("listening genericclient")  # type: ignore
            done = subprocess.run(argv(model_line.replace("8090", port)), cwd=tmp_path,
                                  capture_output=True, text=True, timeout=40)
            assert done.returncode == 0, done.stderr[-2000:]
            _, err = st.communicate(timeout=30)
        finally:
            kill(st)
        assert st.returncode == 0, err[-2000:]
        shown = re.search(r"predictor-corrector, \d+ substeps a step: .*", err)
        assert shown, err
        summaries.append(shown.group(0))
    text = blocks("text")[0]
    for got, want in zip(summaries, re.findall(r"predictor-corrector, .*", text), strict=True):
        # the page's figures are one run's; the form and the substeps are every run's
        assert want.split(":")[0] in got
        assert re.sub(r"[\d.]+", "#", got) == re.sub(r"[\d.]+", "#", want), (got, want)
    for name in ("keeps-up-model.json", "slow-model.json"):
        assert len(json.loads((tmp_path / name).read_text())["disp"]) == 100
    slow = json.loads((tmp_path / "slow.json").read_text())["predictor_corrector"][0]
    assert slow["deadline_misses"] > 0 and slow["held_ticks"] > 0


def test_the_pages_station_keys_are_accepted(tmp_path: Path) -> None:
    toml = next(b for b in blocks("toml"))
    assert 'command = "predictor-corrector"' in toml and "substeps = 50" in toml
    done = subprocess.run([PY, "-m", "vcontroller", "run", str(IDEAL), "--clock", "fast",
                           "--duration", "0.05", "-q", "--port", "0",
                           "--set", 'ports[0].command="predictor-corrector"',
                           "--set", "ports[0].substeps=50"],
                          cwd=REPO, capture_output=True, text=True, timeout=60,
                          stdin=subprocess.DEVNULL)
    assert done.returncode == 0, done.stderr
    assert "predictor-corrector, 50 substeps a step" in done.stderr
