"""Shared by the recording tests: a synthetic station whose every value can be checked."""

from __future__ import annotations

import os
import struct
import time
from pathlib import Path

import numpy as np

# Names chosen to exercise the escaping: spaces, '/', '%', a leading '.', and 'time' itself.
SIGNALS = [
    ("Ch 1 Displacement", "mm", "Length"),
    ("Ch 1 Force", "kN", "Force"),
    ("Ch 1 Force/Disp", "kN/mm", "Stiffness"),
    ("100% Load", "%", "Unitless"),
    (".hidden", "V", "Voltage"),
    ("time", "s", "Time"),
    ("Ch 2 Displacement", "mm", "Length"),
    ("Ch 2 Force", "kN", "Force"),
]


def values(ticks: np.ndarray, rate: int, nsig: int) -> np.ndarray:
    """Rows (len(ticks), 1 + nsig) for the given tick numbers: time, then tick * (j+1) + j/4."""
    ticks = np.asarray(ticks, dtype=np.float64)
    out = np.empty((len(ticks), 1 + nsig))
    out[:, 0] = ticks / rate
    for j in range(1, nsig + 1):
        out[:, j] = ticks * j + (j - 1) / 4
    return out


def fill(block: np.ndarray, first_tick: int, rows: int, rate: int) -> None:
    """What the loop does tick by tick, done for a whole block at once."""
    block[:rows] = values(np.arange(first_tick, first_tick + rows), rate, block.shape[1] - 1)


def process_gone(pid: int) -> bool:
    """True once every thread of ``pid`` has exited, so its descriptors are closed.

    A zombie nobody reaped yet counts as gone; a thread-group leader shows ``Z`` while its
    other threads are still exiting, so each thread is checked.
    """
    try:
        tasks = list(Path(f"/proc/{pid}/task").iterdir())
    except (FileNotFoundError, ProcessLookupError):
        return True
    for task in tasks:
        try:
            state = (task / "stat").read_text().rsplit(")", 1)[1].split()[0]
        except (FileNotFoundError, ProcessLookupError):
            continue
        if state not in ("Z", "X"):
            return False
    return True


def wait_gone(pid: int, timeout: float = 10.0) -> None:
    deadline = time.monotonic() + timeout
    while not process_gone(pid):
        if time.monotonic() > deadline:
            raise TimeoutError(f"process {pid} still running after {timeout} s")
        time.sleep(0.02)


def png_size(path: Path) -> tuple[int, int]:
    """(width, height) from the IHDR of a PNG; raises if the file is not a PNG."""
    data = Path(path).read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", f"{path} is not a PNG"
    assert data[12:16] == b"IHDR"
    assert data.rstrip(b"\0")[-8:-4] == b"IEND", f"{path} is truncated"
    width, height = struct.unpack(">II", data[16:24])
    return width, height


def kill(pid: int, sig: int) -> float:
    """Send ``sig`` and return when (monotonic clock, shared by all processes on Linux)."""
    os.kill(pid, sig)
    return time.monotonic()
