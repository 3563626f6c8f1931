"""kill -9 for real: the station, the writer, and both, while recording at real time.

What the recorder promises (vcontroller.record.recorder): if the station dies, every block it
handed over is in the file and the writer closes the file cleanly (plain h5py opens it), so at
most one block (0.25 s) is lost; if the writer dies, every block it acknowledged is readable
(SWMR), and ``repair_recording`` makes a plain-h5py copy.

Every bound here is counted in blocks the processes reported, never in wall time: how fast a
writer keeps up is measured by tools/bench_recorder.py, not asserted on a shared machine.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
from record_helpers import SIGNALS, fill, kill, values, wait_gone

from vcontroller.record import layout
from vcontroller.record.reader import STATE_WRITER_LOST, read_recording, repair_recording
from vcontroller.record.recorder import Recorder, RecorderError

HERE = Path(__file__).resolve().parent
RATE = 2048
BLOCK = 512  # 0.25 s
NSIG = len(SIGNALS)


class Producer:
    """The stand-in station process (record_producer.py) and what it has reported."""

    def __init__(self, path: Path, seconds: float = 30.0) -> None:
        self.proc = subprocess.Popen(
            [
                sys.executable,
                str(HERE / "record_producer.py"),
                str(path),
                str(RATE),
                str(BLOCK),
                str(seconds),
            ],
            stdout=subprocess.PIPE,
            text=True,
            cwd=HERE,
        )
        assert self.proc.stdout is not None
        self.writer = int(self._line("writer")[0])
        self.start = float(self._line("start")[0])
        self.handed = 0  # ticks handed over (write() returned True)
        self.acked = 0  # rows the writer had acknowledged, as last seen by the station

    def _line(self, key: str) -> list[str]:
        assert self.proc.stdout is not None
        line = self.proc.stdout.readline().split()
        assert line and line[0] == key, f"producer said {line!r}, expected {key!r}"
        return line[1:]

    def run_until(self, ticks: int) -> None:
        while self.handed < ticks:
            handed, ok, acked = (int(v) for v in self._line("handed"))
            assert ok == 1
            self.handed, self.acked = handed, acked

    def reap(self) -> None:
        """Wait for the killed producer and take in every report it printed before it died."""
        self.proc.wait(timeout=10)
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            key, *rest = line.split()
            if key == "handed" and len(rest) == 3:
                self.handed, self.acked = int(rest[0]), int(rest[2])
        self.proc.stdout.close()


def wait_acked(rec: Recorder, rows: int, timeout: float = 60.0) -> int:
    """Poll until the writer has acknowledged ``rows`` rows (or the timeout: a test failure)."""
    deadline = time.monotonic() + timeout
    while rec.poll() and time.monotonic() < deadline:
        time.sleep(0.01)
    assert rec.rows_written == rows, f"writer acknowledged {rec.rows_written} of {rows} rows"
    return rec.rows_written


def check_values(time_: np.ndarray, columns: dict[str, np.ndarray]) -> None:
    """Every row is the synthetic station's row for its tick, ticks 0..n-1 without a gap."""
    n = len(time_)
    expect = values(np.arange(n), RATE, NSIG)
    np.testing.assert_array_equal(time_, expect[:, 0])
    for j, (name, _, _) in enumerate(SIGNALS, start=1):
        np.testing.assert_array_equal(columns[name], expect[:, j], err_msg=name)


@pytest.mark.parametrize("into_block", [0.05, 0.2])
def test_kill9_station_loses_at_most_one_block(tmp_path: Path, into_block: float) -> None:
    path = tmp_path / "station killed.h5"
    prod = Producer(path)
    prod.run_until(2 * RATE)
    time.sleep(into_block * BLOCK / RATE)  # kill part-way into a block
    kill(prod.proc.pid, signal.SIGKILL)
    prod.reap()
    wait_gone(prod.writer)  # the writer saw end-of-file and finished the file

    with h5py.File(path, "r") as f:  # plain h5py: the file was closed cleanly
        assert f.attrs["state"] == layout.STATE_STATION_LOST
        n = f["time"].shape[0]
        assert f.attrs["rows"] == n
        columns = {}
        for name, _, _ in SIGNALS:
            ds = f[layout.escape(name)]
            assert ds.shape == (n,)
            columns[name] = ds[:]
        check_values(f["time"][:], columns)
    assert n >= prod.handed, "a block the station handed over is missing"
    # at most the one block in hand is lost: the kill may fall between a block's hand-over
    # and its report, never after a later one
    assert n % BLOCK == 0 and n <= prod.handed + BLOCK


