"""Shared bits of the facade tests: paths, the environment that runs this worktree's package
in a subprocess, and a small station written next to its scripts."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
STATIONS = REPO / "stations"
IDEAL = STATIONS / "ideal.toml"
UNIAXIAL = STATIONS / "uniaxial.toml"
PY = sys.executable
SUBPROCESS_TIMEOUT = 120.0


def env() -> dict[str, str]:
    """This checkout's package first on the path (the venv may point at another one)."""
    e = dict(os.environ)
    e["PYTHONPATH"] = str(REPO) + (os.pathsep + e["PYTHONPATH"] if e.get("PYTHONPATH") else "")
    return e


def vcontroller(*args: str, cwd: Path = REPO) -> subprocess.CompletedProcess:
    """``python -m vcontroller ARGS`` with a timeout."""
    return subprocess.run([PY, "-m", "vcontroller", *args], cwd=cwd, env=env(),
                          capture_output=True, text=True, timeout=SUBPROCESS_TIMEOUT)


# a calculation that divides by z twice: z is 0 only the second time (script line 9)
TWICE_CALC = """\
// divides by z twice; z is 0 only the second time
// @input  "In"   -
// @output "Out"  -
int k;
int z;
z = 1;
k = 7 / z;
z = 0;
k = 7 / z;
"Out" = k + "In";
"""

TWICE_TOML = """\
[station]
name = "Twice"
system_rate = 1024

[[signals]]
name = "In"

[[calculated]]
name = "Twice"
script = "twice.calc"
"""


def twice_station(directory: Path) -> Path:
    (directory / "twice.calc").write_text(TWICE_CALC)
    path = directory / "twice.toml"
    path.write_text(TWICE_TOML)
    return path
