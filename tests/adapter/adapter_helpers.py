"""Processes of an FE-adapter co-simulation (docs/methods/fe-adapter.md): the openseespy
slave with its adapter element, the station, the openseespy master; each registered with
the watchdog, each run with a timeout."""

from __future__ import annotations

import json
import socket
import subprocess
from pathlib import Path

from hybrid_helpers import IDEAL, PY, REPO, WATCHDOG, Station, kill

EXAMPLES = REPO / "examples" / "adapter"
SLAVE = EXAMPLES / "slave.py"
MASTER = EXAMPLES / "master.py"
RUN_TIMEOUT = 60.0  # s for one openseespy run (a loaded machine); each takes about 1 s


def free_port() -> int:
    """A port nobody listens on now (the slave binds it a moment later)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_slave(port: int, *args: str) -> subprocess.Popen:
    proc = subprocess.Popen([PY, str(SLAVE), "--port", str(port), *args], cwd=REPO,
                            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    WATCHDOG.register(proc)
    return proc


def adapter_sets(port: int, *extra: str) -> list[str]:
    return ['specimen.type="adapter"', f'specimen.address="127.0.0.1:{port}"', *extra]


def start_station(port: int, *args: str, sets: tuple[str, ...] = (),
                  clock: str = "fast") -> Station:
    return Station(IDEAL, *args, sets=adapter_sets(port, *sets), clock=clock)


def start_master(port: int, out: Path, *args: str) -> subprocess.Popen:
    proc = subprocess.Popen([PY, str(MASTER), "--port", str(port), "--out", str(out), *args],
                            cwd=REPO, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    WATCHDOG.register(proc)
    return proc


def run_reference(out: Path, *args: str) -> list[dict]:
    subprocess.run([PY, str(MASTER), "--out", str(out), *args], cwd=REPO, check=True,
                   timeout=RUN_TIMEOUT, stdin=subprocess.DEVNULL, capture_output=True)
    return read_lines(out)


def read_lines(path: Path) -> list[dict]:
    """The master's steps (a line cut short by a kill is left out)."""
    rows = []
    for line in path.read_text().splitlines() if path.exists() else []:
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            break
    return rows


def finish(proc: subprocess.Popen, timeout: float = RUN_TIMEOUT) -> tuple[int | None, str]:
    """Wait for a process (kill it past ``timeout``); its exit code and output."""
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        kill(proc)
        out, _ = proc.communicate()
    return proc.returncode, out or ""
