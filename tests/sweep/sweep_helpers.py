"""Running `vcontroller sweep` as a user does: a process of its own (its workers in its
session, so a test that ends it ends them too), from the repository root, with a timeout."""

from __future__ import annotations

import contextlib
import csv
import os
import signal
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
STATION = "stations/ideal.toml"
MODEL = "examples/models/storey-delay.toml"
TIMEOUT = 240.0


def sweep_command(*args: str) -> list[str]:
    return [sys.executable, "-m", "vcontroller", "sweep", STATION, "--model", MODEL, *args]


def run_sweep(*args: str, timeout: float = TIMEOUT) -> subprocess.CompletedProcess:
    """The sweep to its end (killed with its workers when it outlives ``timeout``)."""
    proc = subprocess.Popen(sweep_command(*args), cwd=REPO, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        kill_group(proc)
        out, err = proc.communicate()
        raise AssertionError(f"the sweep outlived {timeout} s:\n{err[-3000:]}") from None
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


def kill_group(proc: subprocess.Popen, sig: int = signal.SIGKILL) -> None:
    """The sweep and every worker it started (its own session), then reap it."""
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, sig)
    with contextlib.suppress(subprocess.TimeoutExpired):
        proc.wait(timeout=30)


def rows(out: Path) -> list[dict[str, str]]:
    with open(out / "results.csv", newline="") as f:
        return list(csv.DictReader(f))


def without_timing(text: str) -> list[list[str]]:
    """results.csv without its wall_s and cpu_s columns: what two runs share exactly."""
    table = list(csv.reader(text.splitlines()))
    drop = {table[0].index("wall_s"), table[0].index("cpu_s")}
    return [[c for i, c in enumerate(r) if i not in drop] for r in table]


def section(doc: Path, heading: str) -> tuple[str, str]:
    """A page split at a ``## heading``: the text before it and the section itself."""
    text = doc.read_text()
    at = text.index(f"\n## {heading}\n")
    end = text.find("\n## ", at + 1)
    return text[:at] + (text[end:] if end >= 0 else ""), text[at:end if end >= 0 else None]


def blocks_in(text: str, lang: str) -> list[str]:
    """The bodies of a text's fenced blocks of one language, in order."""
    import re

    found = re.findall(r"^```(\w+)\n(.*?)^```$", text, flags=re.S | re.M)
    return [body for kind, body in found if kind == lang]


def start(argv: list[str] | str, cwd: Path, log: Path) -> subprocess.Popen:
    """A long-running process (a list, or a bash line with the venv first on PATH) in a
    session of its own, its output to ``log``; end it with ``kill_group``."""
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}"
           f"{os.environ.get('PATH', '')}"}
    if isinstance(argv, str):
        argv = ["bash", "-c", f"exec {argv}"]
    with open(log, "ab") as out:
        return subprocess.Popen(argv, cwd=cwd, env=env, stdout=out, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, start_new_session=True)


def free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]
