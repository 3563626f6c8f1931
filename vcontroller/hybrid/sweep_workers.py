"""Where a sweep's cases run: local worker processes or a Dask cluster (docs/sweeps.md).

Both kinds are one interface, ``Workers``: ``submit`` a case's task under a key, collect
``results`` as they come, each a row as ``run_case`` makes it.  A case that outlives the
``--timeout`` comes back as a ``timeout after S s`` row, and one whose worker died
``ATTEMPTS`` times as ``error: its worker process died``; the cases that were lost with a
worker are run again (they are deterministic), so a sweep never loses or repeats one.
``LocalWorkers`` is a process pool (forkserver, else spawn) that is replaced when a case
hangs or a worker dies; ``DaskWorkers`` (hybrid/sweep_dask.py, imported only for ``--dask``)
hands the cases to a dask.distributed scheduler, which reruns a lost worker's cases itself.
"""

from __future__ import annotations

import signal
import time
from collections.abc import Hashable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any, Protocol

from vcontroller.hybrid.sweep import METRICS, Study, one_line, run_case

__all__ = ["ATTEMPTS", "PRELOAD", "LocalWorkers", "Workers", "failed_row", "open_workers",
           "preload"]

ATTEMPTS = 3  # a case whose worker dies this many times is recorded as such (Dask's default)
# what every case needs: imported once per worker (scipy.signal alone takes seconds)
PRELOAD = ("vcontroller.hybrid.sweep", "vcontroller.hybrid.sweep_workers", "vcontroller.api",
           "vcontroller.hybrid.rehearsal", "vcontroller.hybrid.reference",
           "vcontroller.hybrid.metrics", "scipy.linalg", "scipy.signal")
DIED = "error: its worker process died"


class Workers(Protocol):
    """Runs cases somewhere; ``results`` waits up to ``wait_s`` for the next ones."""

    @property
    def pending(self) -> int: ...

    def submit(self, key: Hashable, task: tuple) -> None: ...

    def results(self, wait_s: float) -> list[tuple[Hashable, dict[str, Any]]]: ...

    def close(self) -> None: ...

    def kill(self) -> None: ...


def failed_row(task: tuple, status: str) -> dict[str, Any]:
    """The row of a case that did not finish (every metric null)."""
    row: dict[str, Any] = dict.fromkeys(METRICS)
    row.update(case=task[0], status=status, timings={})
    return row


def preload() -> None:
    """A worker's start-up, not its first case's time."""
    import importlib

    for name in PRELOAD:
        importlib.import_module(name)


def open_workers(study: Study, first: tuple, jobs: int, timeout: float | None,
                 dask: str | None = None, stream: Any = None) -> Workers:
    """``jobs`` local processes, or the workers of the Dask scheduler at ``dask``."""
    if dask is None:
        return LocalWorkers(jobs, timeout)
    from vcontroller.hybrid.sweep_dask import DaskWorkers

    return DaskWorkers(dask, study, first, timeout, stream)


# ------------------------------------------------------------------ local processes
_STARTS: Any = None  # the queue a worker tells the sweep which case it started, and when
_GENERATION = 0  # which pool the worker belongs to (a replaced pool's news is stale)


def _init_worker(starts: Any, generation: int) -> None:
    global _STARTS, _GENERATION
    _STARTS, _GENERATION = starts, generation
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the sweep's to handle
    preload()


def _local_case(tag: int, task: tuple) -> dict[str, Any]:
    if _STARTS is not None:
        _STARTS.put((_GENERATION, tag, time.monotonic()))
    return run_case(task)


def _context():
    import multiprocessing

    try:
        ctx = multiprocessing.get_context("forkserver")
        ctx.set_forkserver_preload(list(PRELOAD))
        return ctx
    except ValueError:
        return multiprocessing.get_context("spawn")


