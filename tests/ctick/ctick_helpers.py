"""Two runtimes of one station, one per tick engine, driven in lockstep and compared.

``pair`` builds the station twice (VCONTROLLER_TICK=python, then =compiled); ``Lockstep``
applies every operation to both and, after each ``run``, compares the whole state list slot by
slot (floats with ==, NaN where NaN, arrays item by item), the recorded rows byte for byte,
the faults, interlock causes and trip counts.
"""

from __future__ import annotations

import math
import os
from contextlib import contextmanager
from pathlib import Path

from vcontroller.station import layout as L
from vcontroller.station.build import build_station
from vcontroller.station.config import load_station
from vcontroller.station.ctick import CompiledTick
from vcontroller.station.runtime import RecordingBuffer, StationRuntime

ROOT = Path(__file__).resolve().parents[2]
STATIONS = ROOT / "stations"


@contextmanager
def tick_env(value: str | None):
    old = os.environ.get("VCONTROLLER_TICK")
    if value is None:
        os.environ.pop("VCONTROLLER_TICK", None)
    else:
        os.environ["VCONTROLLER_TICK"] = value
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("VCONTROLLER_TICK", None)
        else:
            os.environ["VCONTROLLER_TICK"] = old


def make(path: Path | str, engine: str | None,
         overrides: list[str] | None = None) -> StationRuntime:
    lines: list[str] = []
    with tick_env(engine):
        rt = StationRuntime(build_station(load_station(path, overrides)), log=lines.append)
    rt.log_lines = lines  # type: ignore[attr-defined]
    return rt


def same(a, b) -> bool:
    """Python == on numbers, NaN equal to NaN, sequences item by item."""
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return type(a) is type(b) and a == b if isinstance(a, (bool, int, float)) else a is b or a == b


class Lockstep:
    """A python-tick runtime and a compiled-tick runtime of one station, kept side by side."""

    def __init__(self, path: Path | str, overrides: list[str] | None = None, record: bool = True):
        self.py = make(path, "python", overrides)
        self.c = make(path, "compiled", overrides)
        assert not isinstance(self.py.fn, CompiledTick)
        assert isinstance(self.c.fn, CompiledTick)
        self.rows: dict[str, list[bytes]] = {"py": [], "c": []}
        self.ticks = 0
        self.messages: dict[str, list[str]] = {"py": [], "c": []}
        self.py.add_listener(self.messages["py"].append)
        self.c.add_listener(self.messages["c"].append)
        if record:
            for key, rt in (("py", self.py), ("c", self.c)):
                cols = 1 + len(rt.program.recorded)
                sink = (lambda rows: lambda view, n: rows.append(bytes(view)))(self.rows[key])
                rt.attach_recording(RecordingBuffer(cols, 300, sink))

    def both(self, op: str, *args, **kwargs) -> None:
        """Apply runtime operation ``op`` to both; both must succeed or fail alike."""
        results = []
        for rt in (self.py, self.c):
            try:
                results.append(("ok", getattr(rt, op)(*args, **kwargs)))
            except Exception as exc:
                results.append(("error", str(exc)))
        assert results[0] == results[1], (op, results)

    def set(self, ident: str, value) -> None:
        self.py.set(ident, value)
        self.c.set(ident, value)

    def run(self, n: int, step: int | None = None) -> None:
        """n ticks on both in calls of ``step`` ticks, comparing after every call."""
        step = step or n
        done = 0
        while done < n:
            m = min(step, n - done)
            self.py.run(m)
            self.c.run(m)
            done += m
            self.ticks += m
            self.compare()

    def compare(self) -> None:
        py, c = self.py, self.c
        assert py.tick == c.tick
        layout = py.program.layout
        for i, (a, b) in enumerate(zip(py.S, c.S, strict=True)):
            assert same(a, b), f"tick {py.tick}: S[{i}] {layout[i]}: python {a!r}, compiled {b!r}"
        assert [(f.unit, f.tick, f.message) for f in py.faults] == \
            [(f.unit, f.tick, f.message) for f in c.faults]
        assert py.interlocks() == c.interlocks()
        assert py.trip_count == c.trip_count
        assert self.messages["py"] == self.messages["c"]
        for rt in (py, c):
            if rt.recording is not None:
                rt.recording.flush()
        assert b"".join(self.rows["py"]) == b"".join(self.rows["c"]), f"rows by tick {py.tick}"

    @property
    def deopts(self) -> int:
        return self.c.fn.deopts


def first_channel_feedback(rt: StationRuntime) -> tuple[str, str, float, float]:
    ch = rt.program.channels[0]
    mode = ch.cfg.modes[rt.S[rt.ix[ch.prefix + L.CH_MODE]]]
    lo, hi = rt.full_scale(mode.feedback)
    return ch.cfg.name, mode.feedback, lo, hi
