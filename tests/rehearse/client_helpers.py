"""Helpers for the ``--client`` tests (vcontroller.hybrid.client): stations, small clients
written as ``python -c`` one-liners, and a look at whether a process group still lives.

A plain module rather than conftest.py, so ``from client_helpers import …`` is unambiguous.
Every run_client call in these tests has a ``timeout``: the watchdog under test ends the
client and the station by itself, and the timeout ends a test whose watchdog failed.
"""

from __future__ import annotations

import sys
from pathlib import Path

from vcontroller import Station

REPO = Path(__file__).resolve().parents[2]
IDEAL = REPO / "stations" / "ideal.toml"
SDOF = REPO / "examples" / "hybrid_sdof.py"
PY = sys.executable
RUN_TIMEOUT = 120.0  # wall seconds for one run_client call; normally a few seconds

# the storey of examples/hybrid_sdof.py, so the ideal station measures its force
SDOF_STIFFNESS = "specimen.stiffness=[[1.19]]"


def tight_limit(action: str = "program hold") -> str:
    """A ±5 mm limit on the storey's displacement (its El Centro response peaks at 22.7 mm)."""
    return ('limits=[{signal = "DOF 1 Displacement", upper = 5.0, lower = -5.0, '
            f'action = "{action}"}}]')


# connect to the port the environment names, then do what follows
CONNECT = ("import os, socket, sys, time; "
           "s = socket.create_connection(('127.0.0.1', int(os.environ['VCONTROLLER_PORT']))); ")


def ideal(*sets: str) -> Station:
    """stations/ideal.toml with the SDOF storey's stiffness, station log kept quiet."""
    return Station.from_file(IDEAL, [SDOF_STIFFNESS, *sets], log=lambda line: None)


def python_c(code: str) -> list[str]:
    """argv of ``python -c CODE`` (a list: the interpreter's path may hold spaces)."""
    return [PY, "-c", code]


def group_members(pgid: int) -> list[int]:
    """Live (not zombie) processes whose process group is ``pgid``, from /proc."""
    members = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2:].split()  # after "pid (comm) "
        state, pgrp = fields[0], int(fields[2])
        if pgrp == pgid and state != "Z":
            members.append(int(entry.name))
    return members


def pid_alive(pid: int) -> bool:
    """Whether ``pid`` is a live process (a zombie counts as gone)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat[stat.rindex(")") + 2:].split()[0] != "Z"


__all__ = ["CONNECT", "IDEAL", "PY", "REPO", "RUN_TIMEOUT", "SDOF", "SDOF_STIFFNESS",
           "group_members", "ideal", "pid_alive", "python_c", "tight_limit"]
