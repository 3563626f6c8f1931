"""The station loop: one process, one thread, two clocks over the same ticks.

``--clock fast`` runs simulated time as fast as the CPU allows (deterministic for a seed); with
hybrid ports attached, simulated time advances only as clients demand: a trial starts a ramp,
the ticks to finish it run at once, and the reply goes out.  With a ``--duration`` and no
client connected it runs freely to the end (the channels hold their command).
``--clock realtime`` paces every tick by the wall clock with absolute deadlines and services
the ports between ticks without blocking.  Either way the loop runs single-threaded with the
garbage collector frozen after set-up, and Ctrl-C or SIGTERM ends it cleanly at the next tick
boundary; so does ``stop`` (a ``threading.Event`` set from another thread: the Python API's
``Station.serve`` runs this loop in a background thread, entering its ``turn`` lock for each
turn so that the caller's thread reads a consistent station between turns).  Every few
ticks, between ticks, the loop notes latched interlocks and stopping limits and feeds the
growth watch (vcontroller.loop.watch).  The station is anything that implements
``LoopStation`` (StationControl plus the loop's own needs).
"""

from __future__ import annotations

import contextlib
import gc
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence
from contextlib import AbstractContextManager
from dataclasses import dataclass, field
from typing import Protocol

from vcontroller.loop import realtime
from vcontroller.loop.clocks import RealtimeClock
from vcontroller.loop.watch import GrowthWatch
from vcontroller.station.control import StationControl

__all__ = ["LoopStation", "RunResult", "Service", "StatusLine", "run_fast", "run_realtime"]

# Limit actions that end what the station was doing (reported as a station fault).
STOPPING_ACTIONS = ("interlock", "station power off", "program stop")


class LoopStation(StationControl, Protocol):
    """What the loop needs of a station beyond what its ports may ask (StationControl)."""

    tick: int
    trip_count: int
    faults: Sequence  # records with a ``message``
    log: Callable[[str], None]

    def run(self, n: int) -> None:
        """Advance exactly n ticks."""
        ...

    def pending_ticks(self) -> int:
        """Ticks the fast clock must run for what clients asked to finish."""
        ...

    def status_line(self) -> str: ...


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
    interlocks: list[str] = field(default_factory=list)  # every cause latched during the run
    stops: list[str] = field(default_factory=list)  # limits tripped whose action stops the test
    oscillations: int = 0  # growing oscillations logged by the watch

    @property
    def station_fault(self) -> bool:
        """A calculation fault, an interlock or a stopping limit ended what the run did."""
        return bool(self.faults or self.interlocks or self.stops)


class _StopFlag:
    def __init__(self) -> None:
        self.reason = ""

    def stopped(self, stop: threading.Event | None) -> bool:
        """Whether to end the loop now: a signal came, or another thread asked."""
        if not self.reason and stop is not None and stop.is_set():
            self.reason = "stop"
        return bool(self.reason)

    def __call__(self, signum, frame) -> None:  # a signal handler: just note it
        self.reason = signal.Signals(signum).name


def _install_stop_handlers(flag: _StopFlag) -> list:
    previous = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(ValueError):  # not the main thread (tests)
            previous.append((sig, signal.signal(sig, flag)))
    return previous


class _Driver:
    """Advances the station and looks at it between ticks: the growth watch every ``stride``
    ticks, and what latched (interlocks, stopping limits) at the same moments, so nothing
    runs per tick in Python beyond one comparison."""

    def __init__(self, station: LoopStation, watch: GrowthWatch | None) -> None:
        self.station = station
        self.watch = watch
        self.stride = watch.stride if watch is not None else 64
        self.next_look = station.tick + self.stride
        self.trips = station.trip_count
        self.interlocks: list[str] = []
        self.stops: list[str] = []

    def advance(self, n: int, split: bool = True) -> None:
        """Run n ticks, looking every ``stride`` ticks; ``split=False`` runs them in one call
        and looks at the end (a hybrid step: its ticks are few, and a call costs a few µs)."""
        st = self.station
        end = st.tick + n
        if not split:
            st.run(n)
            if st.tick >= self.next_look:
                self.look()
            return
        while st.tick < end:
            if self.next_look >= end:
                st.run(end - st.tick)
                if st.tick >= self.next_look:
                    self.look()
                return
            st.run(self.next_look - st.tick)
            self.look()

    def look(self) -> None:
        st = self.station
        tick = st.tick
        if self.watch is not None:
            self.watch.sample(tick)
            self.next_look = tick + self.watch.step
        else:
            self.next_look = tick + self.stride
        for cause in st.interlocks():
            if cause not in self.interlocks:
                self.interlocks.append(cause)
        if st.trip_count != self.trips:
            self.trips = st.trip_count
            for lim in st.limits():
                text = f'"{lim.signal}" {lim.kind} limit {lim.value:g} -> {lim.action}'
                if lim.tripped and lim.action in STOPPING_ACTIONS and text not in self.stops:
                    self.stops.append(text)

    def result(self, ticks: int, wall: float, reason: str, lateness: dict | None = None
               ) -> RunResult:
        self.look()
        st = self.station
        return RunResult(ticks, wall, st.time(), reason, lateness,
                         [f.message for f in st.faults], list(self.interlocks),
                         list(self.stops), self.watch.episodes if self.watch else 0)


