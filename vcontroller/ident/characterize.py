"""Run a characterization test on a station and record it (docs/characterization.md).

The excitation (vcontroller/ident/excitation.py) is played through the channel's own command
generator: its table source (the one a ``segments`` or ``profile`` command uses) is loaded
with one point per tick, so the 793's command = setpoint + program holds and the tick function
runs at full speed (no per-tick call from Python).  The channel's command is taken over first,
as a hybrid port takes it (the station's own generator stops), and the test runs about the
command it then holds.

A limit action or an interlock that drops the hydraulics or stops the program ends the test:
the recording is kept up to that point and the result says why.
"""

from __future__ import annotations

import contextlib
import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vcontroller.api import Station
from vcontroller.ident.excitation import Excitation
from vcontroller.station import layout as L
from vcontroller.station.control import StationError

__all__ = [
    "ATTR",
    "CHUNK_S",
    "HYDRAULICS_MAX_S",
    "POST_S",
    "PRE_S",
    "ChannelSignals",
    "CharacterizeError",
    "CharacterizeResult",
    "channel_signals",
    "check_amplitude",
    "hydraulics_up",
    "identify_command",
    "read_characterization",
    "run_characterization",
]

PRE_S = 0.5  # recorded hold before the excitation (the baseline)
POST_S = 0.5  # recorded hold after it (the response dies out)
HYDRAULICS_MAX_S = 60.0  # station time to wait for HSM high
CHUNK_S = 1.0 / 32.0  # ticks run between checks for a trip (fast clock)
ATTR = "characterization"  # the recording's attribute holding what the test was (JSON)


class CharacterizeError(Exception):
    """The test cannot start: the message says why (the station is left as it was found)."""


@dataclass(frozen=True, slots=True)
class ChannelSignals:
    """The signals a characterization of one control channel records.

    Parameters
    ----------
    channel : str
        The control channel.
    command : str
        Its command signal (``"<channel> Command"``).
    output : str
        Its valve Output (V).
    feedbacks : tuple of str
        Every control mode's feedback, the active mode's first.
    active_mode : str
        The control mode the test runs in.
    """

    channel: str
    command: str
    output: str
    feedbacks: tuple[str, ...]
    active_mode: str

    @property
    def recorded(self) -> list[str]:
        """Command, Output and the feedbacks, each once."""
        return list(dict.fromkeys([self.command, self.output, *self.feedbacks]))


@dataclass(slots=True)
class CharacterizeResult:
    """What a test did.

    Parameters
    ----------
    signals : ChannelSignals
        What was recorded.
    center : float
        The command the excitation ran about.
    start_s : float
        Station time the excitation started.
    end_s : float
        Station time the test ended (the last recorded tick's).
    completed : bool
        False when the station tripped (or held) before the end.
    message : str
        Why it stopped early ("" when it completed).
    rows : int
        Rows recorded.
    events : list of str
        The station's log lines during the test.
    """

    signals: ChannelSignals
    center: float
    start_s: float
    end_s: float
    completed: bool
    message: str = ""
    rows: int = 0
    events: list[str] = field(default_factory=list)


def channel_signals(station: Station, channel: str) -> ChannelSignals:
    """The command, Output and feedback signals of a control channel.

    Parameters
    ----------
    station : Station
        The station.
    channel : str
        A control channel name.

    Returns
    -------
    ChannelSignals
        Its signals.

    Raises
    ------
    CharacterizeError
        No such channel (the message lists the channels).
    """
    try:
        ch = station.runtime.channel(channel)
    except StationError as exc:
        raise CharacterizeError(str(exc)) from None
    active = station.control_mode(channel)
    modes = ch.cfg.modes
    first = next(m.feedback for m in modes if m.name == active)
    feedbacks = tuple(dict.fromkeys([first, *(m.feedback for m in modes)]))
    return ChannelSignals(channel, ch.cfg.command_signal, ch.cfg.output, feedbacks, active)


def check_amplitude(station: Station, channel: str, center: float, peak: float) -> None:
    """Refuse a test whose command would leave the active feedback's full scale.

    Parameters
    ----------
    station : Station
        The station.
    channel : str
        The control channel.
    center : float
        The command the excitation runs about.
    peak : float
        The excitation's largest offset.

    Raises
    ------
    CharacterizeError
        ``center +- peak`` is outside the full scale of the active mode's feedback.
    """
    rt = station.runtime
    fb = rt.active_feedback(channel)
    lo, hi = rt.full_scale(fb)
    if center - peak < lo or center + peak > hi:
        unit = rt.program.signals[fb].unit
        raise CharacterizeError(
            f"amplitude {peak:g} {unit} about the command {center:g} {unit} reaches "
            f"{center - peak:g} .. {center + peak:g} {unit}, beyond the full scale of "
            f'"{fb}" ({lo:g} .. {hi:g} {unit}); the largest amplitude here is '
            f"{max(0.0, min(center - lo, hi - center)):g} {unit}")