class LocalWorkers:
    """A process pool whose hanging case can be killed: the pool is then replaced and the
    cases that were in flight on the others are run again."""

    def __init__(self, jobs: int, timeout: float | None) -> None:
        self.jobs, self.timeout = max(1, jobs), timeout
        self.ctx = _context()
        self.starts = self.ctx.Queue()
        self.executor: ProcessPoolExecutor | None = None
        self.generation = 0
        self.serial = 0
        self.tasks: dict[int, tuple[Hashable, tuple]] = {}  # tag -> (key, task)
        self.futures: dict[Future, int] = {}
        self.running: dict[int, float] = {}  # tag -> its start (this pool's)
        self.attempts: dict[int, int] = {}

    @property
    def pending(self) -> int:
        return len(self.tasks)

    def submit(self, key: Hashable, task: tuple) -> None:
        tag = self.serial
        self.serial += 1
        self.tasks[tag], self.attempts[tag] = (key, task), 0
        self._send(tag)

    def _send(self, tag: int) -> None:
        if self.executor is None:
            self.generation += 1
            self.running.clear()
            self.executor = ProcessPoolExecutor(self.jobs, mp_context=self.ctx,
                                                initializer=_init_worker,
                                                initargs=(self.starts, self.generation))
        self.futures[self.executor.submit(_local_case, tag, self.tasks[tag][1])] = tag

    def _done(self, tag: int, row: dict[str, Any]) -> tuple[Hashable, dict[str, Any]]:
        key, _ = self.tasks.pop(tag)
        self.running.pop(tag, None)
        self.attempts.pop(tag, None)
        return key, row

    def _drain(self) -> None:
        import queue

        while True:
            try:
                generation, tag, start = self.starts.get_nowait()
            except queue.Empty:
                return
            if generation == self.generation and tag in self.tasks:
                self.running[tag] = start

    def results(self, wait_s: float) -> list[tuple[Hashable, dict[str, Any]]]:
        out: list[tuple[Hashable, dict[str, Any]]] = []
        if not self.futures:
            return out
        finished, _ = wait(self.futures, timeout=wait_s, return_when=FIRST_COMPLETED)
        lost: list[int] = []
        for fut in finished:
            tag = self.futures.pop(fut)
            try:
                row = fut.result()
            except BrokenProcessPool:
                lost.append(tag)
                continue
            except Exception as exc:  # e.g. a result that cannot be pickled
                row = failed_row(self.tasks[tag][1],
                                 one_line(f"error: {type(exc).__name__}: {exc}"))
            out.append(self._done(tag, row))
        self._drain()
        if lost:  # a worker died on its own: rerun what was lost, a few times
            started = set(self.running)
            lost += self.futures.values()
            self.kill()
            for tag in sorted(lost):
                self.attempts[tag] += tag in started
                if self.attempts[tag] >= ATTEMPTS:
                    out.append(self._done(tag, failed_row(self.tasks[tag][1], DIED)))
                else:
                    self._send(tag)
            return out
        if self.timeout is not None:
            now = time.monotonic()
            late = {t for t, start in self.running.items()
                    if now - start > self.timeout and t in self.futures.values()}
            if late:  # the pool is replaced; the others run again
                rest = sorted(set(self.futures.values()) - late)
                self.kill()
                for tag in sorted(late):
                    out.append(self._done(tag, failed_row(
                        self.tasks[tag][1], f"timeout after {self.timeout:g} s")))
                for tag in rest:
                    self._send(tag)
        return out

    def kill(self) -> None:
        """End every worker now (a hang, a dead worker, Ctrl-C)."""
        ex, self.executor = self.executor, None
        self.futures.clear()
        if ex is None:
            return
        for p in list(getattr(ex, "_processes", {}).values()):
            if p.is_alive():
                p.kill()
        ex.shutdown(wait=True, cancel_futures=True)

    def close(self) -> None:
        ex, self.executor = self.executor, None
        if ex is not None:
            ex.shutdown(wait=True, cancel_futures=True)