class StatusLine:
    """A one-line live status on a terminal, rewritten in place; periodic lines otherwise."""

    def __init__(self, runtime: LoopStation, every_s: float = 0.5, stream=None):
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
            sched = f"{realtime.compact(clock.scheduling)}  " if clock.scheduling else ""
            line = f"{rate:7.1f} Hz  late {st.late}  {sched}" + line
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
    runtime: LoopStation,
    duration: float | None,
    services: Sequence[Service] = (),
    status: StatusLine | None = None,
    idle_timeout: float = 0.05,
    *,
    clients: Callable[[], int] | None = None,
    watch: GrowthWatch | None = None,
    stop: threading.Event | None = None,
    turn: AbstractContextManager | None = None,
    until_done: bool = False,
    engaged: Callable[[], int] | None = None,
) -> RunResult:
    """Simulated time as fast as the CPU allows; with services, only as clients demand.

    With a ``duration`` and services whose ``clients()`` count is zero, nobody demands
    anything: simulated time then runs freely (the channels a port owns hold their command)
    until a client connects or the duration is reached.  Without a duration the loop waits
    for clients as long as it runs.  ``stop`` set from another thread ends the loop at its
    next turn (``stopped_by`` "stop"); ``turn`` is entered around each turn (a lock shared
    with other threads that use the station).  ``until_done`` ends the loop (``stopped_by``
    "clients done") once a client has spoken (``engaged()``: clients that sent a message; a
    connection that only probes the port does not count) and the last one has left with
    nothing pending.
    """
    done_watch = _ClientsDone(clients, engaged) if until_done else None
    flag = _StopFlag()
    previous = _install_stop_handlers(flag)
    rate = runtime.system_rate
    start_tick = runtime.tick
    end_tick = None if duration is None else runtime.tick + round(duration * rate)
    drive = _Driver(runtime, watch)
    free_run = end_tick is not None and bool(services)
    freely: bool | None = None  # logged when it changes
    waiting_said = False
    gc.collect()
    gc.freeze()
    t0 = time.perf_counter()
    chunk = rate  # one simulated second per call when nothing else is going on
    turn = turn if turn is not None else contextlib.nullcontext()
    try:
        while not flag.stopped(stop):
            if end_tick is not None and runtime.tick >= end_tick:
                flag.reason = "duration"
                break
            if done_watch is not None and done_watch.done(runtime):
                flag.reason = "clients done"
                break
            room = chunk if end_tick is None else min(chunk, end_tick - runtime.tick)
            with turn:
                if not services:
                    drive.advance(room)
                else:
                    need = runtime.pending_ticks()
                    idle = free_run and not need and (clients is None or clients() == 0)
                    if free_run and not need and idle != freely:
                        freely = idle
                        runtime.log(_free_run_text(idle, runtime.time(), duration))
                    if need or idle:
                        if need:
                            drive.advance(min(need, room), split=False)
                        else:
                            drive.advance(min(room, max(1, rate // 8)))
                        for s in services:  # answer what the ticks finished, then wait again
                            after = getattr(s, "after_ticks", None)
                            if after is not None and not idle:
                                after()
                            else:
                                s.service(0.0)
                    else:
                        if not waiting_said and end_tick is None:
                            waiting_said = True
                            runtime.log(f"fast clock at t = {runtime.time():.3f} s: waiting "
                                        "for clients; simulated time advances only as they "
                                        "ask (with --duration it runs freely while none is "
                                        "connected)")
                        for i, s in enumerate(services):  # wait for clients (one blocking wait)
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
    return drive.result(runtime.tick - start_tick, wall, flag.reason)


class _ClientsDone:
    """``--until-done``: true once a client has spoken and no client is connected any more."""

    __slots__ = ("clients", "engaged", "seen")

    def __init__(self, clients: Callable[[], int] | None,
                 engaged: Callable[[], int] | None) -> None:
        if clients is None:
            raise ValueError("until_done needs the ports' client count")
        self.clients = clients
        self.engaged = engaged or clients
        self.seen = False

    def done(self, runtime: LoopStation) -> bool:
        if self.clients():
            if not self.seen and self.engaged():
                self.seen = True
            return False
        return self.seen and not runtime.pending_ticks()


def _free_run_text(idle: bool, now: float, duration: float | None) -> str:
    if idle:
        return (f"fast clock at t = {now:.3f} s: no client connected; simulated time runs "
                f"freely to the end of --duration {duration:g} s (the channels hold their "
                "command)")
    return (f"fast clock at t = {now:.3f} s: a client is connected; simulated time advances "
            "as it asks")


def run_realtime(
    runtime: LoopStation,
    duration: float | None,
    strategy: str = "sleep-spin",
    services: Sequence[Service] = (),
    status: StatusLine | None = None,
    *,
    watch: GrowthWatch | None = None,
    stop: threading.Event | None = None,
    turn: AbstractContextManager | None = None,
    clients: Callable[[], int] | None = None,
    until_done: bool = False,
    engaged: Callable[[], int] | None = None,
) -> RunResult:
    """Pace ticks by the wall clock with absolute deadlines; service ports between ticks.

    ``stop``, ``turn``, ``clients``, ``until_done`` and ``engaged`` as for ``run_fast``; the
    wait for a deadline is outside the turn.  The scheduling configured for this process
    (vcontroller.loop.realtime) is engaged in this thread as the clock starts (after tick 0,
    which is not paced) and undone at the end; RealtimeRefused when a required part of it is
    refused.
    """
    done_watch = _ClientsDone(clients, engaged) if until_done else None
    flag = _StopFlag()
    previous = _install_stop_handlers(flag)
    clock = RealtimeClock(runtime.system_rate, strategy)
    rate = runtime.system_rate
    start_tick = runtime.tick
    end = None if duration is None else round(duration * rate)
    drive = _Driver(runtime, watch)
    advance = drive.advance
    gc.collect()
    gc.freeze()
    # Tick 0 runs first and the schedule starts after it: a script's load-time work (a matrix
    # exponential computed on its first tick, say) must not count as a late tick.
    turn = turn if turn is not None else contextlib.nullcontext()
    with turn:
        advance(1)
    done = 1
    clock.start()
    wait, add = clock.wait, clock.stats.add
    add(0)  # tick 0 starts the schedule: on time by definition
    period = clock.period_ns

    def deadline(k: int) -> int:
        return clock.deadline(k - 1)

    t0 = time.perf_counter()
    try:
        while not flag.stopped(stop):
            if end is not None and done >= end:
                flag.reason = "duration"
                break
            if done_watch is not None and done_watch.done(runtime):
                flag.reason = "clients done"
                break
            due_at = deadline(done)
            now = wait(due_at)
            late = now - due_at
            due = 1 + late // period if late >= period else 1  # catch up, keep the schedule
            if end is not None:
                due = min(due, end - done)
            for j in range(due):
                add(late - j * period)
            with turn:
                for s in services:
                    s.service(0.0)
                advance(due)
            done += due
            if status is not None:
                status.maybe(now, clock)
    finally:
        for sig, handler in previous:
            signal.signal(sig, handler)
        gc.unfreeze()
        realtime.release()
        if status is not None:
            status.done()
    wall = time.perf_counter() - t0
    lat = clock.stats.summary()
    lat["strategy"] = strategy
    lat["system_rate"] = rate
    lat["scheduling"] = clock.scheduling
    return drive.result(runtime.tick - start_tick, wall, flag.reason, lat)
