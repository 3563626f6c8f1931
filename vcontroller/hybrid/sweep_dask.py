"""A sweep's cases on a Dask cluster: ``vcontroller sweep ... --dask ADDRESS`` (docs/sweeps.md).

The workers need only the package (with its ``dask`` extra): the files a case reads (the
station file, its scripts and profiles, the model file and its motion) travel with every
task, as bytes, and each worker process writes them once into a folder of its own with their
relative layout, so the station's ``../calcs/...`` paths hold there.  They are the files the
first case reads while the sweep checks it (the check records every file it opens, through
an audit hook: sys.addaudithook).

The scheduler runs the cases where it likes; a worker that is lost mid-case (killed, its
machine gone) has its cases run again elsewhere by the scheduler, and after
``distributed.scheduler.allowed-failures`` (3) lost workers a case is recorded as
``error: its worker process died``, as locally.  A worker tells the sweep when it starts a
case (a Dask event), so ``--timeout`` counts from there; a case past it is cancelled and its
worker process ended, which its nanny replaces (the cases queued there go elsewhere).
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import queue
import sys
import tempfile
import time
import uuid
from collections.abc import Hashable
from pathlib import Path
from typing import Any

from vcontroller.hybrid.sweep import Study, SweepError, one_line, run_case, validate
from vcontroller.hybrid.sweep_workers import DIED, failed_row, preload

__all__ = ["CONNECT_TIMEOUT", "DaskWorkers", "collect_files"]

CONNECT_TIMEOUT = 10.0  # s: an address without a scheduler is an error after this


# ------------------------------------------------------------------ the case's files
_READING: list[set[str]] | None = None  # the files opened while a check runs


def _audit(event: str, args: tuple) -> None:
    if _READING is not None and event == "open" and isinstance(args[0], str | bytes | Path):
        _READING[0].add(os.fsdecode(args[0]))


_HOOKED = False


def _own(path: Path) -> bool:
    """A file of Python's or of an installed package (the workers have their own)."""
    roots = {sys.prefix, sys.base_prefix, sys.exec_prefix,
             str(Path(__file__).resolve().parents[1])}
    return path.suffix in (".py", ".pyc", ".so") or any(
        path.is_relative_to(r) for r in roots) or str(path).startswith(("/proc/", "/dev/",
                                                                        "/sys/"))


def collect_files(study: Study, first: tuple) -> dict[str, Any]:
    """The first case's files as a bundle: ``files`` (relative path -> bytes) under their
    common folder, ``paths`` (the station's and the model's path as given -> relative)."""
    global _READING, _HOOKED
    if not _HOOKED:
        sys.addaudithook(_audit)  # a hook stays for the process: idle unless _READING
        _HOOKED = True
    seen: set[str] = set()
    _READING = [seen]
    try:
        validate(study, first)
    finally:
        _READING = None
    station, model = Path(first[1]).resolve(), Path(first[3]).resolve()
    files = {station, model}
    for name in seen:
        path = Path(name)
        if not path.is_absolute():
            path = Path.cwd() / path
        path = path.resolve()
        if path.is_file() and not _own(path):
            files.add(path)
    root = Path(os.path.commonpath([str(p.parent) for p in files]))
    data = {str(p.relative_to(root)): p.read_bytes() for p in sorted(files)}
    digest = hashlib.sha256()
    for rel, blob in sorted(data.items()):
        digest.update(rel.encode() + b"\0" + hashlib.sha256(blob).digest())
    return {"files": data, "digest": digest.hexdigest(),
            "paths": {first[1]: str(station.relative_to(root)),
                      first[3]: str(model.relative_to(root))}}


_FOLDERS: dict[str, Path] = {}  # a worker's bundles, written once


def _folder(bundle: dict[str, Any], under: str | None) -> Path:
    """The worker's copy of the bundle's files (written once per bundle and process, in the
    worker's own folder, which dask removes with the worker)."""
    have = _FOLDERS.get(bundle["digest"])
    if have is not None:
        return have
    folder = Path(tempfile.mkdtemp(prefix="vcontroller-sweep-", dir=under))
    for rel, blob in bundle["files"].items():
        path = folder / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(blob)
    _FOLDERS[bundle["digest"]] = folder
    return folder


def _dask_case(tag: int, topic: str, bundle: dict[str, Any], task: tuple) -> dict[str, Any]:
    """One case on a Dask worker: tell the sweep it started, then run it on the copies."""
    from distributed import get_worker

    preload()  # a worker that joined late imports here, not in the case's time
    worker = get_worker()
    folder = _folder(bundle, getattr(worker, "local_directory", None))
    worker.log_event(topic, {"tag": tag, "worker": worker.address})
    case, station, st_sets, model, mo_sets, seed = task
    return run_case((case, str(folder / bundle["paths"][station]), st_sets,
                     str(folder / bundle["paths"][model]), mo_sets, seed))


def _end_worker(dask_worker: Any) -> None:
    """On a nanny: kill its worker process (the nanny replaces it)."""
    import signal

    if dask_worker.pid:
        os.kill(dask_worker.pid, signal.SIGKILL)


