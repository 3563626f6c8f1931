"""docs/characterization.md: every command runs as typed (``vcontroller ...`` is
``python -m vcontroller ...``, the package's command line, in its own process, under a
timeout) with the exit status the doc gives, prints exactly the stdout shown under it and the
stderr lines shown; every ```python block runs to its end.

The lines of one ```sh block run in order in one temporary folder holding a copy of the
repository's stations/ (`--into` writes beside the station) and a link to its calcs/; a
`next:` line printed by one command is the command the block runs after it.
"""

from __future__ import annotations

import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
DOC = REPO / "docs" / "characterization.md"
FENCE = re.compile(r"^```(\w*)\n(.*?)^```", re.M | re.S)
EXIT = re.compile(r"\s+#\s*exit status (\d+)\s*$")
TIMEOUT = 180.0


def env() -> dict[str, str]:
    """This checkout's package first on the path."""
    e = dict(os.environ)
    e["PYTHONPATH"] = str(REPO) + (os.pathsep + e["PYTHONPATH"] if e.get("PYTHONPATH") else "")
    return e


def sessions() -> list[tuple[int, list[tuple[str, int]], str | None, list[str]]]:
    """(line, [(command, exit status)], stdout, stderr lines) per ```sh block; the stdout and
    stderr shown after a block belong to its last command."""
    text = DOC.read_text()
    found: list[list] = []
    for m in FENCE.finditer(text):
        lang, body = m.group(1), m.group(2)
        line = text.count("\n", 0, m.start()) + 1
        if lang == "sh":
            cmds = []
            for command in body.strip().splitlines():
                status = EXIT.search(command)
                cmds.append((EXIT.sub("", command), int(status.group(1)) if status else 0))
            found.append([line, cmds, None, []])
        elif found and lang == "text" and found[-1][2] is None:
            found[-1][2] = body
        elif found and lang == "" and not found[-1][3]:
            found[-1][3] = body.strip().splitlines()
    return [tuple(f) for f in found]


def python_blocks() -> list[tuple[int, str]]:
    text = DOC.read_text()
    return [(text.count("\n", 0, m.start()) + 1, m.group(2)) for m in FENCE.finditer(text)
            if m.group(1) == "python"]


def test_the_doc_shows_each_test() -> None:
    shown = " ".join(c for _, cmds, *_ in sessions() for c, _ in cmds)
    for test in ("square", "sine", "sweep", "noise"):
        assert f"--test {test}" in shown
    assert "--clock realtime" in shown and "--repeats" in shown and "--set" in shown
    # the chain: characterize -> identify --into -> check and run the identified station
    chain = [c for _, cmds, *_ in sessions() if len(cmds) > 1 for c, _ in cmds]
    assert [shlex.split(c)[1] for c in chain] == ["characterize", "identify", "check", "run"]
    assert "--into stations/uniaxial.toml" in chain[1]
    assert all("stations/uniaxial.identified.toml" in c for c in chain[2:])


@pytest.mark.parametrize(("line", "cmds", "stdout", "stderr"), sessions(),
                         ids=[f"line{c[0]}" for c in sessions()])
def test_commands_run_as_shown(tmp_path: Path, line: int, cmds: list[tuple[str, int]],
                               stdout: str | None, stderr: list[str]) -> None:
    shutil.copytree(REPO / "stations", tmp_path / "stations")
    (tmp_path / "calcs").symlink_to(REPO / "calcs")
    following = None
    for i, (command, status) in enumerate(cmds):
        words = shlex.split(command)
        assert words[0] == "vcontroller", command
        if following is not None:
            assert command == following, f"docs/characterization.md:{line}: not the next line"
        proc = subprocess.run([sys.executable, "-m", "vcontroller", *words[1:]], cwd=tmp_path,
                              env=env(), capture_output=True, text=True, timeout=TIMEOUT)
        where = f"docs/characterization.md:{line}: {command}\n{proc.stdout}\n{proc.stderr}"
        assert proc.returncode == status, where
        nxt = [ln for ln in proc.stdout.splitlines() if ln.startswith("next: ")]
        following = nxt[-1].removeprefix("next: ") if nxt else None
        if i < len(cmds) - 1:
            continue
        if stdout is not None:
            assert proc.stdout == stdout, where
        elif status == 1:
            assert proc.stdout == "", where
        for expected in stderr:
            assert expected in proc.stderr.splitlines(), where
    if len(cmds) > 1:  # the chain wrote, checked and ran the identified-plant station
        assert (tmp_path / "stations" / "uniaxial.identified.toml").exists()
        assert (tmp_path / "identified.h5").exists()


@pytest.mark.parametrize(("line", "code"), python_blocks(),
                         ids=[f"line{n}" for n, _ in python_blocks()])
def test_python_snippet_runs(line: int, code: str) -> None:
    proc = subprocess.run([sys.executable, "-c", code], cwd=REPO, env=env(),
                          capture_output=True, text=True, timeout=TIMEOUT)
    assert proc.returncode == 0, f"docs/characterization.md:{line}\n{proc.stdout}\n{proc.stderr}"
    expected = re.findall(r"#\s+(\S.*)$", code, re.M)  # the values the comments promise
    for value in expected:
        assert value in proc.stdout.splitlines(), f"docs/characterization.md:{line}: {value!r}"
