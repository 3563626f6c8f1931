"""An online detector of growing oscillations on the control channels' error.

A station can go unstable without tripping a limit for a long time: gains set too high make
the servo loop oscillate, and a hybrid model coupled to the station can self-excite (each
step's force feeding the next step's command).  ``GrowthWatch`` samples every control
channel's error signal (``"<channel> Error"``) about 100 times a second (once per model step
while a hybrid client drives the fast clock), between the loop's calls to
the tick function, never inside it; while no error has swung for ``quiet_after`` samples it
samples ``coarse`` times less often (each call of the tick function costs as much as a few
ticks, so a quiet station runs in longer chunks), and back at the full rate from the first
swing on.  It follows its swings with a hysteresis of
``floor_fraction`` of the active feedback's full-scale span (a zigzag: a swing ends when the
error retreats from its extreme by more than that).  A run of ``swings`` successive swings,
each ``factor`` times the one before, is a growing oscillation: it is logged once, and the
episode ends after as many swings that do not grow.  See docs/running.md.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

from vcontroller.station.control import StationControl

__all__ = ["WIDEST_SPAN", "GrowthWatch"]

# The widest feedback span the hysteresis is sized by, in system units: 10 m of stroke is
# more than any actuator has (a 2e-4 fraction of it, 2 mm, is far above sensor noise).
WIDEST_SPAN = 1.0e4


@dataclass(slots=True)
class _Channel:
    name: str
    signal: str
    unit: str
    floor: float
    direction: int = 0  # +1 rising, -1 falling, 0 not yet known
    extreme: float = math.nan  # the running extreme in ``direction``
    low: float = math.inf  # while the direction is unknown
    high: float = -math.inf
    pivot: float = 0.0  # the last confirmed extreme
    pivot_tick: int = 0
    last_swing: float = 0.0
    growing: int = 0  # successive swings each ``factor`` times the one before
    first_swing: float = 0.0
    first_tick: int = 0
    episode: bool = False
    calm: int = 0  # successive swings that did not grow, during an episode
    episodes: list[int] = field(default_factory=list)  # ticks at which one was logged


class GrowthWatch:
    """Log a line when a control channel's error oscillates with a growing amplitude."""

    def __init__(
        self,
        station: StationControl,
        log: Callable[[str], None],
        *,
        factor: float = 1.2,
        swings: int = 4,
        floor_fraction: float = 2e-4,
        stride: int | None = None,
        quiet_after: int = 16,
        coarse: int = 3,
    ) -> None:
        if stride is None:  # about 100 samples a second, an odd number of ticks apart, so a
            stride = max(1, round(station.system_rate / 100)) | 1  # tick-to-tick swing shows
        if factor <= 1.0 or swings < 2 or stride < 1 or coarse < 1 or coarse % 2 == 0:
            raise ValueError("factor > 1, swings >= 2, stride >= 1 and an odd coarse >= 1 "
                             "are needed")
        self.station = station
        self.log = log
        self.factor = factor
        self.swings = swings
        self.stride = stride
        self.step = stride  # ticks to the next sample: ``stride``, or ``coarse`` times it
        self.quiet_after = quiet_after
        self.coarse = coarse
        self._since_swing = 0  # samples since an error last swung (or set its direction)
        self.rate = station.system_rate
        info = {s.name: s for s in station.signals()}
        self.floor_fraction = floor_fraction
        self._info = info
        self.channels: list[_Channel] = []
        self._modes: list[str] = []
        for ch in station.channels():
            error = f"{ch.name} Error"
            floor = self._floor(ch)
            if error not in info or floor is None:
                continue  # no error signal, or no full scale to size the hysteresis by
            self.channels.append(_Channel(ch.name, error, info[error].unit, floor))
            self._modes.append(ch.active_mode)
        self._samples = 0
        names = [c.signal for c in self.channels]
        reader = getattr(station, "reader", None)
        self._read: Callable[[], list[float]] = (
            reader(names) if reader is not None else (lambda: station.read(names)))

    def _floor(self, ch) -> float | None:
        """The hysteresis for a channel's active mode: a fraction of its feedback's span, the
        span taken as at most ``WIDEST_SPAN`` (a full scale set wide only so that it never
        limits, as an ideal rig's ±1e15 mm, would otherwise hide every swing)."""
        feedback = next(m.feedback for m in ch.modes if m.name == ch.active_mode)
        fb = self._info.get(feedback)
        span = fb.fullscale_max - fb.fullscale_min if fb is not None else math.nan
        if not (math.isfinite(span) and span > 0):
            return None
        return self.floor_fraction * min(span, WIDEST_SPAN)

    def _check_modes(self) -> None:
        """A control mode change changes the error's unit: start that channel afresh."""
        by_name = {ch.name: ch for ch in self.station.channels()}
        for i, c in enumerate(self.channels):
            ch = by_name[c.name]
            if ch.active_mode != self._modes[i]:
                self._modes[i] = ch.active_mode
                floor = self._floor(ch)
                unit = self._info[c.signal].unit
                fresh = _Channel(c.name, c.signal, unit, floor if floor else c.floor)
                fresh.episodes = c.episodes
                self.channels[i] = fresh

    @property
    def episodes(self) -> int:
        """Growing oscillations logged so far, over every channel."""
        return sum(len(c.episodes) for c in self.channels)

    def sample(self, tick: int) -> None:
        """Take one sample of every channel's error (called every ``stride`` ticks)."""
        self._samples += 1
        if self._samples % 128 == 0:  # about every second
            self._check_modes()
        for c, v in zip(self.channels, self._read(), strict=True):
            if v != v:
                continue
            h = c.floor
            if c.direction > 0:
                if v > c.extreme:
                    c.extreme = v
                elif c.extreme - v >= h:
                    self._swing(c, c.extreme - c.pivot, tick)
                    c.pivot, c.direction, c.extreme = c.extreme, -1, v
            elif c.direction < 0:
                if v < c.extreme:
                    c.extreme = v
                elif v - c.extreme >= h:
                    self._swing(c, c.pivot - c.extreme, tick)
                    c.pivot, c.direction, c.extreme = c.extreme, 1, v
            else:
                c.low = min(c.low, v)
                c.high = max(c.high, v)
                if c.high - v >= h:
                    c.pivot, c.direction, c.extreme, c.pivot_tick = c.high, -1, v, tick
                elif v - c.low >= h:
                    c.pivot, c.direction, c.extreme, c.pivot_tick = c.low, 1, v, tick
                else:
                    continue
                self._since_swing = 0
        self._since_swing += 1
        self.step = (self.stride if self._since_swing <= self.quiet_after
                     else self.stride * self.coarse)

    def _swing(self, c: _Channel, swing: float, tick: int) -> None:
        self._since_swing = 0
        grew = c.last_swing > 0.0 and swing >= self.factor * c.last_swing
        if grew:
            if c.growing == 0:
                c.first_swing, c.first_tick = c.last_swing, c.pivot_tick
            c.growing += 1
            c.calm = 0
        else:
            c.growing = 0
            if c.episode:
                c.calm += 1
                if c.calm >= self.swings:
                    c.episode = False
        c.last_swing = swing
        c.pivot_tick = tick
        if c.growing >= self.swings and not c.episode:
            c.episode = True
            c.calm = 0
            c.episodes.append(tick)
            seconds = (tick - c.first_tick) / self.rate
            freq = f", about {c.growing / (2 * seconds):.3g} Hz" if seconds > 0 else ""
            self.log(f'control channel "{c.name}": oscillation growing: "{c.signal}" swings '
                     f"{c.first_swing:.3g} -> {swing:.3g} {c.unit} peak to peak over "
                     f"{c.growing} swings ({seconds:.2f} s{freq}) at t = {tick / self.rate:.3f}"
                     " s; the loop may be unstable (its gains, or a model against the station)")
