"""A running station: its state, its ticks, and the StationControl operations ports use.

``StationRuntime.run(n)`` advances n ticks through the generated tick function, handling the
events a tick reports (calculation faults, limit trips, INVALID feedback, hydraulics reaching
their pressure) and handing full recording blocks to the recorder.  Every operation from a
port or the console writes the state list between ticks; the next tick sees it.
"""

from __future__ import annotations

import math
import struct
import time as _time
import traceback
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from operator import itemgetter

from vcontroller.log import log_stderr
from vcontroller.station import layout as L
from vcontroller.station.codegen import StationProgram
from vcontroller.station.compensator import COMP_FIRST
from vcontroller.station.control import (
    ChannelInfo,
    LimitInfo,
    ModeInfo,
    SignalInfo,
    StationError,
)
from vcontroller.station.ctick import select_tick
from vcontroller.station.layout import (
    EV_FAULT,
    EV_HSM,
    EV_INVALID,
    EV_LIMIT,
    HOLD,
    RUN,
    SRC_HOLD,
    SRC_RAMP,
    STOP,
)

__all__ = [
    "INVALID_FEEDBACK_MESSAGE",
    "LARGEST",
    "MAX_TICKS",
    "FaultRecord",
    "RecordingBuffer",
    "StationRuntime",
    "wall_clock",
]

INVALID_FEEDBACK_MESSAGE = ("Cannot turn on hydraulic power because one or more of the control "
                            "channels has an INVALID active feedback.")

# The largest magnitude a port or the console may set where a signal has no full scale (and of
# a gain): the full scale stations/ideal.toml gives its signals, far beyond any test and small
# enough that gain x error in the tick cannot overflow to inf (and inf - inf to NaN).
LARGEST = 1e15
_STATE_NAMES = {RUN: "run", HOLD: "hold", STOP: "stop"}
# The longest ramp or setpoint change, in ticks: a double counts ticks exactly up to 2**53.
MAX_TICKS = float(2**53)


@dataclass(slots=True)
class FaultRecord:
    unit: str
    tick: int
    message: str


