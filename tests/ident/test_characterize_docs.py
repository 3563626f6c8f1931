"""docs/characterization.md: every command runs (in its own process, under a timeout) with
the exit status the doc gives, prints exactly the stdout shown under it and the stderr lines
shown; every ```python block runs to its end.

`vcontroller characterize` runs as ``python -m vcontroller.commands.characterize`` (the same
parser and run function cli.py registers).  The commands write their recordings into a
temporary folder that links to the repository's stations/ and calcs/.
"""

from __future__ import annotations

import os
import re
import shlex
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


def commands() -> list[tuple[int, str, int, str | None, list[str]]]:
    """(line, command, exit status, stdout or None, stderr lines) for each ```sh command."""
    text = DOC.read_text()
    found: list[list] = []
    for m in FENCE.finditer(text):
        lang, body = m.group(1), m.group(2)
        line = text.count("\n", 0, m.start()) + 1
        if lang == "sh":
            for command in body.strip().splitlines():
                status = EXIT.search(command)
                found.append([line, EXIT.sub("", command), int(status.group(1)) if status
                              else 0, None, []])
        elif found and lang == "text" and found[-1][3] is None:
            found[-1][3] = body
        elif found and lang == "" and not found[-1][4]:
            found[-1][4] = body.strip().splitlines()
    return [tuple(f) for f in found]


def python_blocks() -> list[tuple[int, str]]:
    text = DOC.read_text()
    return [(text.count("\n", 0, m.start()) + 1, m.group(2)) for m in FENCE.finditer(text)
            if m.group(1) == "python"]


def test_the_doc_shows_each_test() -> None:
    shown = " ".join(c for _, c, *_ in commands())
    for test in ("square", "sine", "sweep", "noise"):
        assert f"--test {test}" in shown
    assert "--clock realtime" in shown and "--repeats" in shown and "--set" in shown


@pytest.mark.parametrize(("line", "command", "status", "stdout", "stderr"), commands(),
                         ids=[f"line{c[0]}" for c in commands()])
def test_command_runs_as_shown(tmp_path: Path, line: int, command: str, status: int,
                               stdout: str | None, stderr: list[str]) -> None:
    for name in ("stations", "calcs"):
        (tmp_path / name).symlink_to(REPO / name)
    words = shlex.split(command)
    assert words[:2] == ["vcontroller", "characterize"], command
    proc = subprocess.run([sys.executable, "-m", "vcontroller.commands.characterize",
                           *words[2:]], cwd=tmp_path, env=env(), capture_output=True,
                          text=True, timeout=TIMEOUT)
    where = f"docs/characterization.md:{line}: {command}\n{proc.stdout}\n{proc.stderr}"
    assert proc.returncode == status, where
    if stdout is not None:
        assert proc.stdout == stdout, where
    elif status == 1:
        assert proc.stdout == "", where
    for expected in stderr:
        assert expected in proc.stderr.splitlines(), where


@pytest.mark.parametrize(("line", "code"), python_blocks(),
                         ids=[f"line{n}" for n, _ in python_blocks()])
def test_python_snippet_runs(line: int, code: str) -> None:
    proc = subprocess.run([sys.executable, "-c", code], cwd=REPO, env=env(),
                          capture_output=True, text=True, timeout=TIMEOUT)
    assert proc.returncode == 0, f"docs/characterization.md:{line}\n{proc.stdout}\n{proc.stderr}"
    expected = re.findall(r"#\s+(\S.*)$", code, re.M)  # the values the comments promise
    for value in expected:
        assert value in proc.stdout.splitlines(), f"docs/characterization.md:{line}: {value!r}"
