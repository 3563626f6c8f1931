"""docs/methods/fe-adapter.md, run: each shell block as a user would run it (the slave and
the station in the background, then the master and the one-model reference), with the page's
ports swapped for free ones; the log line the page shows; and `vcontroller keys`."""

from __future__ import annotations

import re
import shlex
import subprocess

from adapter_helpers import RUN_TIMEOUT, finish, free_port, read_lines
from hybrid_helpers import IDEAL, PY, REPO, WATCHDOG, Station

DOC = REPO / "docs" / "methods" / "fe-adapter.md"


def blocks(lang: str) -> list[str]:
    found = re.findall(r"^```(\w*)\n(.*?)^```$", DOC.read_text(), flags=re.S | re.M)
    return [body for kind, body in found if kind == lang]


def _argv(line: str, cwd) -> list[str]:
    words = shlex.split(line)
    if words[0] == "python":
        words[0] = PY
    elif words[0] == "vcontroller":
        words[:1] = [PY, "-m", "vcontroller"]
    return [str(REPO / w) if w.startswith(("examples/", "stations/")) else w for w in words]


def run_block(block: str, tmp_path) -> tuple[Station, subprocess.Popen]:
    """The block's lines in order; returns the station (ended) and the slave (ended)."""
    slave_port, station_port = free_port(), free_port()
    text = block.replace("44000", str(slave_port)).replace("8090", str(station_port))
    slave = station = None
    for line in text.strip().splitlines():
        background = line.endswith("&")
        line = line.rstrip("& ")
        argv = _argv(line, tmp_path)
        if background and "slave.py" in line:
            slave = subprocess.Popen(argv, cwd=tmp_path, stdin=subprocess.DEVNULL,
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     text=True)
            WATCHDOG.register(slave)
        elif background:
            station_args = argv[argv.index(str(IDEAL)) + 1:]
            station = Station(IDEAL, *station_args, port=None)
        else:
            done = subprocess.run(argv, cwd=tmp_path, timeout=RUN_TIMEOUT,
                                  stdin=subprocess.DEVNULL, capture_output=True, text=True)
            assert done.returncode == 0, done.stdout + done.stderr
    assert station is not None and slave is not None
    assert station.proc.wait(timeout=30) == 0, station.describe()
    station.stop()
    code, out = finish(slave)
    assert code == 255, out
    return station, slave


def test_the_pages_runs(tmp_path):
    runs = blocks("sh")
    assert len(runs) == 2
    shown = blocks("")[0].strip()
    for i, block in enumerate(runs):
        where = tmp_path / str(i)
        where.mkdir()
        station, _ = run_block(block, where)
        for name in ("master.jsonl", "reference.jsonl"):
            assert len(read_lines(where / name)) == 300
        if i == 0:  # the page's start-up line, with the port this run used
            port = re.search(r"specimen adapter 127\.0\.0\.1:(\d+)", station.log()).group(1)
            assert shown.replace("44000", port) in station.log()


def test_keys_lists_the_adapter_keys():
    done = subprocess.run([PY, "-m", "vcontroller", "keys", str(IDEAL), "--set",
                           'specimen.type="adapter"', "--set",
                           'specimen.address="127.0.0.1:44000"'], cwd=REPO, timeout=60,
                          capture_output=True, text=True, stdin=subprocess.DEVNULL)
    assert done.returncode == 0, done.stderr
    for key in ('specimen.type="adapter"', 'specimen.address="127.0.0.1:44000"',
                "specimen.timeout=5.0", "specimen.connect_timeout=10.0"):
        assert key in done.stdout