# ------------------------------------------------------------------ the workers
class DaskWorkers:
    """The workers of a dask.distributed scheduler, behind the ``Workers`` interface."""

    def __init__(self, address: str, study: Study, first: tuple, timeout: float | None,
                 stream: Any = None) -> None:
        self.address, self.timeout = address, timeout
        self.stream = stream if stream is not None else sys.stderr
        self.bundle = collect_files(study, first)
        try:
            import distributed
        except ImportError:
            raise SweepError("--dask needs dask.distributed: pip install "
                             "'vcontroller[dask]' (or distributed)") from None
        self.distributed = distributed
        try:
            distributed.comm.get_address_host_port(address)
        except ValueError as exc:
            raise SweepError(f"--dask {address}: not a scheduler's address ({exc}); "
                             "e.g. tcp://HOST:8786") from None
        try:
            self.client = distributed.Client(address, timeout=CONNECT_TIMEOUT,
                                             set_as_default=False)
        except Exception as exc:
            raise SweepError(f"--dask {address}: no Dask scheduler answered there within "
                             f"{CONNECT_TIMEOUT:g} s ({one_line(str(exc)) or type(exc).__name__})"
                             ) from None
        self.topic = f"vcontroller-sweep-{uuid.uuid4().hex}"
        self.starts: queue.Queue = queue.Queue()
        self.done: queue.Queue = queue.Queue()
        self.serial = 0
        self.tasks: dict[int, tuple[Hashable, tuple]] = {}
        self.futures: dict[int, Any] = {}
        self.running: dict[int, tuple[str, float]] = {}  # tag -> (worker, start here)
        try:
            self._ready()
        except BaseException:
            self.client.close()
            raise
        self.client.subscribe_topic(self.topic, self._started)

    def _ready(self) -> None:
        """Wait for a worker; every worker imports what a case needs (and can: the package)."""
        if not self.client.scheduler_info().get("workers"):
            self.stream.write(f"sweep: waiting for a worker to join the scheduler at "
                              f"{self.address}\n")
            self.stream.flush()
            self.client.wait_for_workers(1)
        try:
            self.client.run(preload)
        except Exception as exc:
            raise SweepError(f"--dask {self.address}: a worker cannot run vcontroller's "
                             f"cases ({type(exc).__name__}: {one_line(str(exc))}); install "
                             "the package there") from None

    def _started(self, event: tuple) -> None:  # the client's thread
        msg = event[1]
        self.starts.put((msg["tag"], msg["worker"], time.monotonic()))

    @property
    def pending(self) -> int:
        return len(self.tasks)

    def submit(self, key: Hashable, task: tuple) -> None:
        tag = self.serial
        self.serial += 1
        self.tasks[tag] = (key, task)
        fut = self.client.submit(_dask_case, tag, self.topic, self.bundle, task,
                                 key=f"{self.topic}-{tag}", pure=False)
        fut.add_done_callback(lambda f, tag=tag: self.done.put(tag))
        self.futures[tag] = fut

    def _done(self, tag: int, row: dict[str, Any]) -> tuple[Hashable, dict[str, Any]]:
        key, _ = self.tasks.pop(tag)
        self.futures.pop(tag, None)
        self.running.pop(tag, None)
        return key, row

    def results(self, wait_s: float) -> list[tuple[Hashable, dict[str, Any]]]:
        out: list[tuple[Hashable, dict[str, Any]]] = []
        tags: list[int] = []
        try:
            tags.append(self.done.get(timeout=wait_s))
            while True:
                tags.append(self.done.get_nowait())
        except queue.Empty:
            pass
        for tag in tags:
            fut = self.futures.get(tag)
            if fut is None:  # a timed-out case's cancellation
                continue
            out.append(self._done(tag, self._row(fut, self.tasks[tag][1])))
        while True:
            try:
                tag, worker, start = self.starts.get_nowait()
            except queue.Empty:
                break
            if tag in self.tasks:  # a case run again elsewhere starts again
                self.running[tag] = (worker, start)
        if self.timeout is not None:
            now = time.monotonic()
            late = [t for t, (_, start) in self.running.items() if now - start > self.timeout]
            busy = self.client.processing() if late else {}
            for tag in late:
                worker = self.running.pop(tag)[0]
                if f"{self.topic}-{tag}" not in map(str, busy.get(worker, ())):
                    continue  # its worker was lost: it starts again elsewhere
                self.futures[tag].cancel()
                out.append(self._done(tag, failed_row(self.tasks[tag][1],
                                                      f"timeout after {self.timeout:g} s")))
                self._restart(worker)
        return out

    def _restart(self, worker: str) -> None:
        """End the hanging case's worker process now, through its nanny (the worker's own
        event loop may not get a turn beside the case); the nanny starts another."""
        with contextlib.suppress(Exception):  # gone meanwhile: nothing to end
            self.client.run(_end_worker, workers=[worker], nanny=True)

    def _row(self, fut: Any, task: tuple) -> dict[str, Any]:
        try:
            return fut.result()
        except self.distributed.KilledWorker:
            return failed_row(task, DIED)
        except Exception as exc:  # e.g. a worker that cannot unpickle the case
            return failed_row(task, one_line(f"error: {type(exc).__name__}: {exc}"))

    def close(self) -> None:
        self.client.unsubscribe_topic(self.topic)
        self.client.close()

    def kill(self) -> None:
        """Cancel every case not finished (Ctrl-C); the workers stay for the next sweep."""
        try:
            if self.futures:
                self.client.cancel(list(self.futures.values()), force=True)
        finally:
            self.futures.clear()
            self.tasks.clear()
            self.client.close()

