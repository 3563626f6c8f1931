"""docs/python-api.md: every ```python block runs to the end by itself (in its own process,
from the repository's top folder, under a timeout), and every ```sh command too."""

from __future__ import annotations

import re
import shlex
import subprocess

import pytest
from api_helpers import PY, REPO, SUBPROCESS_TIMEOUT, env

DOC = REPO / "docs" / "python-api.md"
BLOCK = re.compile(r"^```(python|sh)\n(.*?)^```", re.M | re.S)


def blocks(kind: str) -> list[tuple[int, str]]:
    text = DOC.read_text()
    return [(text.count("\n", 0, m.start()) + 1, m.group(2)) for m in BLOCK.finditer(text)
            if m.group(1) == kind]


def test_the_doc_has_snippets() -> None:
    assert len(blocks("python")) >= 8


@pytest.mark.parametrize(("line", "code"), blocks("python"),
                         ids=[f"line{n}" for n, _ in blocks("python")])
def test_python_snippet_runs(line: int, code: str) -> None:
    out = subprocess.run([PY, "-c", code], cwd=REPO, env=env(), capture_output=True,
                         text=True, timeout=SUBPROCESS_TIMEOUT)
    assert out.returncode == 0, f"docs/python-api.md:{line}\n{out.stdout}\n{out.stderr}"


@pytest.mark.parametrize(("line", "code"), blocks("sh"),
                         ids=[f"line{n}" for n, _ in blocks("sh")])
def test_shell_command_runs(line: int, code: str) -> None:
    for command in code.strip().splitlines():
        words = shlex.split(command)
        assert words[0] == "vcontroller", command
        out = subprocess.run([PY, "-m", "vcontroller", *words[1:]], cwd=REPO, env=env(),
                             capture_output=True, text=True, timeout=SUBPROCESS_TIMEOUT)
        assert out.returncode == 0, f"docs/python-api.md:{line}: {command}\n{out.stderr}"
