"""Hand the loop's recorded blocks to a separate HDF5 writer process (``--record FILE.h5``).

The station loop is a single-threaded real-time process: it must never wait on a disk and never
imports h5py.  So recording is split in two:

* ``Recorder`` (this module, numpy only) lives in the loop process.  ``write()`` copies one
  block of rows into a slot of a shared-memory ring and posts a 24-byte notice on a pipe.
* The writer (``python -m vcontroller.record.writer``) owns h5py and the file.  It copies the
  slot out, appends to the datasets, flushes, and acknowledges the block on a second pipe, which
  frees the slot.

**Transport.**  The ring is an anonymous ``memfd`` handed to the writer with ``pass_fds``: no
name in ``/dev/shm`` to leak when a process is killed, no resource tracker, and the memory goes
away with the last process that maps it.  Measured on the development VM at 4096 Hz x 30
signals (0.25 s blocks of 248 KiB), back-to-back: ring copy + notice ~60 us per block (p99
~100 us), ``os.pipe`` enlarged to its 1 MiB maximum with ``F_SETPIPE_SZ`` ~80 us (p99 ~270 us).
The pipe also holds only four such blocks (one at 100 signals) and blocks the caller when full;
the ring's depth is ours (``ring_blocks``, default 16 = 4 s) and a full ring never blocks unless
asked to.  Paced tick by tick like the loop (``tools/bench_recorder.py``) ``write()`` costs
~170 us per block (p99 ~230 us, 0.17 us per tick), mostly cache misses after the loop's sleeps.

**Why a subprocess and not multiprocessing.**  ``subprocess`` with ``pass_fds`` and
``start_new_session=True`` gives the writer exactly three descriptors and nothing else of the
loop process: it does not re-import the station's ``__main__`` (as 'spawn' does), needs no
resource tracker, is not joined or killed by multiprocessing's exit hooks, and sits in its own
session so Ctrl-C or a kill of the station's process group does not take it down with the
station.  The writer's only lifeline is the notice pipe: when every write end is closed it
finishes the file and exits.

**What is guaranteed** (all measured by ``tests/record``):

* Station process killed (even ``kill -9``) or crashing: every block whose ``write()`` returned
  ``True`` ends up in the file; the writer sees end-of-file on the pipe, writes the rest, marks
  the file ``state = "station lost"`` and closes it, so plain ``h5py.File(path)`` opens it.  Lost
  is only what the loop had not handed over yet: at most one block (<= 0.25 s).
* Writer process killed (even ``kill -9``): the writer runs HDF5 in SWMR mode (``libver``
  v110) and flushes after every block, so the file on disk is a consistent HDF5 file at every
  instant (HDF5 orders its metadata writes for SWMR readers).  Measured with random ``kill -9``
  of a writer appending as fast as it can: per-block ``flush()`` in the default format left 2
  of 80 files unreadable ("addr overflow"); ``libver="latest"`` without SWMR, flushed or
  closed and reopened per block, left 49 of 50 marked open and unreadable; close/reopen per
  block in the default format survived 25 of 25 short runs but has the same unordered metadata
  writes as ``flush()``; SWMR left 140 of 140 readable with every flushed block intact.
  Every block the writer acknowledged is readable by ``read_recording`` (which opens such a
  file in SWMR-read mode) and by ``h5py.File(path, "r", swmr=True)``.  Plain
  ``h5py.File(path)`` refuses it ("file is already open for write") until
  ``repair_recording`` copies it, or ``h5clear -s`` clears the flag.  Such a file keeps
  ``state = "recording"``.  Blocks handed over but not yet flushed are lost; at real time the
  writer flushes a block milliseconds after getting it.  The loop notices at its next block
  (``write()`` returns ``False``, ``error`` says why) and keeps running, unrecorded.
* Not guaranteed: surviving an OS crash or power loss (the writer does not ``fsync``), network
  file systems (SWMR needs POSIX write ordering), and a ``fork()`` of the loop process without
  ``exec``: the child inherits the notice pipe, so the writer waits for that child to end too.
"""

from __future__ import annotations

import json
import math
import mmap
import os
import select
import signal
import struct
import subprocess
import sys
import time
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, Literal

import numpy as np

from vcontroller.log import Log, log_stderr

# Loop -> writer, one per block: sequence number, rows, dropped rows so far.
NOTICE = struct.Struct("<QQQ")
# Writer -> loop: blocks and rows written and flushed so far (cumulative).
ACK = struct.Struct("<QQ")
CLOSE_SEQ = 2**64 - 1  # notice: the station is closing the recording
READY = 2**64 - 2  # first ack: the file exists, recording may start
FAILED = 2**64 - 3  # first ack: the writer could not start; UTF-8 reason follows until EOF
CONFIG_LEN = struct.Struct("<I")  # length prefix of the JSON config, the first notice
MAX_RING_BLOCKS = 2048  # keeps every outstanding notice inside one 64 KiB pipe buffer


