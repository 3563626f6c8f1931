"""The loop stopped from another thread (``stop``) and its turns under a lock (``turn``): what
the Python API's ``Station.serve`` runs in its background thread (vcontroller/api.py)."""

from __future__ import annotations

import gc
import signal
import threading

import pytest
from loop_helpers import UNIAXIAL, runtime

from vcontroller.loop.runner import run_fast, run_realtime


@pytest.fixture
def process_state():
    before = (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM))
    assert gc.get_freeze_count() == 0
    yield
    assert (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)) == before
    assert gc.get_freeze_count() == 0


class Turns:
    """A ``turn``: a real lock, counting the turns; ``inside`` says whether one is open."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.entered = 0
        self.inside = False

    def __enter__(self) -> None:
        self.lock.acquire()
        self.entered += 1
        self.inside = True

    def __exit__(self, *exc: object) -> None:
        self.inside = False
        self.lock.release()


class Watched:
    """A service that notes whether every call came inside a turn, and sets ``stop`` after
    ``n`` calls (from another thread, as ``Server.stop`` does)."""

    def __init__(self, turns: Turns, stop: threading.Event, n: int) -> None:
        self.turns, self.stop, self.n = turns, stop, n
        self.calls = 0
        self.outside = 0

    def close(self) -> None:
        pass

    def service(self, timeout: float) -> None:
        self.calls += 1
        if not self.turns.inside:
            self.outside += 1
        if self.calls == self.n:
            threading.Thread(target=self.stop.set).start()


def test_a_stop_set_from_another_thread_ends_the_free_fast_run(process_state):
    rt = runtime(UNIAXIAL)
    stop = threading.Event()
    quit_ = threading.Event()

    def stopper() -> None:  # once the loop has run (a loaded machine may start it late)
        while rt.tick == 0 and not quit_.wait(0.01):
            pass
        stop.set()

    thread = threading.Thread(target=stopper, daemon=True)
    thread.start()
    try:
        res = run_fast(rt, None, stop=stop)  # no services, no duration: only stop ends it
    finally:
        quit_.set()
        thread.join(5.0)
    assert res.stopped_by == "stop"
    assert res.ticks == rt.tick > 0 and not res.station_fault


def test_a_stop_ends_the_fast_run_waiting_for_clients_and_each_turn_is_locked(process_state):
    rt = runtime(UNIAXIAL)
    stop, turns = threading.Event(), Turns()
    ports = Watched(turns, stop, 5)
    res = run_fast(rt, None, [ports], idle_timeout=0.01, stop=stop, turn=turns)
    assert res.stopped_by == "stop"
    assert ports.calls >= 5 and ports.outside == 0
    assert turns.entered >= ports.calls and not turns.inside


def test_a_stop_ends_the_realtime_run_and_the_waits_are_outside_the_turns(process_state):
    rt = runtime(UNIAXIAL)
    stop, turns = threading.Event(), Turns()
    ports = Watched(turns, stop, 20)
    res = run_realtime(rt, None, "sleep", [ports], stop=stop, turn=turns)
    assert res.stopped_by == "stop"
    assert res.ticks >= 20 and ports.outside == 0
    assert turns.entered == ports.calls + 1  # tick 0, then one turn per wait
    assert res.lateness is not None and res.lateness["ticks"] == res.ticks


def test_a_stop_set_before_the_run_runs_nothing(process_state):
    rt = runtime(UNIAXIAL)
    stop = threading.Event()
    stop.set()
    res = run_fast(rt, 1.0, stop=stop)
    assert (res.ticks, res.stopped_by) == (0, "stop")
