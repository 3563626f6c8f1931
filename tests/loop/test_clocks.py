"""The real-time clock's arithmetic and waits, and its lateness statistics (no speed claims:
a wait may return late on a loaded machine, never early)."""

from __future__ import annotations

import time

import pytest

from vcontroller.loop.clocks import STRATEGIES, Lateness, RealtimeClock


def test_deadlines_are_absolute_and_do_not_drift():
    clock = RealtimeClock(1024, "spin")
    clock.start(now_ns=5_000)
    assert clock.period_ns == round(1e9 / 1024)
    assert clock.deadline(0) == 5_000
    assert clock.deadline(1) == 5_000 + 1_000_000_000 // 1024
    # k periods of a rounded period would drift by k * 0.25 ns; the schedule never does
    assert clock.deadline(1024) == 5_000 + 1_000_000_000
    assert clock.deadline(1024 * 3600) == 5_000 + 3600 * 1_000_000_000


def test_an_unknown_strategy_is_refused_with_the_choices():
    with pytest.raises(ValueError, match="sleep, sleep-spin, spin"):
        RealtimeClock(1000, "busy")


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_a_wait_never_returns_before_its_deadline(strategy):
    clock = RealtimeClock(1000, strategy)
    clock.start()
    for k in (1, 2, 5):
        due = clock.deadline(k)
        returned = clock.wait(due)
        assert returned >= due
        assert time.perf_counter_ns() >= due
    # a deadline already passed returns at once, with the time it returned
    past = clock.deadline(0)
    assert clock.wait(past) >= past


def test_lateness_counts_late_ticks_and_its_percentiles():
    lat = Lateness(period_ns=1_000_000)  # 1 ms
    for ns in (-50, 0, 10_000, 20_000, 999_999, 1_000_000, 3_500_000, 10**12):
        lat.add(ns)
    s = lat.summary()
    assert s["ticks"] == 8
    assert s["late_ticks"] == 3  # a period or more after the deadline
    assert s["late_fraction"] == 3 / 8
    assert s["lateness_p50_us"] == 20.0  # the 4th of 8 in 1 us bins
    assert s["lateness_max_us"] == 10**9  # the max is kept exactly, past the last bin
    assert lat.percentile_us(1.0) == float(len(lat.hist) - 1)  # beyond: in the last bin
    assert Lateness(1000).summary()["late_fraction"] == 0.0
