"""Recorder -> writer -> file -> reader: names, units, attributes, decimation, flow control."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
from record_helpers import SIGNALS, fill, values, wait_gone

from vcontroller.record import layout
from vcontroller.record.reader import UnknownSignalError, read_recording
from vcontroller.record.recorder import Recorder, RecorderError, block_rows_for

STATION_FILE = "station demo\n  rate 2048 Hz\n  Ch 1: ±25 mm, ±100 kN\n"


def record(path: Path, blocks: list[int], rate: int = 2048, **kw) -> Recorder:
    """Record ``blocks`` (row counts) of the synthetic signals, unpaced, waiting on a full ring."""
    kw.setdefault("block_rows", max(blocks))
    kw.setdefault("on_full", "wait")
    rec = Recorder(path, SIGNALS, rate, **kw)
    rec.start()
    block = rec.new_block()
    tick = 0
    for rows in blocks:
        fill(block, tick, rows, rate)
        assert rec.write(block, rows)
        tick += rows
    rec.close()
    return rec


@pytest.mark.parametrize(
    ("name", "stored"),
    [
        ("Ch 1 Displacement", "Ch 1 Displacement"),
        ("Ch 1 Force/Disp", "Ch 1 Force%2FDisp"),
        ("100% Load", "100%25 Load"),
        ("time", "%74ime"),
        ("%74ime", "%2574ime"),
        (".", "%2E"),
        (".hidden", "%2Ehidden"),
        ("a\x00b\nc", "a%00b%0Ac"),
        ("Kraft µ/s ±", "Kraft µ%2Fs ±"),
    ],
)
def test_escape_is_documented_and_reversible(name: str, stored: str) -> None:
    assert layout.escape(name) == stored
    assert layout.unescape(stored) == name
    assert "/" not in stored and stored not in ("", ".", layout.TIME)


def test_round_trip_names_units_attrs(tmp_path: Path) -> None:
    path = tmp_path / "run 1.h5"
    attrs = {
        "station": "Demo Station",
        "system_units": "mm, kN, s",
        "station_file": STATION_FILE,
        "operator": "rehearsal",
        "gains": [1.5, 2.0],
        "channels": ["Ch 1", "Ch 2"],
        "nested": {"a": 1},
    }
    rec = record(path, [512, 512, 200], attrs=attrs, block_rows=512)
    assert (rec.blocks_written, rec.rows_written, rec.dropped_rows) == (3, 1224, 0)
    expect = values(np.arange(1224), 2048, len(SIGNALS))

    # Plain h5py sees the documented layout.
    with h5py.File(path, "r") as f:
        assert sorted(f) == sorted([*(layout.escape(n) for n, _, _ in SIGNALS), "time"])
        assert f["Ch 1 Force%2FDisp"].attrs["name"] == "Ch 1 Force/Disp"
        assert f["Ch 1 Force%2FDisp"].attrs["unit"] == "kN/mm"
        assert f["Ch 1 Force%2FDisp"].attrs["dimension"] == "Stiffness"
        assert f["time"].attrs["unit"] == "s"
        np.testing.assert_array_equal(f["time"][:], expect[:, 0])
        np.testing.assert_array_equal(f["Ch 1 Displacement"][:], expect[:, 1])
        assert f.attrs["station_file"] == STATION_FILE
        assert f.attrs["system_rate"] == 2048
        assert f.attrs["state"] == layout.STATE_CLOSED

    r = read_recording(path)
    assert list(r.signals) == [n for n, _, _ in SIGNALS]
    assert r.units == {n: u for n, u, _ in SIGNALS}
    assert r.dimensions == {n: d for n, _, d in SIGNALS}
    np.testing.assert_array_equal(r.time, expect[:, 0])
    for j, (name, _, _) in enumerate(SIGNALS, start=1):
        np.testing.assert_array_equal(r[name], expect[:, j])
    assert r.station == "Demo Station"
    assert r.attrs["system_units"] == "mm, kN, s"
    assert r.attrs["station_file"] == STATION_FILE
    assert r.attrs["operator"] == "rehearsal"
    assert r.attrs["gains"] == [1.5, 2.0]
    assert r.attrs["channels"] == ["Ch 1", "Ch 2"]
    assert r.attrs["nested"] == '{"a": 1}'
    assert (r.system_rate, r.decimation, r.sample_rate) == (2048, 1, 2048.0)
    assert r.attrs["rows"] == 1224 and r.attrs["dropped_rows"] == 0
    with pytest.raises(UnknownSignalError, match="available signals: 'Ch 1 Displacement'"):
        r["Ch 9 Force"]


@pytest.mark.parametrize("k", [2, 3, 7])
def test_decimation_keeps_every_kth_tick_across_blocks(tmp_path: Path, k: int) -> None:
    path = tmp_path / f"dec{k}.h5"
    blocks = [100, 77, 100, 5, 1, 100, 63]  # odd sizes: the phase must carry over blocks
    rec = record(path, blocks, rate=1000, decimation=k, block_rows=100)
    kept = np.arange(0, sum(blocks), k)
    assert rec.rows_written == len(kept)
    r = read_recording(path)
    np.testing.assert_array_equal(r.time, kept / 1000)
    np.testing.assert_array_equal(r["Ch 2 Force"], values(kept, 1000, len(SIGNALS))[:, 8])
    assert (r.decimation, r.sample_rate, r.system_rate) == (k, 1000 / k, 1000)


def test_read_selected_signals_and_unknown_names(tmp_path: Path) -> None:
    path = tmp_path / "sel.h5"
    record(path, [256])
    r = read_recording(path, ["Ch 1 Force/Disp"])
    assert list(r.signals) == ["Ch 1 Force/Disp"]
    assert r.available == tuple(n for n, _, _ in SIGNALS)
    with pytest.raises(UnknownSignalError) as err:
        read_recording(path, ["Ch 1 Force", "Ch 3 Force"])
    assert "'Ch 3 Force'" in str(err.value) and "'Ch 2 Displacement'" in str(err.value)


def test_full_ring_drops_and_counts_rows_without_blocking(tmp_path: Path) -> None:
    path = tmp_path / "drop.h5"
    rec = Recorder(path, SIGNALS[:2], 1024, block_rows=64, ring_blocks=2)
    rec.start()
    block = rec.new_block()
    os.kill(rec.writer_pid, signal.SIGSTOP)  # a disk that stalls
    try:
        results = []
        for k in range(4):
            fill(block, 64 * k, 64, 1024)
            t0 = time.perf_counter()
            results.append(rec.write(block))
            assert time.perf_counter() - t0 < 0.05  # never waits for the stalled writer
    finally:
        os.kill(rec.writer_pid, signal.SIGCONT)
    assert results == [True, True, False, False]
    assert rec.dropped_rows == 128
    deadline = time.monotonic() + 5
    while rec.poll():  # the writer catches up once the disk is back
        assert time.monotonic() < deadline
        time.sleep(0.01)
    assert rec.rows_written == 128 and rec.error is None
    for k in (4, 5):
        fill(block, 64 * k, 64, 1024)
        assert rec.write(block)
    rec.close()
    r = read_recording(path)
    ticks = np.r_[0:128, 256:384]
    np.testing.assert_array_equal(r.time, ticks / 1024)
    np.testing.assert_array_equal(r["Ch 1 Force"], values(ticks, 1024, 2)[:, 2])
    assert r.attrs["dropped_rows"] == 128


def test_wait_policy_waits_for_a_stalled_writer(tmp_path: Path) -> None:
    path = tmp_path / "wait.h5"
    rec = Recorder(path, SIGNALS[:1], 1024, block_rows=32, ring_blocks=2, on_full="wait")
    rec.start()
    block = rec.new_block()
    os.kill(rec.writer_pid, signal.SIGSTOP)
    threading.Timer(0.3, os.kill, (rec.writer_pid, signal.SIGCONT)).start()
    t0 = time.perf_counter()
    for k in range(5):
        fill(block, 32 * k, 32, 1024)
        assert rec.write(block)
    assert time.perf_counter() - t0 > 0.25
    rec.close()
    np.testing.assert_array_equal(read_recording(path).time, np.arange(160) / 1024)


def test_sigterm_to_writer_finishes_the_file(tmp_path: Path) -> None:
    path = tmp_path / "term.h5"
    rec = Recorder(path, SIGNALS[:3], 2048, block_rows=128)
    rec.start()
    block = rec.new_block()
    for k in range(3):
        fill(block, 128 * k, 128, 2048)
        assert rec.write(block)
    pid = rec.writer_pid
    os.kill(pid, signal.SIGTERM)
    wait_gone(pid)
    fill(block, 384, 128, 2048)
    assert not rec.write(block)
    assert rec.error is not None and "not recording" in rec.error
    with pytest.raises(RecorderError):
        rec.close()
    with h5py.File(path, "r") as f:  # finished cleanly: plain h5py opens it
        assert f.attrs["state"] == layout.STATE_TERMINATED
        np.testing.assert_array_equal(f["time"][:], np.arange(384) / 2048)


def test_refuses_to_overwrite_and_reports_writer_failures(tmp_path: Path) -> None:
    path = tmp_path / "x.h5"
    path.write_bytes(b"precious")
    with pytest.raises(FileExistsError):
        Recorder(path, SIGNALS, 1024).start()
    assert path.read_bytes() == b"precious"
    with pytest.raises(FileNotFoundError):
        Recorder(tmp_path / "no" / "such.h5", SIGNALS, 1024).start()
    target = tmp_path / "a directory.h5"
    target.mkdir()
    rec = Recorder(target, SIGNALS, 1024, overwrite=True)
    with pytest.raises(RecorderError, match="cannot record to"):
        rec.start()
    with pytest.raises(RecorderError):
        rec.write(np.zeros((1, 1 + len(SIGNALS))))


def test_argument_checks() -> None:
    with pytest.raises(ValueError, match="twice"):
        Recorder("x.h5", [SIGNALS[0], SIGNALS[0]], 1024)
    with pytest.raises(ValueError, match="system_rate"):
        Recorder("x.h5", SIGNALS, 1024.5)
    with pytest.raises(ValueError, match="decimation"):
        Recorder("x.h5", SIGNALS, 1024, decimation=0)
    with pytest.raises(ValueError, match="JSON"):
        Recorder("x.h5", SIGNALS, 1024, attrs={"bad": object()})
    assert block_rows_for(4096) == 1024
    assert block_rows_for(2048) == 512
    assert block_rows_for(1000) == 250
    assert block_rows_for(3) == 1


def test_block_shape_is_checked(tmp_path: Path) -> None:
    with Recorder(tmp_path / "shape.h5", SIGNALS[:2], 1024, block_rows=16) as rec:
        with pytest.raises(ValueError, match="columns"):
            rec.write(np.zeros((16, 2)))
        with pytest.raises(ValueError, match="rows"):
            rec.write(np.zeros((17, 3)))
        assert rec.write(np.zeros((16, 3)), rows=0)
    assert len(read_recording(tmp_path / "shape.h5")) == 0


def test_loop_process_never_imports_h5py(tmp_path: Path) -> None:
    code = (
        "import sys, numpy as np\n"
        "from vcontroller.record import Recorder\n"
        f"r = Recorder({str(tmp_path / 'l.h5')!r}, [('a', 'mm', 'Length')], 1024, block_rows=8)\n"
        "r.start(); b = r.new_block(); b[:, 0] = np.arange(8) / 1024; r.write(b); r.close()\n"
        "assert r.rows_written == 8, r.rows_written\n"
        "assert 'h5py' not in sys.modules and 'matplotlib' not in sys.modules\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)
    assert len(read_recording(tmp_path / "l.h5")) == 8
