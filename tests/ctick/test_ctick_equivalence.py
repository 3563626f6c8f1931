"""The compiled tick against the Python tick, tick by tick, on every shipped station.

Both runtimes get the same operations (HSM, ramps, limit changes, NaN offsets and states,
interlock resets) and run the same ticks in calls of 1, a few and many ticks; after every call
the whole state list, the recorded rows (bytes), the faults and interlocks must be identical.
"""

from __future__ import annotations

import math

import pytest
from ctick_helpers import STATIONS, Lockstep, first_channel_feedback

from vcontroller.station import layout as L

SHIPPED = sorted(p.stem for p in STATIONS.glob("*.toml"))


def exercise(ls: Lockstep) -> None:
    """Ramps, a limit trip, INVALID feedback, a calculation fault, a reset, more ramps."""
    py = ls.py
    ls.both("request_hsm", "high")
    ls.run(200, 1)
    ls.run(600, 37)
    ch, _fb, lo, hi = first_channel_feedback(py)
    ls.both("ramp", {ch: 0.3 * hi}, 0.1)
    ls.run(300, 1)
    ls.run(1024)
    # a limit just below where a signal is now: it trips on the next tick
    for lim in py.cfg.limits:
        if lim.upper is not None:
            v = py.value(lim.signal)
            low = lim.lower if lim.lower is not None else -math.inf
            if math.isfinite(v) and v - 1e-3 * (abs(v) + 1.0) > low:
                ls.both("set_limit", lim.signal, "upper", v - 1e-3 * (abs(v) + 1.0))
                break
    ls.run(50, 1)
    ls.both("reset_interlocks")
    ls.both("request_hsm", "high")
    ls.run(400, 64)
    # a calculation fault: NaN into the first state of each calculation
    for u in py.program.units:
        for ident in py.program.layout:
            if ident.startswith(u.prefix + "v") and isinstance(py.get(ident), float):
                ls.set(ident, math.nan)
                break
    ls.run(20, 1)
    # INVALID feedback: a NaN sensor offset
    offsets = [i for i in py.program.layout if i.startswith("x") and i.endswith("_off")]
    if offsets:
        ls.set(offsets[0], math.nan)
        ls.run(20, 1)
        ls.set(offsets[0], 0.0)
    ls.both("reset_interlocks")
    ls.both("request_hsm", "high")
    ls.both("ramp", {ch: 0.2 * lo}, 0.05)
    ls.run(700, 100)


@pytest.mark.parametrize("station", SHIPPED)
def test_engines_agree_on_a_shipped_station(station):
    ls = Lockstep(STATIONS / f"{station}.toml")
    exercise(ls)
    assert ls.ticks > 3000
    assert ls.deopts > 0  # events went through the Python tick
    text = "\n".join(ls.messages["py"])
    assert "HSM" in text


@pytest.mark.parametrize("shape", ["sine", "triangle", "square"])
def test_engines_agree_on_cyclic_commands(shape):
    ls = Lockstep(STATIONS / "ideal.toml", [
        "channels[0].command.type=cyclic", f"channels[0].command.shape={shape}",
        "channels[0].command.amplitude=2.5", "channels[0].command.frequency=7.0",
        "channels[0].command.cycles=3", "record.decimation=3"])
    ls.run(1, 1)
    ls.run(700, 1)
    ls.run(2000, 333)
    assert ls.py.get("c0_src") == L.SRC_HOLD  # the three cycles ended


@pytest.mark.parametrize("kind", ["segments", "profile"])
def test_engines_agree_on_table_commands(kind):
    pts = "[[1.0, 0.2], [-2.0, 0.3], [0.5, 0.1]]" if kind == "segments" else \
        "[[0.0, 0.0], [0.2, 3.0], [0.5, -1.0], [0.9, 0.0]]"
    ls = Lockstep(STATIONS / "uniaxial.toml", [
        f"channels[0].command.type={kind}",
        f"channels[0].command.{'segments' if kind == 'segments' else 'points'}={pts}"])
    ls.both("request_hsm", "high")
    ls.run(500, 1)
    ls.run(1200, 250)
    assert ls.py.get("c0_src") == L.SRC_HOLD


def test_engines_agree_with_recording_off():
    ls = Lockstep(STATIONS / "rths-benchmark-2020.toml", record=False)
    exercise(ls)
