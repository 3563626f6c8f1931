"""Running a documentation page's blocks as a user does: the fenced blocks of a page, a
folder that sees the repository's stations, calcs and examples (so outputs land there, not in
the repository), and a shell with the venv first on PATH (``vcontroller`` and ``python`` are
the venv's).  Shared by the rehearsal, margin and sweep pages' tests."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def doc_blocks(doc: Path, lang: str) -> list[str]:
    """The bodies of the page's fenced blocks of one language, in order."""
    found = re.findall(r"^```(\w+)\n(.*?)^```$", doc.read_text(), flags=re.S | re.M)
    return [body for kind, body in found if kind == lang]


def repo_view(folder: Path) -> Path:
    """``folder`` with links to the repository's stations, calcs and examples."""
    for name in ("stations", "calcs", "examples"):
        (folder / name).symlink_to(REPO / name)
    return folder


def venv_shell(line: str, cwd: Path, timeout: float = 300.0,
               **kw) -> subprocess.CompletedProcess:
    """``bash -c line`` in ``cwd`` with this interpreter's bin folder first on PATH."""
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}"
           f"{os.environ.get('PATH', '')}"}
    return subprocess.run(["bash", "-c", line], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=timeout, **kw)
