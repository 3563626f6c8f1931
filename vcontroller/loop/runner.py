"""The station loop: one process, one thread, two clocks over the same ticks.

``--clock fast`` runs simulated time as fast as the CPU allows (deterministic for a seed); with
hybrid ports attached, simulated time advances only as clients demand: a trial starts a ramp,
the ticks to finish it run at once, and the reply goes out.  ``--clock realtime`` paces every
tick by the wall clock with absolute deadlines and services the ports between ticks without
blocking.  Either way the loop runs single-threaded with the garbage collector frozen after
set-up, and Ctrl-C or SIGTERM ends it cleanly at the next tick boundary.
"""

from __future__ import annotations

import contextlib
import gc
import os
import signal
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Protocol

from vcontroller.loop.clocks import RealtimeClock
from vcontroller.station.runtime import StationRuntime


class Service(Protocol):
    """Something serviced between ticks: hybrid ports, the console."""

    def service(self, timeout: float) -> None:
        """Handle what is ready (wait at most ``timeout`` s for something to happen)."""
        ...

    def close(self) -> None: ...


@dataclass
class RunResult:
    ticks: int
    wall_s: float
    sim_s: float
    stopped_by: str
    lateness: dict | None = None
    faults: list[str] = field(default_factory=list)


class _StopFlag:
    def __init__(self) -> None:
        self.reason = ""

    def __call__(self, signum, frame) -> None:  # a signal handler: just note it
        self.reason = signal.Signals(signum).name


def _install_stop_handlers(flag: _StopFlag) -> list:
    previous = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(ValueError):  # not the main thread (tests)
            previous.append((sig, signal.signal(sig, flag)))
    return previous


class StatusLine:
    """A one-line live status on a terminal, rewritten in place; periodic lines otherwise."""

    def __init__(self, runtime: StationRuntime, every_s: float = 0.5, stream=None):
        self.runtime = runtime
        self.every_ns = int(every_s * 1e9)
        self.stream = stream if stream is not None else sys.stderr
        self.tty = self.stream.isatty()
        self.next_ns = 0
        self.extra: Callable[[], str] | None = None

    def maybe(self, now_ns: int, clock: RealtimeClock | None = None) -> None:
        if now_ns < self.next_ns:
            return
        self.next_ns = now_ns + self.every_ns
        line = self.runtime.status_line()
        if clock is not None:
            st = clock.stats
            rate = max(0, st.count - 1) / max(1e-9, (now_ns - clock.t0) / 1e9)  # tick 0 at t0
            line = f"{rate:7.1f} Hz  late {st.late}  " + line
        if self.extra is not None:
            line += "  " + self.extra()
        if self.tty:
            width = os.get_terminal_size(self.stream.fileno()).columns if self.tty else 200
            self.stream.write("\r" + line[: width - 1].ljust(width - 1))
        else:
            self.stream.write(line + "\n")
        self.stream.flush()

    def done(self) -> None:
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()


def run_fast(
    runtime: StationRuntime,
    duration: float | None,
    services: Sequence[Service] = (),
    status: StatusLine | None = None,
    idle_timeout: float = 0.05,
) -> RunResult:
    """Simulated time as fast as the CPU allows; with services, only as clients demand."""
    flag = _StopFlag()
    previous = _install_stop_handlers(flag)
    rate = runtime.system_rate
    start_tick = runtime.tick
    end_tick = None if duration is None else runtime.tick + round(duration * rate)
    gc.collect()
    gc.freeze()
    t0 = time.perf_counter()
    chunk = rate  # one simulated second per call when nothing else is going on
    try:
        while not flag.reason:
            if end_tick is not None and runtime.tick >= end_tick:
                flag.reason = "duration"
                break
            room = chunk if end_tick is None else min(chunk, end_tick - runtime.tick)
            if not services:
                runtime.run(room)
            else:
                need = runtime.pending_ticks()
                if need:
                    runtime.run(min(need, room))
                    for s in services:  # answer what the ticks finished, then wait again
                        after = getattr(s, "after_ticks", None)
                        if after is not None:
                            after()
                        else:
                            s.service(0.0)
                else:
                    for i, s in enumerate(services):  # wait for the clients (one blocking wait)
                        s.service(idle_timeout if i == 0 else 0.0)
            if status is not None:
                status.maybe(time.perf_counter_ns())
    finally:
        for sig, handler in previous:
            signal.signal(sig, handler)
        gc.unfreeze()
        if status is not None:
            status.done()
    wall = time.perf_counter() - t0
    return RunResult(runtime.tick - start_tick, wall, runtime.time(), flag.reason,
                     faults=[f.message for f in runtime.faults])


def run_realtime(
    runtime: StationRuntime,
    duration: float | None,
    strategy: str = "sleep-spin",
    services: Sequence[Service] = (),
    status: StatusLine | None = None,
) -> RunResult:
    """Pace ticks by the wall clock with absolute deadlines; service ports between ticks."""
    flag = _StopFlag()
    previous = _install_stop_handlers(flag)
    clock = RealtimeClock(runtime.system_rate, strategy)
    rate = runtime.system_rate
    start_tick = runtime.tick
    end = None if duration is None else round(duration * rate)
    gc.collect()
    gc.freeze()
    # Tick 0 runs first and the schedule starts after it: a script's load-time work (a matrix
    # exponential computed on its first tick, say) must not count as a late tick.
    runtime.run(1)
    done = 1
    clock.start()
    wait, add = clock.wait, clock.stats.add
    add(0)  # tick 0 starts the schedule: on time by definition
    period = clock.period_ns

    def deadline(k: int) -> int:
        return clock.deadline(k - 1)

    t0 = time.perf_counter()
    try:
        while not flag.reason:
            if end is not None and done >= end:
                flag.reason = "duration"
                break
            due_at = deadline(done)
            now = wait(due_at)
            late = now - due_at
            due = 1 + late // period if late >= period else 1  # catch up, keep the schedule
            if end is not None:
                due = min(due, end - done)
            for j in range(due):
                add(late - j * period)
            for s in services:
                s.service(0.0)
            runtime.run(due)
            done += due
            if status is not None:
                status.maybe(now, clock)
    finally:
        for sig, handler in previous:
            signal.signal(sig, handler)
        gc.unfreeze()
        if status is not None:
            status.done()
    wall = time.perf_counter() - t0
    lat = clock.stats.summary()
    lat["strategy"] = strategy
    lat["system_rate"] = rate
    return RunResult(runtime.tick - start_tick, wall, runtime.time(), flag.reason, lat,
                     [f.message for f in runtime.faults])
