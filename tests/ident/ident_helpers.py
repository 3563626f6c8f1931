"""Running `vcontroller identify` in the tests: in-process through its own argparse, or in a
fresh process as the user types it (`python -m vcontroller identify`); and writing real station
recordings with the project's Recorder."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]

def identify_main(argv: list[str]) -> int:
    """``vcontroller identify ARGV`` in this process, through the package's command line
    (capsys sees its output)."""
    from vcontroller import cli

    return cli.main(["identify", *argv])


def identify_json(tmp_path: Path, data: list[Path], *extra: str,
                  inp: str = "Ch 1 Command", out: str = "Ch 1 Displacement") -> dict:
    dest = tmp_path / "ident.json"
    rc = identify_main([*map(str, data), "--input", inp, "--output", out, "--json", str(dest),
                        *extra])
    assert rc == 0
    return json.loads(dest.read_text())


def env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(ROOT)}


def identify_process(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    """The command in a fresh process, as a user runs it."""
    return vcontroller("identify", *args, cwd=cwd)


def vcontroller(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    """``vcontroller ARGS`` (the package's command line) in a fresh process."""
    return subprocess.run([sys.executable, "-m", "vcontroller", *args], capture_output=True,
                          text=True, cwd=cwd, env=env(), timeout=180, check=False)


def write_recording(path: Path, rate: int, time: np.ndarray,
                    columns: dict[str, tuple[str, np.ndarray]], decimation: int = 1) -> Path:
    """A real station recording (HDF5, the writer process) of the given columns."""
    from vcontroller.record.recorder import Recorder

    names = list(columns)
    rec = Recorder(path, [(n, columns[n][0], "") for n in names], rate, decimation=decimation,
                   attrs={"station": "synthetic"}, on_full="wait", overwrite=True)
    rec.start()
    try:
        data = np.column_stack([time, *(columns[n][1] for n in names)])
        for i in range(0, len(data), rec.block_rows):
            block = np.ascontiguousarray(data[i:i + rec.block_rows])
            rec.write(block, len(block))
    finally:
        rec.close()
    return path


def evaluate(doc: dict, f: np.ndarray) -> np.ndarray:
    """H from the JSON alone, by its documented convention:
    H(e^{jωΔt}) = e^{−jω·delay_s}·num(e^{−jωΔt})/den(e^{−jωΔt})."""
    w_dt = 2 * np.pi * np.asarray(f) / doc["rate_hz"]
    z1 = np.exp(-1j * w_dt)
    num = sum(c * z1**k for k, c in enumerate(doc["num"]))
    den = sum(c * z1**k for k, c in enumerate(doc["den"]))
    return np.exp(-2j * np.pi * np.asarray(f) * doc["delay_s"]) * num / den
