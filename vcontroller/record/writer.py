"""The writer process of a recording: ``python -m vcontroller.record.writer RING NOTICE ACK``.

Started only by ``Recorder.start()`` (see ``vcontroller.record.recorder`` for the protocol and
the crash-safety guarantees).  It is the only process that imports h5py.  It reads block
notices from the NOTICE pipe, copies the rows out of the shared RING, appends them to the
datasets (every signal first, ``time`` last, so a valid time row implies its signals were
written), flushes, and acknowledges on the ACK pipe.  The file is in SWMR mode from the first
block, so whatever instant this process dies at, the file holds every flushed block.

It ends when the station says close (``state = "closed"``), when the NOTICE pipe reaches end
of file because the station died (``"station lost"``), or on SIGTERM (``"writer terminated"``,
after writing the blocks already handed over).  SIGINT and SIGHUP are ignored: a Ctrl-C aimed
at the station must not cut the recording short.
"""

from __future__ import annotations

import contextlib
import json
import mmap
import os
import select
import signal
import sys
from datetime import UTC, datetime
from typing import Any

import numpy as np

from vcontroller import __version__
from vcontroller.record import layout
from vcontroller.record.recorder import ACK, CLOSE_SEQ, CONFIG_LEN, FAILED, NOTICE, READY

__all__ = ["LIBVER", "MAX_BATCH_BYTES", "FileWriter", "main", "serve"]

# HDF5 format bounds: v110 is the oldest format with SWMR, and capping it there keeps the files
# readable by HDF5 1.10+ (MATLAB, older h5py) rather than only by the library that wrote them.
LIBVER = ("v110", "v110")
MAX_BATCH_BYTES = 8 << 20  # catching up: at most this much per HDF5 append


def _warn(message: str) -> None:
    """Report on the station's stderr; a closed stderr (station gone) must not stop the writer."""
    with contextlib.suppress(OSError, ValueError):
        print(f"vcontroller recorder: {message}", file=sys.stderr, flush=True)


def _read_exact(fd: int, n: int) -> bytes:
    data = b""
    while len(data) < n:
        chunk = os.read(fd, n - len(data))
        if not chunk:
            raise EOFError("recorder closed the pipe before sending its configuration")
        data += chunk
    return data


def _attr_value(value: Any) -> Any:
    """HDF5 holds str, numbers and flat lists of them; anything else is kept as JSON text."""
    if isinstance(value, str | bool | int | float):
        return value
    if isinstance(value, list | tuple) and value and all(isinstance(v, str) for v in value):
        return list(value)
    if (
        isinstance(value, list | tuple)
        and value
        and all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
    ):
        return np.asarray(value)
    return json.dumps(value)


