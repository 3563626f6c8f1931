"""Processes of an FE-adapter co-simulation (docs/methods/fe-adapter.md): the openseespy
slave with its adapter element, the station, the openseespy master; each registered with
the watchdog, each run with a timeout; and a scripted adapter element (a socket in a thread
of the test process) for the tests that need a slave's bytes under their control."""

from __future__ import annotations

import contextlib
import json
import socket
import struct
import subprocess
import threading
from pathlib import Path

from hybrid_helpers import IDEAL, PY, REPO, WATCHDOG, Station, kill, recv_exact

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
                  clock: str = "fast", station: Path = IDEAL) -> Station:
    return Station(station, *args, sets=adapter_sets(port, *sets), clock=clock)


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


NBYTES = 8 * 256


class ScriptedAdapter:
    """Accepts the station, checks its sizes ID, then per exchange reads ``[3, d]`` and
    ``[10]`` and answers ``reply(i, d)`` (bytes), or nothing when that returns None."""

    def __init__(self, reply) -> None:
        self.listener = socket.create_server(("127.0.0.1", 0))
        self.port = self.listener.getsockname()[1]
        self.reply = reply
        self.ids: tuple[int, ...] = ()
        self.trials: list[float] = []
        self.conn: socket.socket | None = None
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self) -> None:
        self.listener.settimeout(30)
        with contextlib.suppress(OSError):
            self.conn, _ = self.listener.accept()
            self.conn.settimeout(30)
            self.ids = struct.unpack("<11i", recv_exact(self.conn, 44))
            i = 0
            while True:
                trial = struct.unpack("<2d", recv_exact(self.conn, NBYTES)[:16])
                daq = struct.unpack("<d", recv_exact(self.conn, NBYTES)[:8])
                assert trial[0] == 3.0 and daq[0] == 10.0
                self.trials.append(trial[1])
                out = self.reply(i, trial[1])
                if out is not None:
                    self.conn.sendall(out)
                i += 1

    def close(self) -> None:
        for s in (self.conn, self.listener):
            if s is not None:
                with contextlib.suppress(OSError):
                    s.close()


def good(d: float) -> bytes:
    return struct.pack("<2d", d, 2.0 * d) + bytes(NBYTES - 16)