def _number(value, what: str) -> float:
    """``value`` as a finite float, or StationError naming ``what``."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise StationError(f"{what} must be a number, not {value!r}") from None
    if not math.isfinite(v):
        raise StationError(f"{what} must be a finite number (got {v!r})")
    return v


def _in_range(value, what: str, lo: float, hi: float, scale: str) -> float:
    """A finite ``value`` within [lo, hi] (``scale`` says whose range that is)."""
    v = _number(value, what)
    if not lo <= v <= hi:
        raise StationError(f"{what} {v:g} is beyond {scale} [{lo:g}, {hi:g}]")
    return v


def _duration(value, what: str, rate: float) -> float:
    """A time in s that is finite, not negative, and at most MAX_TICKS ticks long."""
    t = _number(value, what)
    if t < 0:
        raise StationError(f"{what} must not be negative (got {t:g} s)")
    if t * rate > MAX_TICKS:
        raise StationError(f"{what} {t:g} s is too long (at most {MAX_TICKS / rate:g} s, "
                           f"{MAX_TICKS:g} ticks)")
    return t


class RecordingBuffer:
    """Preallocated rows the tick function packs recorded signals into (no per-tick objects)."""

    def __init__(self, columns: int, rows: int, sink: Callable[[memoryview, int], None]):
        self.columns = columns
        self.rows = rows
        self.row_bytes = 8 * columns
        self.buffer = bytearray(self.row_bytes * rows)
        self.pack = struct.Struct(f"<{columns}d").pack_into
        self.offset = 0
        self.sink = sink  # called with (bytes view, number of rows)

    @property
    def free_rows(self) -> int:
        return self.rows - self.offset // self.row_bytes

    def flush(self) -> None:
        if self.offset:
            self.sink(memoryview(self.buffer)[: self.offset], self.offset // self.row_bytes)
            self.offset = 0


class StationRuntime:
    """One station instance; implements vcontroller.station.control.StationControl."""

    def __init__(self, program: StationProgram, log: Callable[[str], None] | None = None):
        self.program = program
        self.cfg = program.cfg
        self.name = program.cfg.name
        self.system_rate = program.cfg.system_rate
        self.log = log or log_stderr
        # the tick: compiled to C where it can be (docs/running.md, "Compiled tick")
        self.fn = select_tick(program, program.make_function(), self.log)
        self.ix = program.index()
        self.S: list = [list(v) if isinstance(v, list) else v for v in program.initial]
        self.tick = 0
        self.every = max(1, self.cfg.record.decimation)
        self.recording: RecordingBuffer | None = None
        self.faults: list[FaultRecord] = []
        self._causes: list[str] = []  # why the interlock is latched
        self._events: list = []
        self._ramp_seq = 0
        self._ramps: dict[int, list[int]] = {}
        self._channel = {c.cfg.name: c for c in program.channels}
        self._signal_ident = {n: s.ident for n, s in program.signals.items()}
        self._units = {u.index: u for u in program.units}
        self.trip_count = 0
        # S indices of each channel's ramp fields: ramp() is on every hybrid trial's path
        self._ramp_ix = {c.cfg.name: tuple(self.ix[c.prefix + f] for f in L.RAMP_SLOTS)
                         for c in program.channels}
        self._ramp_end = -1  # tick by which every ramp started so far is done (if running)
        self._sp_end = -1  # tick by which every setpoint change has arrived
        self._daq_tick = -1  # no ramp is done before this tick (hold_replies)
        self._h_ix = tuple(self.ix[k] for k in L.HSM_SLOTS)
        self._state_ix = self.ix[L.PROGRAM_STATE]
        # per channel: the S index of its active mode, and each mode's feedback full scale (the
        # range a command in that mode may ask for)
        self._mode_ix = {c.cfg.name: self.ix[c.prefix + L.CH_MODE] for c in program.channels}
        self._command_range = {c.cfg.name: tuple(self.full_scale(m.feedback) for m in c.cfg.modes)
                               for c in program.channels}
        # per channel in one look-up for ramp(): (ramp fields, mode index, command ranges)
        self._ramp_info = {name: (ix, self._mode_ix[name], self._command_range[name])
                           for name, ix in self._ramp_ix.items()}
        self._listeners: list[Callable[[str], None]] = []
        self._max_ramp_time = MAX_TICKS / self.system_rate
        self._last_ramp = (math.nan, 1.0)  # (ramp time, its ticks) of the last ramp()

    # ----- state access
    def get(self, ident: str):
        return self.S[self.ix[ident]]

    def set(self, ident: str, value) -> None:
        self.S[self.ix[ident]] = value

    def value(self, signal: str) -> float:
        ident = self._signal_ident.get(signal)
        if ident is None:
            raise StationError(f'no signal "{signal}"')
        return self.S[self.ix[ident]]

    def full_scale(self, signal: str) -> tuple[float, float]:
        """The range a port or the console may set a value of ``signal`` in: its full scale,
        or +-LARGEST where it has none."""
        sig = self.program.signals.get(signal)
        lo, hi = (sig.min, sig.max) if sig is not None else (-math.inf, math.inf)
        return (lo if math.isfinite(lo) else -LARGEST, hi if math.isfinite(hi) else LARGEST)

    # ----- events for the console (and any other listener)
    def add_listener(self, listener: Callable[[str], None]) -> None:
        """Call ``listener(message)`` on each station event: limit trips, interlocks, HSM
        changes, calculation faults, and what ports report through ``notify``."""
        self._listeners.append(listener)

    def remove_listener(self, listener: Callable[[str], None]) -> None:
        if listener in self._listeners:
            self._listeners.remove(listener)

    def notify(self, message: str) -> None:
        """Tell every listener about an event (e.g. a port's "client connected").  A listener
        that raises is dropped with a log line: it must not stop the station."""
        for listener in list(self._listeners):
            try:
                listener(message)
            except Exception as exc:
                self.remove_listener(listener)
                self.log(f"event listener {listener!r} failed and was removed: {exc!r}")

    # ----- running
    def attach_recording(self, buffer: RecordingBuffer) -> None:
        self.recording = buffer
        self.set(L.RECORDING, True)

    def run(self, n: int) -> None:
        """Advance n ticks (the caller paces them for real time)."""
        rec = self.recording
        while n > 0:
            step = n
            if rec is not None:
                if rec.free_rows == 0:
                    rec.flush()
                # rows produced by `step` ticks from self.tick is at most ceil(step / every)
                step = min(step, rec.free_rows * self.every)
                step = max(1, step)
                k, off = self.fn(self.S, self.tick, step, rec.buffer, rec.offset, self.every,
                                 rec.pack, self._events)
                rec.offset = off
            else:
                k, _ = self.fn(self.S, self.tick, step, None, 0, self.every, None, self._events)
            n -= k - self.tick
            self.tick = k
            if self._events:
                self._handle_events()

    def _handle_events(self) -> None:
        events, self._events = self._events, []
        for kind, index, what, tick in events:
            when = f"tick {tick} (t = {tick / self.system_rate:.6f} s)"
            if kind == EV_FAULT:
                u = self._units[index]
                msg = self._fault_message(u, what)
                self.faults.append(FaultRecord(u.name, tick, msg))
                text = (f"{msg} at {when}; calculated signal \"{u.name}\" stopped, its outputs "
                        f"are INVALID: {', '.join(u.writes)}")
            elif kind == EV_LIMIT:
                lim = self.cfg.limits[index]
                side = "upper" if what > 0 else "lower"
                action = lim.upper_action if what > 0 else lim.lower_action
                bound = self.get(L.limit_prefix(index) + (L.LIMIT_UPPER if what > 0
                                                            else L.LIMIT_LOWER))  # as set now
                self.trip_count += 1
                cause = (f'limit {lim.key}: "{lim.signal}" crossed its {side} limit {bound:g} '
                         f"-> {action}")
                if action == "interlock":
                    self._causes.append(cause)
                text = f"{cause} at {when}"
                if action in ("interlock", "station power off"):  # the HSM dropped with it
                    text += "; HSM off"
            elif kind == EV_INVALID:
                ch = self.program.channels[index]
                fb = self.active_feedback(ch.cfg.name)
                cause = f'control channel "{ch.cfg.name}": INVALID active feedback "{fb}"'
                self._causes.append(cause)
                text = f"interlock: {cause} at {when}; HSM off"
            elif kind == EV_HSM:
                text = f"HSM {self.hsm_state()} at {when}"
            else:  # pragma: no cover - the tick function reports only the kinds above
                continue
            self.log(text)
            if self._listeners:
                self.notify(text)

    def _fault_message(self, u, what) -> str:
        unit = u.result.unit
        if isinstance(what, int):
            site = unit.faults[what]
            return (f"{unit.filename}:{site.span.line}:{site.span.col}: run-time fault: "
                    f"{site.message}")
        # an exception from a helper: find the script line through the generated line
        line = None
        for frame, lineno in traceback.walk_tb(what.__traceback__):
            if frame.f_code.co_filename.startswith("<station"):
                line = lineno
        span = self._span_of_station_line(u, line)
        where = f"{unit.filename}:{span.line}:{span.col}" if span else unit.filename
        return f"{where}: run-time fault: {what}"

    def _span_of_station_line(self, u, lineno: int | None):
        # the generator kept which script span each generated line came from
        unit, span = self.program.line_spans.get(lineno, (None, None))
        return span if unit == u.index else None

    # ----- StationControl
    def time(self) -> float:
        return self.tick / self.system_rate

    def signals(self) -> Sequence[SignalInfo]:
        return [SignalInfo(s.name, s.dimension, s.unit, s.min, s.max)
                for s in self.program.signals.values() if not s.private]

    def read(self, names: Sequence[str]) -> list[float]:
        return [self.value(n) for n in names]

    def signal_status(self, name: str) -> str:
        sig = self.program.signals.get(name)
        if sig is None:
            raise StationError(f'no signal "{name}"')
        v = self.value(name)
        if v != v:
            return "invalid"
        for i, s in enumerate(self.cfg.sensors):
            if s.signal == name:
                lo, hi = s.range if s.range is not None else (sig.min, sig.max)
                raw = v + self.get(L.sensor_prefix(i) + L.SENSOR_OFFSET)
                if raw >= hi or raw <= lo:
                    return "saturated"
        if v > sig.max or v < sig.min:
            return "out of range"
        if sig.producer.startswith("calculated") and (v >= sig.max or v <= sig.min):
            return "saturated"
        return "ok"

    def channels(self) -> Sequence[ChannelInfo]:
        out = []
        for c in self.program.channels:
            modes = tuple(ModeInfo(m.name, m.feedback) for m in c.cfg.modes)
            active = c.cfg.modes[self.get(c.prefix + L.CH_MODE)].name
            out.append(ChannelInfo(c.cfg.name, modes, active))
        return out

    def channel(self, channel: str):
        """The built control channel named ``channel`` (its ``cfg``, prefix and index); a
        StationError names the station's channels when there is none of that name."""
        return self._ch(channel)

    def _ch(self, channel: str):
        c = self._channel.get(channel)
        if c is None:
            known = ", ".join(f'"{n}"' for n in self._channel)
            raise StationError(f'no control channel "{channel}" (channels: {known})')
        return c

    def active_feedback(self, channel: str) -> str:
        c = self._ch(channel)
        return c.cfg.modes[self.get(c.prefix + L.CH_MODE)].feedback

    def set_control_mode(self, channel: str, mode: str) -> None:
        c = self._ch(channel)
        names = [m.name for m in c.cfg.modes]
        if mode not in names:
            raise StationError(f'control channel "{channel}" has no control mode "{mode}" '
                               f"(modes: {', '.join(names)})")
        j = names.index(mode)
        if j == self.get(c.prefix + L.CH_MODE):
            return
        m = c.cfg.modes[j]
        p = c.prefix
        self.set(p + L.CH_MODE, j)
        for k in ("P", "I", "D", "F"):
            self.set(p + k, getattr(m, k))
        self.set(p + L.CH_OPEN_LOOP, m.open_loop)
        self.set(p + L.CH_OPEN_GAIN, m.gain)
        if p + COMP_FIRST in self.ix:  # a compensator starts again from the new command
            self.set(p + COMP_FIRST, True)
        self.set(p + L.CH_FILTERED, m.lowpass > 0)
        self.set(p + L.CH_ALPHA, 1.0 - math.exp(-2.0 * math.pi * m.lowpass / self.system_rate)
                 if m.lowpass > 0 else 1.0)
        # bumpless: the new mode starts commanding what it now measures
        fb = self.value(m.feedback)
        cmd_now = self.value(c.cfg.command_signal)
        self.set(p + L.CH_INTEGRAL, 0.0)
        self.set(p + L.CH_FIRST, True)
        self.set(p + L.CH_LOWPASS, 0.0)
        self.set(p + L.CH_SOURCE, SRC_HOLD)
        self.set(p + L.CH_PROGRAM, fb - self.get(p + L.CH_SETPOINT))
        self.log(f'control channel "{channel}": control mode {mode} (command {cmd_now:g} -> '
                 f"{fb:g}, its feedback)")

    def set_gains(self, channel: str, **gains: float) -> None:
        """Every gain is checked before any is changed: a refusal changes nothing."""
        c = self._ch(channel)
        new = {}
        for k, v in gains.items():
            if k not in ("P", "I", "D", "F"):
                raise StationError(f"unknown gain {k}; gains are P, I, D, F")
            new[k] = _in_range(v, f"gain {k}", -LARGEST, LARGEST, "the gains' range")
        for k, v in new.items():
            self.set(c.prefix + k, v)

    def hsm_state(self) -> str:
        p = self.get(L.HSM_PRESSURE)
        if p >= 1.0:
            return "high"
        if p >= self.cfg.hydraulics.low_pressure:
            return "low"
        return "off"

    def invalid_feedbacks(self) -> list[str]:
        bad = []
        for c in self.program.channels:
            fb = self.active_feedback(c.cfg.name)
            v = self.value(fb)
            if v != v:
                bad.append(f'{c.cfg.name}: "{fb}"')
        return bad

    def request_hsm(self, state: str) -> None:
        state = state.lower()
        if state not in ("off", "low", "high"):
            raise StationError(f'HSM state must be off, low or high, not "{state}"')
        if state == "off":
            self.set(L.HSM_GOAL, 0.0)
            self.set(L.HSM_STEP, math.inf)
            return
        if self.get(L.INTERLOCKED):
            raise StationError("Cannot turn on hydraulic power: the station is interlocked ("
                               + "; ".join(self._causes or ["interlock"]) + "). Reset first.")
        if self.invalid_feedbacks():
            raise StationError(INVALID_FEEDBACK_MESSAGE + " (" + ", ".join(
                self.invalid_feedbacks()) + ")")
        h = self.cfg.hydraulics
        low = h.low_pressure
        goal = 1.0 if state == "high" else low
        now = self.get(L.HSM_PRESSURE)
        self.set(L.HSM_NEXT, 0.0)
        if goal == now:
            self.set(L.HSM_GOAL, goal)
            return
        if h.turn_on_time <= 0 or goal < now:
            self.set(L.HSM_GOAL, goal)
            self.set(L.HSM_STEP, math.inf)
            return
        # off -> low and low -> high each take the turn-on time, as the HSM's two stages
        ticks = h.turn_on_time * self.system_rate
        if now < low:
            self.set(L.HSM_GOAL, low)
            self.set(L.HSM_STEP, low / ticks)
            if goal > low:
                self.set(L.HSM_NEXT, goal)
                self.set(L.HSM_NEXT_STEP, (1.0 - low) / ticks)
        else:
            self.set(L.HSM_GOAL, goal)
            self.set(L.HSM_STEP, (1.0 - low) / ticks)

    def trip_interlock(self, cause: str) -> None:
        """Latch the interlock from outside the tick (the specimen adapter link, between
        ticks): as a limit's "interlock" action does within it -- program stopped, HSM off,
        the command held -- with ``cause`` logged in one line and listed by ``interlocks``."""
        S, ix, sg = self.S, self.ix, self._signal_ident
        S[self._state_ix] = STOP
        for name in ("Run/Stop", "Hold", "HSM Pressure", "HSM On", "HSM High"):
            S[ix[sg[name]]] = 0.0
        for k in (L.HSM_PRESSURE, L.HSM_GOAL, L.HSM_NEXT):
            S[ix[k]] = 0.0
        S[ix[L.INTERLOCKED]] = True
        S[ix[sg["Interlock"]]] = 1.0
        self._causes.append(cause)
        text = f"interlock: {cause} at tick {self.tick} (t = {self.time():.6f} s); HSM off"
        self.log(text)
        self.notify(text)

    @property
    def ramps_started(self) -> int:
        """How many ramps ports have started (each hybrid trial is one)."""
        return self._ramp_seq

    def interlocks(self) -> list[str]:
        return list(self._causes) if self.get(L.INTERLOCKED) else []

    def reset_interlocks(self) -> list[str]:
        """Interlock Reset: restart stopped calculations, clear latches whose cause is gone.

        A calculation that faults again, or a feedback that stays INVALID, re-trips on the next
        tick, as on the 793.
        """
        for u in self.program.units:
            if not self.get(u.prefix + L.UNIT_ON):
                self.set(u.prefix + L.UNIT_ON, True)
                self.log(f'calculated signal "{u.name}" restarted by reset')
        remaining: list[str] = []
        blocking: list[str] = []  # limits whose action is an interlock and still beyond
        for i, lim in enumerate(self.cfg.limits):
            p = L.limit_prefix(i)
            v = self.value(lim.signal)
            up, lo = self.get(p + L.LIMIT_UPPER), self.get(p + L.LIMIT_LOWER)
            for side, action, beyond in (("u", lim.upper_action, v > up),
                                         ("l", lim.lower_action, v < lo)):
                tripped = p + (L.LIMIT_TRIPPED_UPPER if side == "u" else L.LIMIT_TRIPPED_LOWER)
                if not self.get(tripped):
                    continue
                if beyond:
                    text = (f'limit {lim.key}: "{lim.signal}" = {v:g} is still beyond its '
                            f"{'upper' if side == 'u' else 'lower'} limit ({action})")
                    remaining.append(text)
                    if action == "interlock":
                        blocking.append(text)
                else:
                    self.set(tripped, False)
        if self.get(L.INTERLOCKED):
            if not blocking:
                self.set(L.INTERLOCKED, False)
                self.set(self._signal_ident["Interlock"], 0.0)
                self._causes = []
                self.log("interlock reset: the station is no longer interlocked")
                self.notify("interlock reset: the station is no longer interlocked")
            else:
                self._causes = blocking
        return remaining

    def program_state(self) -> str:
        return _STATE_NAMES[self.S[self._state_ix]]  # asked on every hybrid trial

    def set_program_state(self, state: str) -> None:
        code = {"run": RUN, "hold": HOLD, "stop": STOP}.get(state)
        if code is None:
            raise StationError(f'program state must be run, hold or stop, not "{state}"')
        if code == RUN and self.get(L.INTERLOCKED):
            raise StationError("the station is interlocked; reset first")
        self.set(L.PROGRAM_STATE, code)
        if code == RUN:  # held ramps resume: they finish this many ticks from now
            self._ramp_end = self.tick + self.ticks_to_finish_ramps()
        self.set(self._signal_ident["Run/Stop"], 1.0 if code == RUN else 0.0)
        self.set(self._signal_ident["Hold"], 1.0 if code == HOLD else 0.0)

    def ramp(self, targets: Mapping[str, float], ramp_time: float) -> int:
        """Ramp each channel's command to its target over ramp_time (at least one tick).

        Every target must be finite and within its active mode's feedback full scale; a
        refusal changes nothing.  On every hybrid trial's path: one comparison per target.
        """
        if ramp_time == self._last_ramp[0]:  # a port ramps every trial over the same time
            n = self._last_ramp[1]
        else:
            if not 0.0 <= ramp_time <= self._max_ramp_time:
                _duration(ramp_time, "ramp time", self.system_rate)  # raises with the reason
            n = float(max(1, round(ramp_time * self.system_rate)))
            self._last_ramp = (ramp_time, n)
        S = self.S
        rid = self._ramp_seq + 1
        info = self._ramp_info
        plan = []  # every target checked before any is stored: a refusal changes nothing
        for name, target in targets.items():
            ch = info.get(name)
            if ch is None:
                self._ch(name)  # raises with the list of channels
            ix, mode_ix, ranges = ch
            target = float(target)
            lo, hi = ranges[S[mode_ix]]
            if not lo <= target <= hi:  # NaN and inf fail here too
                self.check_command(name, target, "ramp target")
            plan.append((ix, target))
        self._ramp_seq = rid
        for (prog, spt, r0, rt, rd, rn, ri, rid_ix, src, _done), target in plan:
            start = S[prog]
            goal = target - S[spt]
            S[r0] = start
            S[rt] = goal
            S[rd] = goal - start
            S[rn] = n
            S[ri] = 0.0
            S[rid_ix] = rid
            S[src] = SRC_RAMP
        self._ramps[rid] = [ix for ix, _ in plan]
        end = self.tick + int(n)
        if end > self._ramp_end:
            self._ramp_end = end
        return rid

    def ramp_done(self, ramp_id: int) -> bool:
        chans = self._ramps.get(ramp_id)
        if chans is None:
            return ramp_id <= self._ramp_seq and self.tick >= self._daq_tick
        S = self.S
        for ix in chans:
            if S[ix[L.R_ID]] == ramp_id and S[ix[L.R_DONE]] != ramp_id:  # running, not done
                return False
        del self._ramps[ramp_id]
        return self.tick >= self._daq_tick

    def hold_replies(self, ticks: int) -> None:
        """No ramp is done until ``ticks`` more ticks have run: the DAQ ticks of an adapter
        specimen (docs/methods/fe-adapter.md), whose forces, written between ticks, reach the
        signals computed from them (a load cell's) in them, before the replies read those."""
        self._daq_tick = self.tick + ticks

    def take_command(self, channel: str) -> None:
        """An external command source (a hybrid port) owns the channel: stop its generator,
        the command holds where it is until the first trial ramps it."""
        ix = self._ramp_ix.get(channel)
        if ix is None:
            self._ch(channel)
        self.S[ix[L.R_SOURCE]] = SRC_HOLD

    def reader(self, names: Sequence[str]) -> Callable[[], list[float]]:
        """A fast reader of fixed signals (for a port's replies): no lookups per call."""
        idx = [self.ix[self._signal_ident[n]] for n in names]
        S = self.S  # mutated in place by the tick function, never replaced
        if len(idx) < 2:  # itemgetter of one index gives the value, not a tuple
            return lambda: [S[i] for i in idx]
        get = itemgetter(*idx)  # one C call, not a Python loop: read on every reply
        return lambda: list(get(S))

    def ramping(self) -> bool:
        S = self.S
        return any(S[ix[L.R_SOURCE]] == SRC_RAMP for ix in self._ramp_ix.values())

    def ticks_to_finish_ramps(self) -> int:
        S = self.S
        left = 0
        for ix in self._ramp_ix.values():  # (prog, spt, r0, rt, rd, rn, ri, rid, src, rdone)
            if S[ix[L.R_SOURCE]] == SRC_RAMP:
                n = int(S[ix[L.R_TICKS]] - S[ix[L.R_ELAPSED]])
                if n > left:
                    left = n
        return left

    def pending_ticks(self) -> int:
        """Ticks the fast clock must run for what was asked to finish: ramps and setpoint
        changes (while the program runs) and hydraulics reaching their requested pressure."""
        n = 0
        S = self.S
        run, hp, hgoal, hstep, hnext, hnstep = self._h_ix
        if S[run] == RUN and self._ramp_end > self.tick:
            n = self.ticks_to_finish_ramps()  # exact: a hold may have paused them
            if n == 0:
                self._ramp_end = -1
        if self._sp_end > self.tick:  # a console setpoint is a demand too (it never holds)
            n = max(n, self._sp_end - self.tick)
        if self._daq_tick > self.tick:  # hold_replies
            n = max(n, self._daq_tick - self.tick)
        p, goal = S[hp], S[hgoal]
        if p < goal:
            step = S[hstep]
            n = max(n, 1 if step == math.inf else math.ceil((goal - p) / step))
            if S[hnext] > goal:  # the second stage of off -> high
                n += max(1, math.ceil((S[hnext] - goal) / S[hnstep]))
        elif p > goal:
            n = max(n, 1)
        return n

    def check_command(self, channel: str, value, what: str) -> float:
        """A command value for ``channel``: finite, within its active mode's feedback full
        scale (the 793 commands a control mode within its feedback's range); StationError
        naming ``what`` otherwise.  Ports check a trial with it before it becomes a target."""
        c = self._ch(channel)
        m = c.cfg.modes[self.S[self._mode_ix[channel]]]
        lo, hi = self._command_range[channel][self.S[self._mode_ix[channel]]]
        return _in_range(value, f'{what} for "{channel}"', lo, hi,
                         f'the full scale of "{m.feedback}" ({m.name} mode)')

    def command_parts(self, channel: str) -> tuple[float, float]:
        """(setpoint, program command) of a channel as of the last tick: its command is their
        sum, as on the 793 (a setpoint offsets whatever the program commands)."""
        p = self._ch(channel).prefix
        return self.get(p + L.CH_SETPOINT), self.get(p + L.CH_PROGRAM)

    def set_setpoint(self, channel: str, value: float, ramp_time: float = 0.0) -> None:
        """Move the setpoint to ``value`` over ``ramp_time`` s; the command is setpoint +
        program.  A refusal (not finite, beyond full scale, bad time) changes nothing."""
        c = self._ch(channel)
        p = c.prefix
        value = self.check_command(channel, value, "setpoint")
        ramp_time = _duration(ramp_time, "setpoint time", self.system_rate)
        delta = abs(value - self.get(p + L.CH_SETPOINT))
        step = math.inf if ramp_time <= 0 or delta == 0 else delta / (ramp_time *
                                                                      self.system_rate)
        self.set(p + L.CH_SETPOINT_STEP, step)
        self.set(p + L.CH_SETPOINT_TARGET, value)
        ticks = 1 if step == math.inf else math.ceil(delta / step) + 1
        self._sp_end = max(self._sp_end, self.tick + ticks)

    def auto_offset(self, signal: str) -> float:
        """Auto Offset: zero a conditioner's reading without moving its electrical zero.

        The offset is limited to half the conditioner's full-scale range, as on the 793, and
        shrinks the usable range on one side.  Returns the new offset.
        """
        for i, s in enumerate(self.cfg.sensors):
            if s.signal == signal:
                sig = self.program.signals[signal]
                lo, hi = s.range if s.range is not None else (sig.min, sig.max)
                offset = self.value(signal) + self.get(L.sensor_prefix(i) + L.SENSOR_OFFSET)
                limit = (hi - lo) / 4.0  # half of the half-span full scale
                if not math.isfinite(offset) or abs(offset) > limit:
                    raise StationError(f'auto offset of "{signal}" would be {offset:g}, beyond '
                                       f"half its full scale (+-{limit:g})")
                old = self.get(L.sensor_prefix(i) + L.SENSOR_OFFSET)
                self.set(L.sensor_prefix(i) + L.SENSOR_OFFSET, offset)
                # the reading changes now, not only at the next tick
                self.set(self._signal_ident[signal], self.value(signal) - (offset - old))
                self.log(f'auto offset "{signal}": offset {offset:g}')
                return offset
        raise StationError(f'"{signal}" is not a conditioned sensor signal; auto offset applies '
                           "to [[sensors]]")

    def set_offset(self, signal: str, offset: float) -> None:
        for i, s in enumerate(self.cfg.sensors):
            if s.signal == signal:
                sig = self.program.signals[signal]
                lo, hi = s.range if s.range is not None else (sig.min, sig.max)
                limit = (hi - lo) / 4.0
                offset = _number(offset, f'offset of "{signal}"')
                if not abs(offset) <= limit:
                    raise StationError(f"offset {offset:g} is beyond half the full scale of "
                                       f'"{signal}" (+-{limit:g})')
                self.set(L.sensor_prefix(i) + L.SENSOR_OFFSET, offset)
                return
        raise StationError(f'"{signal}" is not a conditioned sensor signal')

    def limits(self) -> Sequence[LimitInfo]:
        out = []
        for i, lim in enumerate(self.cfg.limits):
            p = L.limit_prefix(i)
            if lim.upper is not None:
                out.append(LimitInfo(lim.signal, "upper", self.get(p + L.LIMIT_UPPER),
                                     lim.upper_action, bool(self.get(p + L.LIMIT_ON)),
                                     bool(self.get(p + L.LIMIT_TRIPPED_UPPER))))
            if lim.lower is not None:
                out.append(LimitInfo(lim.signal, "lower", self.get(p + L.LIMIT_LOWER),
                                     lim.lower_action, bool(self.get(p + L.LIMIT_ON)),
                                     bool(self.get(p + L.LIMIT_TRIPPED_LOWER))))
        return out

    def set_limit(self, signal: str, kind: str, value: float, action: str | None = None,
                  enabled: bool | None = None) -> None:
        """Move a limit detector's threshold (and switch it on or off).  Everything is checked
        first: a refused call leaves the detector as it was, never half changed."""
        if kind not in ("upper", "lower"):
            raise StationError('limit kind must be "upper" or "lower"')
        for i, lim in enumerate(self.cfg.limits):
            if lim.signal == signal and (getattr(lim, kind) is not None):
                p = L.limit_prefix(i)
                if action is not None and action != (lim.upper_action if kind == "upper"
                                                      else lim.lower_action):
                    raise StationError("changing a limit's action needs a station file change")
                if enabled is not None and not isinstance(enabled, bool):
                    raise StationError(f"enabled must be true or false, not {enabled!r}")
                lo, hi = self.full_scale(signal)
                v = _in_range(value, f'{kind} limit of "{signal}"', lo, hi,
                              f'the full scale of "{signal}"')
                up, lo = self.get(p + L.LIMIT_UPPER), self.get(p + L.LIMIT_LOWER)
                if kind == "upper" and lim.lower is not None and not v > lo:
                    raise StationError(f"upper limit {v:g} must be above the lower limit {lo:g}")
                if kind == "lower" and lim.upper is not None and not v < up:
                    raise StationError(f"lower limit {v:g} must be below the upper limit {up:g}")
                self.set(p + (L.LIMIT_UPPER if kind == "upper" else L.LIMIT_LOWER), v)
                if enabled is not None:
                    self.set(p + L.LIMIT_ON, enabled)
                return
        raise StationError(f'no {kind} limit detector on "{signal}"')

    def matrix(self, kind: str, dofs: Sequence[str]) -> list[list[float]]:
        sp = self.cfg.specimen
        source = {"k_init": sp.stiffness, "k_tangent": sp.stiffness, "damp": sp.damping,
                  "mass": sp.mass}.get(kind)
        n = len(dofs)
        if source is None:
            if kind in ("k_init", "k_tangent"):
                raise StationError("the station has no [specimen] stiffness")
            return [[0.0] * n for _ in range(n)]
        index = []
        for d in dofs:
            if d not in sp.channels:
                raise StationError(f'control channel "{d}" is not one of specimen.channels')
            index.append(sp.channels.index(d))
        size = len(source)
        return [[float(source[i][j]) if i < size and j < size else 0.0 for j in index]
                for i in index]

    # ----- conveniences for the runner
    def start(self) -> None:
        """Apply the station's start-up hydraulics state."""
        startup = self.cfg.hydraulics.startup
        if startup != "off":
            try:
                self.request_hsm(startup)
            except StationError as exc:
                self.log(str(exc))

    def status_line(self) -> str:
        parts = [f"t={self.time():9.3f}s", f"HSM {self.hsm_state()}", self.program_state()]
        if self.get(L.INTERLOCKED):
            parts.append("INTERLOCK")
        for c in self.program.channels:
            name = c.cfg.name
            cmd = self.value(c.cfg.command_signal)
            fb = self.value(self.active_feedback(name))
            parts.append(f"{name}: cmd {cmd:+.4g} fb {fb:+.4g} err {cmd - fb:+.3g}")
        return "  ".join(parts)


def wall_clock() -> float:
    return _time.perf_counter()
