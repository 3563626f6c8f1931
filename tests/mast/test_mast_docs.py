"""Every command docs/mast.md and the MAST station file's comments show runs as shown, from
the repository root's layout, and ends by itself (the tune commands are tests/tune's, the
rehearsals and the figure script tests/mast/test_mast_rehearse.py's, with a --summary added,
the sweeps tests/mast/test_mast_sweep.py's)."""

from __future__ import annotations

import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest
from mast_helpers import ROOT, STATION

DOC = ROOT / "docs" / "mast.md"


def _commands() -> list[str]:
    text = DOC.read_text()
    out = [line.strip() for block in re.findall(r"```sh\n(.*?)```", text, flags=re.S)
           for line in block.splitlines() if line.strip().startswith("vcontroller ")]
    for line in STATION.read_text().splitlines():
        m = re.match(r"^#\s+(vcontroller .*)$", line)
        if m:
            out.append(m.group(1).strip())
    return [c for c in out if c.split()[1] not in ("tune", "rehearse", "sweep")]


def test_the_page_shows_commands() -> None:
    assert len(_commands()) >= 4


@pytest.mark.parametrize("command", _commands())
def test_command_runs(command: str, tmp_path: Path) -> None:
    for name in ("stations", "calcs", "examples"):
        (tmp_path / name).symlink_to(ROOT / name)
    words = shlex.split(command)
    proc = subprocess.run([sys.executable, "-m", "vcontroller", *words[1:]], cwd=tmp_path,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