class RecorderError(RuntimeError):
    """The recording could not start or its writer failed."""


def block_rows_for(system_rate: int, seconds: float = 0.25) -> int:
    """Rows in a block of at most ``seconds`` at ``system_rate`` (what the loop hands over)."""
    return max(1, math.floor(system_rate * seconds + 1e-9))


def _signal_triplet(signal: Any) -> tuple[str, str, str]:
    """Accept (name, unit, dimension) tuples or station ``SignalInfo``-like objects."""
    if hasattr(signal, "name") and hasattr(signal, "unit"):
        return str(signal.name), str(signal.unit), str(getattr(signal, "dimension", ""))
    name, unit, dimension = signal
    return str(name), str(unit), str(dimension)


def _package_root() -> str:
    """The directory holding the ``vcontroller`` package, so the writer imports the same code."""
    return str(Path(__file__).resolve().parents[2])


class Recorder:
    """Loop-side half of a recording: cheap, never touches the disk, never imports h5py.

    ``write(block, rows)`` takes every tick the loop recorded (column 0 is station time, then
    one column per signal in ``signals`` order); the recorder keeps every ``decimation``-th
    tick, counted from the first tick of the recording.  ``on_full`` says what a full ring
    does: ``"drop"`` (real-time default: drop the block, count it in ``dropped_rows``) or
    ``"wait"`` (for as-fast-as-possible runs: wait for the writer).  ``attrs`` become file
    attributes; the station passes ``station`` (its name), ``system_units`` and
    ``station_file`` (the station file's text).  Signals are ``(name, unit, dimension)``
    tuples or ``SignalInfo``-like objects.  ``log`` gets the line saying the writer was lost
    (default: stderr, vcontroller/log.py).
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        signals: Iterable[Any],
        system_rate: int,
        decimation: int = 1,
        attrs: Mapping[str, Any] | None = None,
        block_rows: int | None = None,
        *,
        ring_blocks: int = 16,
        on_full: Literal["drop", "wait"] = "drop",
        overwrite: bool = False,
        start_timeout: float = 60.0,
        log: Log | None = None,
    ) -> None:
        self.path = Path(path)
        self.log = log or log_stderr
        self.signals: tuple[tuple[str, str, str], ...] = tuple(_signal_triplet(s) for s in signals)
        names = [s[0] for s in self.signals]
        if len(set(names)) != len(names):
            dupes = sorted({n for n in names if names.count(n) > 1})
            raise ValueError(f"signals recorded twice: {', '.join(dupes)}")
        if any(not n for n in names):
            raise ValueError("a recorded signal needs a non-empty name")
        if int(system_rate) != system_rate or system_rate <= 0:
            raise ValueError(f"system_rate must be a positive integer, not {system_rate!r}")
        if int(decimation) != decimation or decimation < 1:
            raise ValueError(f"decimation must be a positive integer, not {decimation!r}")
        self.system_rate = int(system_rate)
        self.decimation = int(decimation)
        self.block_rows = block_rows_for(self.system_rate) if block_rows is None else block_rows
        if self.block_rows < 1:
            raise ValueError(f"block_rows must be >= 1, not {block_rows!r}")
        if not 2 <= ring_blocks <= MAX_RING_BLOCKS:
            raise ValueError(f"ring_blocks must be in 2..{MAX_RING_BLOCKS}, not {ring_blocks}")
        if on_full not in ("drop", "wait"):
            raise ValueError(f"on_full must be 'drop' or 'wait', not {on_full!r}")
        self.attrs = dict(attrs or {})
        try:
            json.dumps(self.attrs)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"recording attributes must be JSON-like values: {exc}") from None
        self.ring_blocks = ring_blocks
        self.on_full = on_full
        self.overwrite = overwrite
        self.start_timeout = start_timeout
        self.ncols = 1 + len(self.signals)
        self.slot_rows = -(-self.block_rows // self.decimation)

        self.error: str | None = None
        self.dropped_rows = 0
        self.blocks_written = 0  # acknowledged by the writer: flushed to the file
        self.rows_written = 0
        self._ticks = 0  # ticks seen, for the decimation phase
        self._seq = 0  # blocks handed to the writer
        self._state = "new"
        self._proc: subprocess.Popen[bytes] | None = None
        self._ring_fd = -1
        self._notice_w = -1
        self._ack_r = -1
        self._ack_buf = b""
        self._mmap: mmap.mmap | None = None
        self._ring: np.ndarray | None = None

    # -- lifecycle -------------------------------------------------------------------------

    @property
    def writer_pid(self) -> int | None:
        """Process id of the writer (for monitoring and crash tests)."""
        return self._proc.pid if self._proc is not None else None

    def new_block(self) -> np.ndarray:
        """A preallocated block of the right shape for the loop to fill tick by tick."""
        return np.zeros((self.block_rows, self.ncols), dtype=np.float64)

    def start(self) -> None:
        """Create the ring, start the writer and wait until it has created the file."""
        if self._state != "new":
            raise RecorderError(f"recorder already {self._state}")
        if self.path.exists() and not self.overwrite:
            raise FileExistsError(f"{self.path} exists; refusing to overwrite a recording")
        if not self.path.parent.is_dir():
            raise FileNotFoundError(f"no directory {self.path.parent} for the recording")
        size = self.ring_blocks * self.slot_rows * self.ncols * 8
        self._ring_fd = os.memfd_create("vcontroller-record")
        os.ftruncate(self._ring_fd, size)
        self._mmap = mmap.mmap(self._ring_fd, size)
        self._ring = np.ndarray(
            (self.ring_blocks, self.slot_rows, self.ncols), dtype=np.float64, buffer=self._mmap
        )
        self._ring.fill(0.0)  # fault every page in now, not in the loop
        notice_r, self._notice_w = os.pipe()
        self._ack_r, ack_w = os.pipe()
        env = dict(os.environ)
        for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
            env[var] = "1"  # the writer only copies; BLAS thread pools would cost RSS
        env["PYTHONPATH"] = os.pathsep.join(
            p for p in (_package_root(), env.get("PYTHONPATH", "")) if p
        )
        fds = (self._ring_fd, notice_r, ack_w)
        try:
            self._proc = subprocess.Popen(
                [sys.executable, "-m", "vcontroller.record.writer", *map(str, fds)],
                pass_fds=fds,
                stdin=subprocess.DEVNULL,
                stdout=subprocess.DEVNULL,
                env=env,
                start_new_session=True,
            )
        finally:
            os.close(notice_r)
            os.close(ack_w)
        self._state = "starting"
        config = {
            "path": str(self.path.resolve()),
            "signals": self.signals,
            "system_rate": self.system_rate,
            "decimation": self.decimation,
            "attrs": self.attrs,
            "block_rows": self.block_rows,
            "slot_rows": self.slot_rows,
            "ring_blocks": self.ring_blocks,
            "overwrite": self.overwrite,
        }
        payload = json.dumps(config).encode()
        try:
            _write_all(self._notice_w, CONFIG_LEN.pack(len(payload)) + payload)
            self._await_ready()
        except BaseException:
            self._abort()
            raise
        os.set_blocking(self._ack_r, False)
        self._state = "running"

    def _await_ready(self) -> None:
        """Read the writer's first ack: READY, or FAILED with its reason."""
        deadline = time.monotonic() + self.start_timeout
        data = b""
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise RecorderError(f"recording writer did not start in {self.start_timeout} s")
            ready, _, _ = select.select([self._ack_r], [], [], left)
            if not ready:
                continue
            chunk = os.read(self._ack_r, 65536)
            data += chunk
            if len(data) >= ACK.size:
                code, _ = ACK.unpack_from(data)
                if code == READY:
                    self._ack_buf = data[ACK.size :]
                    return
                if code != FAILED:
                    raise RecorderError(f"recording writer spoke out of turn ({code})")
                if chunk:
                    continue
                reason = data[ACK.size :].decode(errors="replace").strip()
                raise RecorderError(f"cannot record to {self.path}: {reason}")
            if not chunk:
                assert self._proc is not None
                code = self._proc.wait()
                raise RecorderError(f"recording writer exited with code {code} before starting")

    def _abort(self) -> None:
        """Tear down after a failed start."""
        for fd in (self._notice_w, self._ack_r):
            if fd >= 0:
                os.close(fd)
        self._notice_w = self._ack_r = -1
        if self._proc is not None:
            try:
                self._proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()
        self._release_ring()
        self._state = "failed"

    def _release_ring(self) -> None:
        self._ring = None
        if self._mmap is not None:
            self._mmap.close()
            self._mmap = None
        if self._ring_fd >= 0:
            os.close(self._ring_fd)
            self._ring_fd = -1

    # -- the loop's side -------------------------------------------------------------------

    def write_decimated(self, block: np.ndarray, rows: int) -> bool:
        """Like ``write`` for rows the caller has already decimated (every K-th tick).

        The station's generated tick function packs only the recorded ticks, so its blocks
        arrive decimated; ``rows`` is at most ``slot_rows``.
        """
        if self._state != "running":
            raise RecorderError(f"recorder is {self._state}, not running")
        if rows > self.slot_rows or rows > block.shape[0]:
            raise ValueError(f"{rows} rows do not fit a slot of {self.slot_rows} rows")
        if block.ndim != 2 or block.shape[1] != self.ncols:
            raise ValueError(f"block must have {self.ncols} columns (time + signals)")
        self._ticks += rows * self.decimation
        return self._hand_over(block[:rows], rows)

    def _hand_over(self, rows_view: np.ndarray, m: int) -> bool:
        """Copy ``m`` recorded rows into the next ring slot and notify the writer."""
        if self.error is not None:
            self.dropped_rows += m
            return False
        self._drain_acks()
        full = self._seq - self.blocks_written >= self.ring_blocks
        if full and self.on_full == "wait" and self.error is None:
            self._wait_for_slot()
        if self.error is not None or self._seq - self.blocks_written >= self.ring_blocks:
            self.dropped_rows += m
            return False
        assert self._ring is not None
        self._ring[self._seq % self.ring_blocks][:m] = rows_view
        try:
            os.write(self._notice_w, NOTICE.pack(self._seq, m, self.dropped_rows))
        except BrokenPipeError:
            self._writer_lost()
            self.dropped_rows += m
            return False
        self._seq += 1
        return True

    def write(self, block: np.ndarray, rows: int | None = None) -> bool:
        """Hand the first ``rows`` rows of ``block`` to the writer; never waits on the disk.

        Returns ``True`` when the rows were handed over (they will be in the file even if this
        process is killed right after), ``False`` when they were dropped: ring full with
        ``on_full="drop"``, or the writer is gone (see ``error``).
        """
        if self._state != "running":
            raise RecorderError(f"recorder is {self._state}, not running")
        n = block.shape[0] if rows is None else rows
        if n > self.block_rows or n > block.shape[0]:
            raise ValueError(f"{n} rows do not fit a block of {self.block_rows} rows")
        if block.ndim != 2 or block.shape[1] != self.ncols:
            raise ValueError(f"block must have {self.ncols} columns (time + signals)")
        k = self.decimation
        first = (-self._ticks) % k
        self._ticks += n
        if first >= n:
            return True
        m = (n - first + k - 1) // k
        return self._hand_over(block[:n] if k == 1 else block[first:n:k], m)

    def poll(self) -> int:
        """Take in the writer's progress (``rows_written``, ``error``); return blocks pending."""
        if self._state == "running":
            self._drain_acks()
        return self._seq - self.blocks_written

    def _drain_acks(self, eof_expected: bool = False) -> None:
        """Take in every ack the writer has sent, without waiting."""
        while True:
            try:
                chunk = os.read(self._ack_r, 4096)
            except BlockingIOError:
                break
            if not chunk:
                if not eof_expected:
                    self._writer_lost()
                break
            self._ack_buf += chunk  # read on to the empty pipe, so a dead writer shows now
        whole = len(self._ack_buf) // ACK.size * ACK.size
        if whole:
            self.blocks_written, self.rows_written = ACK.unpack_from(
                self._ack_buf, whole - ACK.size
            )
            self._ack_buf = self._ack_buf[whole:]

    def _wait_for_slot(self) -> None:
        """Block until the writer frees a slot (``on_full="wait"``) or is gone."""
        while self.error is None and self._seq - self.blocks_written >= self.ring_blocks:
            select.select([self._ack_r], [], [], 1.0)
            self._drain_acks()

    def _writer_lost(self) -> None:
        """Note, once, that the writer is gone; the loop keeps running unrecorded."""
        if self.error is None:
            code = self._proc.poll() if self._proc is not None else None
            self.error = f"recording writer for {self.path} {_exit_text(code)}; not recording"
            self.log(self.error)

    # -- the end ---------------------------------------------------------------------------

    def close(self, timeout: float = 120.0) -> None:
        """Flush: tell the writer to finish, wait for it, raise if it failed."""
        if self._state != "running":
            return
        self._state = "closing"
        try:
            os.write(self._notice_w, NOTICE.pack(CLOSE_SEQ, 0, self.dropped_rows))
        except BrokenPipeError:
            self._writer_lost()
        os.close(self._notice_w)
        self._notice_w = -1
        assert self._proc is not None
        try:
            code = self._proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self._state = "failed"
            raise RecorderError(
                f"recording writer still busy after {timeout} s; it finishes {self.path} alone"
            ) from None
        finally:
            self._drain_acks(eof_expected=True)
            os.close(self._ack_r)
            self._ack_r = -1
            self._release_ring()
        self._state = "closed"
        if code != 0:
            self._writer_lost()
        if self.error is not None:
            raise RecorderError(self.error)

    def __enter__(self) -> Recorder:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _exit_text(code: int | None) -> str:
    if code is None:
        return "stopped"
    if code < 0:
        try:
            return f"was killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"was killed by signal {-code}"
    return f"exited with code {code}"


def _write_all(fd: int, data: bytes) -> None:
    """os.write until everything is out (the config may exceed one pipe buffer)."""
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view) :]


__all__ = ["Recorder", "RecorderError", "block_rows_for"]