def hydraulics_up(station: Station, events: list[str] | None = None) -> None:
    """Bring the HSM to high pressure (as the operator does before a test) and wait for it.

    Parameters
    ----------
    station : Station
        The station (fast clock: the pressure rises in station time).
    events : list of str, optional
        The station's log lines so far (the last one says why a program stopped).

    Raises
    ------
    CharacterizeError
        The station is interlocked, a feedback is INVALID, or the pressure does not come up.
    """
    try:
        station.hsm("high")
    except StationError as exc:
        raise CharacterizeError(f"hydraulics: {exc}") from None
    station.settle(max_seconds=HYDRAULICS_MAX_S)
    if station.hsm_state != "high":
        why = "; ".join(station.interlocks) or f"HSM {station.hsm_state}"
        raise CharacterizeError(f"hydraulics did not reach high pressure ({why})")
    if station.program_state != "run":
        why = next((e for e in reversed(events or []) if "program" in e), "")
        raise CharacterizeError(f"the program is in {station.program_state}, not run"
                                + (f" ({why})" if why else ""))


def _load_table(station: Station, channel: str, values: Any) -> None:
    """Point the channel's table source at ``values``, one point per tick, from the next tick.

    The table holds its last point when it ends (codegen.py, SRC_TABLE).
    """
    rt = station.runtime
    prefix = next(c.prefix for c in rt.program.channels if c.cfg.name == channel)
    rt.set(prefix + L.CH_TABLE_TIMES, tuple(float(k) for k in range(len(values))))
    rt.set(prefix + L.CH_TABLE_VALUES, tuple(float(v) for v in values))
    rt.set(prefix + L.CH_TABLE_INDEX, 0)
    rt.set(prefix + L.CH_TABLE_REPEAT, False)
    rt.set(prefix + L.CH_CYCLIC_TICK, 0.0)
    rt.set(prefix + L.CH_SOURCE, L.SRC_TABLE)


def _tripped(station: Station, events: list[str]) -> str:
    """Why the test cannot go on ("" while it can); ``events``: the log lines of the test."""
    rt = station.runtime
    if rt.get(L.INTERLOCKED):
        return "the station interlocked (" + ("; ".join(rt.interlocks()) or "interlock") + ")"
    cause = f" ({events[-1]})" if events else ""
    if rt.hsm_state() != "high":
        return f"the hydraulics dropped to {rt.hsm_state()}{cause}"
    if rt.program_state() != "run":
        return f"the program went to {rt.program_state()}{cause}"
    return ""


