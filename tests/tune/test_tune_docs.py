"""Every `vcontroller tune` command in docs/tuning.md and in the shipped stations' comments
runs as shown (through the command module) and ends by itself."""

from __future__ import annotations

import re
import shlex

import pytest
from tune_helpers import ROOT, run_tune


def _doc_commands() -> list[str]:
    text = (ROOT / "docs" / "tuning.md").read_text()
    blocks = re.findall(r"```sh\n(.*?)```", text, flags=re.S)
    return [line.strip() for b in blocks for line in b.splitlines()
            if line.strip().startswith("vcontroller tune ")]


def _station_commands() -> list[str]:
    out = []
    for path in sorted((ROOT / "stations").glob("*.toml")):
        for line in path.read_text().splitlines():
            m = re.match(r"^\s*#\s*(vcontroller tune .*)$", line)
            if m:
                out.append(m.group(1).strip())
    return out


def test_docs_show_commands():
    assert len(_doc_commands()) >= 2


@pytest.mark.parametrize("command", _doc_commands() + _station_commands())
def test_command_runs(command, tmp_path):
    (tmp_path / "stations").symlink_to(ROOT / "stations")
    (tmp_path / "calcs").symlink_to(ROOT / "calcs")
    words = shlex.split(command)
    assert words[:2] == ["vcontroller", "tune"]
    proc = run_tune(*words[2:], cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "after" in proc.stdout
