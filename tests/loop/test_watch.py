"""The growth watch on a real station: stations/uniaxial.toml with its displacement gain far
too high oscillates at about 16 Hz with a growing amplitude (until the valve saturates), and
the watch says so once; with its own gain, or a sweep of stable gains, it says nothing."""

from __future__ import annotations

import pytest
from loop_helpers import ROOT, UNIAXIAL, runtime

from vcontroller.loop.runner import run_fast, run_realtime
from vcontroller.loop.watch import GrowthWatch

P = "channels[0].modes[0].P"


def growing(log) -> list[str]:
    return log.having("oscillation growing")


D = "channels[0].modes[0].D"


@pytest.mark.parametrize("gain", [4.5, 6.0, 15.0])
def test_a_gain_far_too_high_logs_one_growing_oscillation(gain):
    # P alone (with the shipped tune's rate gain the loop at P = 6 swings out past the error
    # detector at once, a program hold before four swings are seen): unstable above about
    # 2.5 V/mm (the P = 1.5 loop's gain margin is 4.4 dB, docs/tuning.md)
    rt = runtime(UNIAXIAL, [f"{P}={gain}", f"{D}=0.0"])
    watch = GrowthWatch(rt, rt.log)
    res = run_fast(rt, 5.0, watch=watch)
    (line,) = growing(rt.log)  # once per episode: the saturated oscillation goes on
    assert line.startswith('control channel "Ch 1": oscillation growing: "Ch 1 Error" swings')
    assert "mm peak to peak over 4 swings" in line and "may be unstable" in line
    assert res.oscillations == 1 == watch.episodes


@pytest.mark.parametrize("gain", [0.5, 1.0, 1.5, 2.0])
def test_a_stable_loop_logs_nothing(gain):
    rt = runtime(UNIAXIAL, [f"{P}={gain}"])
    res = run_fast(rt, 20.0, watch=GrowthWatch(rt, rt.log))
    assert growing(rt.log) == [] and res.oscillations == 0


def test_the_watch_runs_between_ticks_of_the_realtime_clock_too():
    rt = runtime(UNIAXIAL, [f"{P}=15"])
    res = run_realtime(rt, 0.6, "sleep", watch=GrowthWatch(rt, rt.log))
    assert res.ticks == round(0.6 * 1024)
    assert len(growing(rt.log)) == 1


def test_the_watch_is_sized_by_the_station():
    rt = runtime(UNIAXIAL)
    watch = GrowthWatch(rt, rt.log)
    (ch,) = watch.channels
    assert (ch.name, ch.signal, ch.unit) == ("Ch 1", "Ch 1 Error", "mm")
    assert ch.floor == pytest.approx(2e-4 * 500.0)  # of the LVDT's +-250 mm
    assert watch.stride % 2 == 1 and watch.stride == 11  # about 100 samples a second
    with pytest.raises(ValueError):
        GrowthWatch(rt, rt.log, factor=1.0)


def test_a_control_mode_change_starts_the_channel_afresh():
    rt = runtime(UNIAXIAL)
    watch = GrowthWatch(rt, rt.log)
    run_fast(rt, 2.0, watch=watch)
    before = watch.channels[0]
    assert before.direction != 0  # following the displacement error's swings
    rt.set_control_mode("Ch 1", "Force")
    run_fast(rt, 2.0, watch=watch)
    (after,) = watch.channels
    assert after is not before
    assert after.floor == pytest.approx(2e-4 * 1000.0)  # of the load cell's +-500 kN
    assert growing(rt.log) == []


def test_a_quiet_station_is_sampled_coarsely_and_a_swing_restores_the_full_rate():
    """While no error swings the loop runs the tick function in chunks of 3 strides; the
    oscillation of a gain far too high is followed at the full rate, and still logged."""
    rt = runtime(ROOT / "stations" / "rths-benchmark-2020.toml")
    watch = GrowthWatch(rt, rt.log)
    assert watch.step == watch.stride  # at the full rate until it knows the station is quiet
    run_fast(rt, 2.0, watch=watch)
    assert watch.step == 3 * watch.stride and watch.step % 2 == 1  # odd, as the stride
    rt = runtime(UNIAXIAL, [f"{P}=15"])
    watch = GrowthWatch(rt, rt.log)
    run_fast(rt, 2.0, watch=watch)
    assert watch.step == watch.stride
    assert len(growing(rt.log)) == 1
    with pytest.raises(ValueError):
        GrowthWatch(rt, rt.log, coarse=2)
