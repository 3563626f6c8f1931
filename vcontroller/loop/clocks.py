"""Pacing for the real-time clock: absolute deadlines, three waiting strategies, lateness stats.

``sleep`` lets the kernel wake the loop at the deadline (cheap, ~50-100 µs late on a VM);
``sleep-spin`` sleeps until a margin before the deadline and spins the rest (on time, about
40-60 % of a core); ``spin`` busy-waits (most precise on an idle core, 100 % of it).  Deadlines
are absolute (t0 + k·period), so a late tick never shifts the ones after it; ticks whose
deadline has passed run back to back to catch up and are counted late.  ``start`` engages the
scheduling this process was configured with (vcontroller.loop.realtime: SCHED_FIFO, a pinned
CPU, locked memory; nothing unless configured) in the thread that will wait, and under FIFO
the spin window is the shorter one its smaller sleep overshoot allows (docs/realtime.md).
"""

from __future__ import annotations

import ctypes
import time
from array import array

__all__ = ["SPIN_MARGIN_NS", "STRATEGIES", "Lateness", "RealtimeClock", "set_timer_slack"]

STRATEGIES = ("sleep", "sleep-spin", "spin")
SPIN_MARGIN_NS = 150_000
_HIST_BINS = 200_000  # 1 µs bins up to 200 ms; beyond that counts in the last bin


def set_timer_slack(ns: int = 1) -> bool:
    """PR_SET_TIMERSLACK: a 1 ns slack halves the sleep wake-up latency on Linux."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(29, ns, 0, 0, 0) == 0  # PR_SET_TIMERSLACK = 29
    except (OSError, AttributeError):
        return False


class Lateness:
    """Histogram of how late each tick started (µs bins) plus the late-tick count."""

    def __init__(self, period_ns: int):
        self.period_ns = period_ns
        self.hist = array("q", bytes(8 * _HIST_BINS))
        self.count = 0
        self.late = 0  # ticks that started a period or more after their deadline
        self.max_ns = 0

    def add(self, lateness_ns: int) -> None:
        if lateness_ns < 0:
            lateness_ns = 0
        b = lateness_ns // 1000
        self.hist[b if b < _HIST_BINS else _HIST_BINS - 1] += 1
        self.count += 1
        if lateness_ns >= self.period_ns:
            self.late += 1
        if lateness_ns > self.max_ns:
            self.max_ns = lateness_ns

    def percentile_us(self, q: float) -> float:
        if not self.count:
            return 0.0
        target = q * self.count
        seen = 0
        for b, n in enumerate(self.hist):
            seen += n
            if seen >= target:
                return float(b)
        return float(_HIST_BINS)

    def summary(self) -> dict:
        return {
            "ticks": self.count,
            "late_ticks": self.late,
            "late_fraction": self.late / self.count if self.count else 0.0,
            "lateness_p50_us": self.percentile_us(0.50),
            "lateness_p99_us": self.percentile_us(0.99),
            "lateness_max_us": round(self.max_ns / 1000, 1),
        }


class RealtimeClock:
    """Waits for absolute tick deadlines with the chosen strategy."""

    def __init__(self, rate: int, strategy: str = "sleep-spin"):
        if strategy not in STRATEGIES:
            raise ValueError(f"unknown strategy {strategy!r}; choose from {', '.join(STRATEGIES)}")
        self.rate = rate
        self.strategy = strategy
        self.period_ns = round(1e9 / rate)
        self.stats = Lateness(self.period_ns)
        self.t0 = 0
        self.margin_ns = SPIN_MARGIN_NS
        self.scheduling: dict | None = None  # what start() found in force
        if strategy != "spin":
            set_timer_slack(1)

    def start(self, now_ns: int | None = None) -> None:
        from vcontroller.loop.realtime import FIFO_SPIN_MARGIN_NS, SPIN_UNDER_FIFO, engage, say

        sched = engage()
        if sched.fifo and self.strategy == "spin":  # FIFO from outside: --rt-priority refuses it
            say(SPIN_UNDER_FIFO.format(policy=sched.policy))
        self.scheduling = sched.as_dict()
        self.margin_ns = FIFO_SPIN_MARGIN_NS if sched.fifo else SPIN_MARGIN_NS
        self.t0 = time.perf_counter_ns() if now_ns is None else now_ns

    def deadline(self, k: int) -> int:
        """Deadline of the k-th tick since start()."""
        return self.t0 + (k * 1_000_000_000) // self.rate

    def wait(self, deadline_ns: int) -> int:
        """Wait until deadline_ns; returns the time it returned (ns)."""
        clock = time.perf_counter_ns
        now = clock()
        if now >= deadline_ns:
            return now
        if self.strategy == "spin":
            while now < deadline_ns:
                now = clock()
            return now
        if self.strategy == "sleep":
            time.sleep((deadline_ns - now) / 1e9)
            return clock()
        # sleep-spin
        rest = deadline_ns - now - self.margin_ns
        if rest > 0:
            time.sleep(rest / 1e9)
        now = clock()
        while now < deadline_ns:
            now = clock()
        return now
