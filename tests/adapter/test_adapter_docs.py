"""docs/methods/fe-adapter.md, run: each shell block as a user would run it (the slave and
the station in the background, then the master and the one-model reference), with the page's
ports swapped for free ones; the log line the page shows; and `vcontroller keys`."""

from __future__ import annotations

import re
import shlex
import subprocess

from adapter_helpers import RUN_TIMEOUT, finish, free_port, read_lines
from hybrid_helpers import IDEAL, PY, REPO, WATCHDOG, Station

from vcontroller.record.reader import read_recording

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
    # the station runs in the repository: its recording goes to the block's directory
    words = [str(cwd / w) if k and words[k - 1] == "--record" else w
             for k, w in enumerate(words)]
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
            at = next(i for i, w in enumerate(argv) if w.endswith(".toml"))
            station = Station(argv[at], *argv[at + 1:], port=None)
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
    """The ideal station's two runs (elastic and Steel01 slave) and the uniaxial station's;
    each start-up line the page shows is the one its run logs."""
    runs = blocks("sh")
    assert len(runs) == 3
    lines = [b.strip() for b in blocks("") if b.startswith("specimen adapter")]
    assert len(lines) == 2 and "DAQ tick" in lines[1]
    shown = {0: lines[0], 2: lines[1]}  # the ideal station's, the uniaxial station's
    for i, block in enumerate(runs):
        where = tmp_path / str(i)
        where.mkdir()
        station, _ = run_block(block, where)
        for name in re.findall(r"--out (\S+)", block):
            assert len(read_lines(where / name)) == 300
        if i in shown:  # the page's start-up line, with the port this run used
            port = re.search(r"specimen adapter 127\.0\.0\.1:(\d+)", station.log()).group(1)
            assert shown[i].replace("44000", port) in station.log()
    recorded = read_recording(tmp_path / "2" / "run.h5", ["Load Cell Force",
                                                          "Actuator: Specimen Force"])
    assert len(recorded) > 300 * 51


def test_keys_lists_the_adapter_keys():
    done = subprocess.run([PY, "-m", "vcontroller", "keys", str(IDEAL), "--set",
                           'specimen.type="adapter"', "--set",
                           'specimen.address="127.0.0.1:44000"'], cwd=REPO, timeout=60,
                          capture_output=True, text=True, stdin=subprocess.DEVNULL)
    assert done.returncode == 0, done.stderr
    for key in ('specimen.type="adapter"', 'specimen.address="127.0.0.1:44000"',
                "specimen.timeout=5.0", "specimen.connect_timeout=10.0"):
        assert key in done.stdout
