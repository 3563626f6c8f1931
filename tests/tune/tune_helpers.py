"""Tune tests' helpers: run `vcontroller tune` in a subprocess, as a user does."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
STATIONS = ROOT / "stations"
HERE = Path(__file__).resolve().parent
TIMEOUT = 300


def run_tune(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "vcontroller", "tune", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=TIMEOUT)
