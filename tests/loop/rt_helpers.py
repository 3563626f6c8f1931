"""Real-time scheduling tests' helpers: the command line in a real process, its scheduling
read back from the kernel while it runs, and privileges dropped for the refused path.

This sandbox runs as root, so SCHED_FIFO and mlockall succeed; ``DROP`` runs a command as
root without CAP_SYS_NICE and CAP_IPC_LOCK (RLIMIT_RTPRIO and RLIMIT_MEMLOCK then apply, 0
and a few MB here), ``NOBODY`` as an ordinary user: the refusals a user's machine gives.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
UNIAXIAL = ROOT / "stations" / "uniaxial.toml"
IDEAL = ROOT / "stations" / "ideal.toml"
SDOF = ROOT / "examples" / "models" / "sdof-delay.toml"
VC = [sys.executable, "-m", "vcontroller"]
DROP = ["setpriv", "--bounding-set=-sys_nice,-ipc_lock", "--inh-caps=-sys_nice,-ipc_lock"]
NOBODY = ["setpriv", "--reuid=nobody", "--regid=nogroup", "--clear-groups"]
TIMEOUT = 120.0

needs_root = pytest.mark.skipif(os.geteuid() != 0 or shutil.which("setpriv") is None,
                                reason="the success path needs root, the refused path "
                                "util-linux setpriv")


def loop_cpu() -> int:
    """A CPU this process may use: the last one (CPU 0 takes most interrupts)."""
    return max(os.sched_getaffinity(0))


def vc(*args: str, prefix: list[str] | None = None, cwd: Path | None = None,
       timeout: float = TIMEOUT) -> subprocess.CompletedProcess:
    """``vcontroller ARGS`` to the end (optionally under ``prefix``: setpriv, chrt)."""
    return subprocess.run([*(prefix or []), *VC, *args], capture_output=True, text=True,
                          timeout=timeout, cwd=cwd or ROOT)


def lines_with(text: str, start: str) -> list[str]:
    return [line for line in text.splitlines() if line.startswith(start)]


class Watched:
    """A ``vcontroller`` process and its scheduling as the kernel sees it while it runs."""

    def __init__(self, *args: str) -> None:
        self.proc = subprocess.Popen([*VC, *args], cwd=ROOT, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True)
        self.seen: list[dict] = []

    def _look(self) -> dict | None:
        pid = self.proc.pid
        try:
            policy = os.sched_getscheduler(pid) & ~os.SCHED_RESET_ON_FORK
            prio = os.sched_getparam(pid).sched_priority
            cpus = sorted(os.sched_getaffinity(pid))
            status = Path(f"/proc/{pid}/status").read_text()
            kids = Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
        except (OSError, ProcessLookupError):
            return None
        locked = next((int(line.split()[1]) for line in status.splitlines()
                       if line.startswith("VmLck:")), None)
        if locked is None:  # it has just ended (a zombie keeps no memory)
            return None
        children = []
        for kid in kids:
            with contextlib.suppress(OSError):
                children.append((os.sched_getscheduler(int(kid)) & ~os.SCHED_RESET_ON_FORK,
                                 sorted(os.sched_getaffinity(int(kid)))))
        return {"policy": policy, "priority": prio, "cpus": cpus, "locked_kb": locked,
                "children": children}

    def watch(self, until: float = TIMEOUT) -> tuple[int, str, str]:
        """Sample every 20 ms until the process ends; its status, stdout and stderr."""
        end = time.monotonic() + until
        while self.proc.poll() is None and time.monotonic() < end:
            seen = self._look()
            if seen is not None:
                self.seen.append(seen)
            time.sleep(0.02)
        if self.proc.poll() is None:
            self.proc.kill()
        out, err = self.proc.communicate(timeout=30)
        return self.proc.returncode, out, err

    def fifo_samples(self) -> list[dict]:
        return [s for s in self.seen if s["policy"] == os.SCHED_FIFO]