def test_kill9_station_and_writer_together(tmp_path: Path) -> None:
    path = tmp_path / "both killed.h5"
    prod = Producer(path)
    prod.run_until(2 * RATE)
    time.sleep(0.1)
    kill(prod.writer, signal.SIGKILL)
    kill(prod.proc.pid, signal.SIGKILL)
    prod.reap()
    wait_gone(prod.writer)

    # HDF5 still marks the file open for SWMR writing, so plain opening is refused...
    with pytest.raises(OSError), h5py.File(path, "r"):
        pass
    # ...but its content is consistent, and read_recording opens it in SWMR-read mode.
    rec = read_recording(path)
    assert rec.state == layout.STATE_RECORDING
    n = len(rec)
    check_values(rec.time, rec.signals)
    assert n >= prod.acked, "a block the writer acknowledged is missing"
    assert n % BLOCK == 0 and n <= prod.handed + BLOCK  # nothing the station did not hand over

    fixed = repair_recording(path)
    assert fixed == tmp_path / "both killed.repaired.h5"
    with h5py.File(fixed, "r") as f:
        assert f.attrs["state"] == STATE_WRITER_LOST
        assert f["time"].shape == (n,)
    again = read_recording(fixed)
    check_values(again.time, again.signals)
    assert again.units == rec.units and again.attrs["station"] == "producer"


def test_kill9_writer_station_keeps_running(tmp_path: Path) -> None:
    path = tmp_path / "writer killed.h5"
    rec = Recorder(path, SIGNALS, RATE, attrs={"station": "inproc"}, block_rows=BLOCK)
    rec.start()
    block = rec.new_block()
    start = time.monotonic()
    ticks = 0
    for _ in range(5):  # 1.25 s at real time
        fill(block, ticks, BLOCK, RATE)
        ticks += BLOCK
        time.sleep(max(0.0, start + ticks / RATE - time.monotonic()))
        assert rec.write(block)
    acked = wait_acked(rec, ticks)
    assert acked == ticks  # every block handed over is acknowledged
    live = read_recording(path)  # readable while being written (SWMR)
    assert len(live) == acked
    check_values(live.time, live.signals)

    pid = rec.writer_pid
    kill(pid, signal.SIGKILL)
    wait_gone(pid)
    fill(block, ticks, BLOCK, RATE)
    assert rec.error is None
    assert not rec.write(block)  # noticed at the next block: dropped, not waited for
    assert rec.error is not None and "not recording" in rec.error
    assert not rec.write(block) and rec.dropped_rows == 2 * BLOCK
    with pytest.raises(RecorderError, match="killed by SIGKILL"):
        rec.close()

    after = read_recording(path)
    assert len(after) == acked
    check_values(after.time, after.signals)


def test_kill9_busy_writer_at_random_moments(tmp_path: Path) -> None:
    """A writer killed mid-HDF5-call (pushed as fast as it goes) still leaves a good file."""
    rng = np.random.default_rng(7)
    for trial in range(4):
        path = tmp_path / f"busy{trial}.h5"
        rec = Recorder(path, SIGNALS, RATE, block_rows=BLOCK, on_full="wait", ring_blocks=4)
        rec.start()
        block = rec.new_block()
        deadline = time.monotonic() + rng.uniform(0.2, 0.6)
        ticks = 0
        while time.monotonic() < deadline:
            fill(block, ticks, BLOCK, RATE)
            ticks += BLOCK
            assert rec.write(block)
        rec.poll()
        acked = rec.rows_written
        kill(rec.writer_pid, signal.SIGKILL)
        wait_gone(rec.writer_pid)
        with pytest.raises(RecorderError):
            rec.close()
        got = read_recording(path)
        assert len(got) >= acked
        check_values(got.time, got.signals)