class FileWriter:
    """Owns the HDF5 file: creates the layout, appends blocks, finishes the file."""

    def __init__(self, config: dict[str, Any], ring_fd: int) -> None:
        import h5py

        self.signals = [tuple(s) for s in config["signals"]]
        self.ring_blocks = int(config["ring_blocks"])
        slot_rows = int(config["slot_rows"])
        self.ncols = 1 + len(self.signals)
        size = self.ring_blocks * slot_rows * self.ncols * 8
        self._mmap = mmap.mmap(ring_fd, size, prot=mmap.PROT_READ)
        self.ring = np.ndarray(
            (self.ring_blocks, slot_rows, self.ncols), dtype=np.float64, buffer=self._mmap
        )
        self.rows = 0
        self.blocks = 0
        self.dropped_rows = 0
        # Whole blocks per chunk, at least 512 rows, so a chunk is written once or twice.
        chunk_rows = slot_rows * max(1, -(-512 // slot_rows))
        chunk_bytes = chunk_rows * 8
        self.file = h5py.File(
            config["path"],
            "w" if config["overwrite"] else "x",
            libver=LIBVER,
            rdcc_nbytes=4 * chunk_bytes,
            rdcc_w0=1.0,
        )
        try:
            self._create_layout(config, chunk_rows, h5py)
            self.file.swmr_mode = True
        except BaseException:
            self.file.close()
            raise

    def _create_layout(self, config: dict[str, Any], chunk_rows: int, h5py: Any) -> None:
        f = self.file
        rate = int(config["system_rate"])
        k = int(config["decimation"])
        attrs = {"station": "", "system_units": "", "station_file": ""}
        attrs.update(config["attrs"])
        for key, value in attrs.items():
            f.attrs[key] = _attr_value(value)
        datasets = [layout.escape(name) for name, _, _ in self.signals]
        strings = h5py.string_dtype()
        f.attrs.update(
            {
                "format": layout.FORMAT,
                "format_version": layout.FORMAT_VERSION,
                "vcontroller_version": __version__,
                "system_rate": rate,
                "decimation": k,
                "sample_rate": rate / k,
                "block_rows": int(config["block_rows"]),
                "signal_names": np.array([s[0] for s in self.signals], dtype=strings),
                "signal_datasets": np.array(datasets, dtype=strings),
                "started": datetime.now(UTC).isoformat(timespec="seconds"),
                # Written again at the end; SWMR mode may change attributes but not add them.
                "state": layout.STATE_RECORDING,
                "ended": "",
                "rows": np.int64(0),
                "dropped_rows": np.int64(0),
            }
        )
        self.datasets = []
        for (name, unit, dimension), dsname in zip(self.signals, datasets, strict=True):
            self.datasets.append(self._dataset(dsname, name, unit, dimension, chunk_rows))
        self.time = self._dataset(layout.TIME, layout.TIME, "s", "Time", chunk_rows)

    def _dataset(self, dsname: str, name: str, unit: str, dimension: str, chunk_rows: int) -> Any:
        ds = self.file.create_dataset(
            dsname,
            shape=(0,),
            maxshape=(None,),
            chunks=(chunk_rows,),
            dtype="f8",
            fillvalue=np.nan,
            track_times=False,
        )
        ds.attrs.update({"name": name, "unit": unit, "dimension": dimension})
        return ds

    def append(self, batch: list[tuple[int, int]]) -> None:
        """Write the blocks ``(seq, rows)`` from the ring, then flush."""
        for seq, _ in batch:
            if seq != self.blocks:
                raise RuntimeError(f"block {seq} arrived, expected {self.blocks}")
            self.blocks += 1
        parts = [self.ring[seq % self.ring_blocks, :rows] for seq, rows in batch]
        cols = np.ascontiguousarray(np.concatenate(parts).T)  # one contiguous row per dataset
        n0, n1 = self.rows, self.rows + cols.shape[1]
        for j, ds in enumerate(self.datasets, start=1):
            ds.resize((n1,))
            ds[n0:n1] = cols[j]
        self.time.resize((n1,))
        self.time[n0:n1] = cols[0]
        self.file.flush()
        self.rows = n1

    def finish(self, state: str) -> None:
        """Record how the recording ended and close the file (plain h5py opens it after)."""
        self.file.attrs.modify("state", state)
        self.file.attrs.modify("ended", datetime.now(UTC).isoformat(timespec="seconds"))
        self.file.attrs.modify("rows", np.int64(self.rows))
        self.file.attrs.modify("dropped_rows", np.int64(self.dropped_rows))
        self.file.close()
        self.ring = np.empty((0, 0, 0))
        self._mmap.close()


def serve(writer: FileWriter, notice_fd: int, ack_fd: int, stopping: list[int]) -> str:
    """Write blocks as their notices arrive; return the final ``state``."""
    poller = select.poll()
    poller.register(notice_fd, select.POLLIN)
    max_batch = max(1, MAX_BATCH_BYTES // (writer.ring.shape[1] * writer.ncols * 8))
    buf = b""
    acks_open = True
    while True:
        if stopping:
            os.set_blocking(notice_fd, False)
        elif not poller.poll(200):
            continue
        try:
            chunk = os.read(notice_fd, NOTICE.size * 256)
        except BlockingIOError:
            chunk = None
        if not chunk:
            if buf:
                _warn(f"dropped a torn notice ({len(buf)} B)")
            if chunk is None:
                return layout.STATE_TERMINATED
            return layout.STATE_TERMINATED if stopping else layout.STATE_STATION_LOST
        buf += chunk
        whole = len(buf) // NOTICE.size * NOTICE.size
        notices = [NOTICE.unpack_from(buf, i) for i in range(0, whole, NOTICE.size)]
        buf = buf[whole:]
        batch: list[tuple[int, int]] = []
        closing = False
        for seq, rows, dropped in notices:
            writer.dropped_rows = dropped
            if seq == CLOSE_SEQ:
                closing = True
                break
            batch.append((seq, rows))
        for i in range(0, len(batch), max_batch):
            writer.append(batch[i : i + max_batch])
            if acks_open:
                try:
                    os.write(ack_fd, ACK.pack(writer.blocks, writer.rows))
                except BrokenPipeError:
                    acks_open = False  # the station is gone; keep writing what it handed over
        if closing:
            return layout.STATE_CLOSED


def main(argv: list[str] | None = None) -> int:
    """Entry point of the writer process; the exit code tells the recorder how it went."""
    ring_fd, notice_fd, ack_fd = (int(a) for a in (sys.argv[1:] if argv is None else argv))
    # Throughput work beside a real-time loop: SCHED_BATCH stops the writer's wake-ups from
    # preempting the loop, and a little niceness keeps it behind the loop under load.
    with contextlib.suppress(OSError, AttributeError):
        os.sched_setscheduler(0, os.SCHED_BATCH, os.sched_param(0))
        os.nice(5)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGHUP, signal.SIG_IGN)
    stopping: list[int] = []
    signal.signal(signal.SIGTERM, lambda signum, frame: stopping.append(signum))
    try:
        (length,) = CONFIG_LEN.unpack(_read_exact(notice_fd, CONFIG_LEN.size))
        config = json.loads(_read_exact(notice_fd, length))
        writer = FileWriter(config, ring_fd)
    except Exception as exc:
        reason = f"{type(exc).__name__}: {exc}"
        try:
            os.write(ack_fd, ACK.pack(FAILED, 0) + reason.encode())
        except OSError:
            _warn(reason)
        return 1
    os.close(ring_fd)  # the mapping stays; the descriptor is not needed any more
    os.write(ack_fd, ACK.pack(READY, 0))
    try:
        state = serve(writer, notice_fd, ack_fd, stopping)
    except Exception as exc:
        _warn(f"{config['path']}: {exc!r}")
        try:
            writer.finish(f"writer failed: {exc}")
        except Exception as exc2:
            _warn(f"could not finish the file: {exc2!r}")
        return 2
    writer.finish(state)
    return 0


if __name__ == "__main__":
    sys.exit(main())