def _run_ticks(station: Station, n: int, clock: str, tripped: Callable[[], str]) -> str:
    """Run n ticks (paced by the wall clock with ``realtime``); stop at a trip, say why."""
    rate = station.system_rate
    if clock == "fast":
        chunk = max(1, round(CHUNK_S * rate))
        left = n
        while left > 0:
            k = min(chunk, left)
            start = station.tick
            station.run(ticks=k)
            left -= station.tick - start
            why = tripped()
            if why:
                return why
        return ""
    from vcontroller.loop.clocks import RealtimeClock

    clk = RealtimeClock(rate, "sleep")
    clk.start()
    period = clk.period_ns
    done = 0
    while done < n:
        now = clk.wait(clk.deadline(done))
        late = now - clk.deadline(done)
        due = min(n - done, 1 + late // period if late >= period else 1)
        station.run(ticks=int(due))
        done += int(due)
        why = tripped()
        if why:
            return why
    return ""


def run_characterization(station: Station, channel: str, excitation: Excitation,
                         path: str | Path, clock: str = "fast", events: list[str] | None = None,
                         pre_s: float = PRE_S, post_s: float = POST_S) -> CharacterizeResult:
    """Run one characterization test on a station and record it to HDF5.

    The hydraulics come up first (as fast as the CPU allows, whatever the clock); the
    channel's command is taken over and held; the
    recording starts ``pre_s`` before the excitation and ends ``post_s`` after it (or at a
    trip).  The file gets an attribute ``characterization`` (JSON) saying what the test was.

    Parameters
    ----------
    station : Station
        A station at rest (not being served).
    channel : str
        The control channel to excite.
    excitation : Excitation
        The offsets about the held command, at the system rate.
    path : str or Path
        The HDF5 file to write.
    clock : str
        ``"fast"`` (station time as fast as the CPU allows) or ``"realtime"``.
    events : list of str, optional
        Where the station's log lines went (their tail is the result's ``events``).
    pre_s : float
        Seconds recorded before the excitation.
    post_s : float
        Seconds recorded after it.

    Returns
    -------
    CharacterizeResult
        What ran, and whether it completed.

    Raises
    ------
    CharacterizeError
        The test cannot start (no channel, hydraulics, amplitude beyond full scale, a rate
        that is not the station's, the station is being served, the file cannot be
        written).
    """
    if clock not in ("fast", "realtime"):
        raise CharacterizeError(f'clock must be "fast" or "realtime", not "{clock}"')
    if excitation.rate != station.system_rate:
        raise CharacterizeError(f"the excitation is sampled at {excitation.rate} Hz, the "
                                f"station runs at {station.system_rate} Hz")
    try:
        station.run(ticks=0)  # refuses while a server's loop owns the ticks
    except StationError as exc:
        raise CharacterizeError(str(exc)) from None
    sigs = channel_signals(station, channel)
    rt = station.runtime
    missing = [s for s in sigs.recorded if s not in rt.program.recorded]
    if missing:
        raise CharacterizeError("the station does not record " + ", ".join(
            f'"{s}"' for s in missing) + " (record.signals)")
    rt.take_command(channel)  # the station's own generator stops; the command holds
    check_amplitude(station, channel, sum(rt.command_parts(channel)), excitation.peak)
    hydraulics_up(station, events)
    setpoint, program = rt.command_parts(channel)
    center = setpoint + program
    if not math.isfinite(center):
        raise CharacterizeError(f'the command of "{channel}" is not a number ({center})')
    check_amplitude(station, channel, center, excitation.peak)
    log = events if events is not None else []
    seen = len(log)

    def run_ticks(n: int) -> str:
        return _run_ticks(station, n, clock, lambda: _tripped(station, log[seen:]))

    rate = station.system_rate
    pre, post = round(pre_s * rate), round(post_s * rate)
    with contextlib.ExitStack() as stack:
        try:
            recorder = stack.enter_context(station.record(path))
        except StationError as exc:
            raise CharacterizeError(str(exc)) from None
        why = run_ticks(pre)
        start = station.time  # the next tick's Time: the table's first point
        if not why:
            # and back to the held command after the last point
            _load_table(station, channel, [*(program + excitation.values), program])
            why = run_ticks(len(excitation.values) + 1 + post)
    end = (station.tick - 1) / rate
    result = CharacterizeResult(sigs, center, start, end, not why, why,
                                recorder.rows_written, log[seen:])
    _write_attrs(Path(path), excitation, result, setpoint, clock)
    return result


def _write_attrs(path: Path, ex: Excitation, res: CharacterizeResult, setpoint: float,
                 clock: str) -> None:
    """What the test was, as a JSON attribute of the recording (identify may read it)."""
    import h5py

    info = {
        "test": ex.test,
        "channel": res.signals.channel,
        "control_mode": res.signals.active_mode,
        "command": res.signals.command,
        "output": res.signals.output,
        "feedbacks": list(res.signals.feedbacks),
        "amplitude": ex.amplitude,
        "center": res.center,
        "setpoint": setpoint,
        "repeats": ex.repeats,
        "repeat_starts_s": [res.start_s + i * ex.repeat_ticks / ex.rate
                            for i in range(ex.repeats)],
        "start_s": res.start_s,
        "end_s": res.end_s,
        "clock": clock,
        "completed": res.completed,
        "stopped_by": res.message,
        **ex.description,
    }
    with h5py.File(path, "a") as f:
        f.attrs[ATTR] = json.dumps(info)


def read_characterization(path: str | Path) -> dict[str, Any]:
    """What a characterization recording was (its ``characterization`` attribute).

    Parameters
    ----------
    path : str or Path
        A recording written by ``run_characterization``.

    Returns
    -------
    dict
        Test, channel, signals, amplitude, centre, repeats and their start times, frequency
        or band; empty when the file is another recording.
    """
    import h5py

    with h5py.File(path, "r") as f:
        value = f.attrs.get(ATTR)
    if isinstance(value, bytes):
        value = value.decode()
    return json.loads(value) if value else {}


def identify_command(path: str | Path, signals: ChannelSignals,
                     quote: Callable[[str], str] | None = None,
                     into: str | Path | None = None) -> str:
    """The ``vcontroller identify`` line that fits command -> active feedback of a recording
    (and, with ``into``, writes the identified-plant station beside that station file).

    Parameters
    ----------
    path : str or Path
        The recording.
    signals : ChannelSignals
        The channel's signals.
    quote : callable, optional
        Quotes a word for the shell (default: double quotes around names with spaces).
    into : str or Path, optional
        The station file the test ran: ``--into`` it (docs/identification.md).

    Returns
    -------
    str
        The command line.
    """
    def q(word: str) -> str:
        if quote is not None:
            return quote(word)
        return f'"{word}"' if any(ch.isspace() for ch in word) or not word else word

    line = (f"vcontroller identify {q(str(path))} --input {q(signals.command)} "
            f"--output {q(signals.feedbacks[0])}")
    return line + (f" --into {q(str(into))}" if into is not None else "")
