"""`vcontroller characterize STATION --channel NAME --test ...`: a characterization test.

Runs a square wave, sine dwell, sine sweep or band-limited noise about a control channel's
command, records command, valve Output and the channel's feedbacks to HDF5, and prints the
``vcontroller identify`` line that fits a filter to it (docs/characterization.md).

Exit status: 0 the test ran to its end; 1 bad input or a test that cannot start (nothing is
run); 3 the station tripped (or held) during the test: the recording is kept up to the trip.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

__all__ = [
    "DEFAULT_AMPLITUDE",
    "DEFAULT_DURATION_S",
    "DESCRIPTION",
    "EXIT_TRIPPED",
    "HELP",
    "PROG",
    "UsageError",
    "add_arguments",
    "run",
]

HELP = "run a characterization test (square, sine, sweep, noise) and record it"
DESCRIPTION = ("Drive a control channel's command with a square wave, a sine dwell, a sine "
               "sweep or band-limited noise about its current command; record command, "
               "Output and feedbacks to HDF5; print the identify command that fits them.")
EXIT_TRIPPED = 3
DEFAULT_AMPLITUDE = 0.02  # of the active feedback's full scale (half its span)
DEFAULT_DURATION_S = 10.0
PROG = "vcontroller characterize"


class UsageError(Exception):
    """A bad argument: one line, exit status 1."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The command's arguments (cli.py registers them under ``characterize``).

    Parameters
    ----------
    p : argparse.ArgumentParser
        The subcommand's parser.
    """
    def error(message: str) -> None:  # bad input exits 1, as the rest of the command does
        p.print_usage(sys.stderr)
        p.exit(1, f"{p.prog}: error: {message}\n")

    p.error = error  # type: ignore[method-assign]
    p.add_argument("station", metavar="STATION.toml")
    p.add_argument("--channel", required=True, metavar="NAME", help="the control channel")
    p.add_argument("--test", required=True, choices=("square", "sine", "sweep", "noise"),
                   help="square wave, sine dwell, sine sweep (chirp) or band-limited noise")
    p.add_argument("--amplitude", type=float, default=None, metavar="A",
                   help="peak offset from the current command, in the active feedback's unit "
                   "(default: 2%% of its full scale)")
    p.add_argument("--frequency", type=float, default=None, metavar="HZ",
                   help="square and sine: the frequency")
    p.add_argument("--band", default=None, metavar="F1,F2",
                   help="sweep and noise: the band in Hz")
    p.add_argument("--sweep", choices=("log", "linear"), default="log",
                   help="sweep: log (equal time per octave, default) or linear")
    p.add_argument("--duration", type=float, default=DEFAULT_DURATION_S, metavar="S",
                   help="seconds of one repeat (square and sine: whole cycles; default 10)")
    p.add_argument("--repeats", type=int, default=1, metavar="N",
                   help="run the test N times back to back (default 1)")
    p.add_argument("--record", default=None, metavar="FILE.h5",
                   help="the recording (default: STATION-TEST.h5 here)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a station-file value by its dotted path (TOML value)")
    p.add_argument("--clock", choices=("fast", "realtime"), default="fast",
                   help="fast: station time as fast as the CPU allows (default); realtime: "
                   "ticks paced by the wall clock")
    p.add_argument("--seed", type=int, default=None,
                   help="noise seed: the station's (overrides station.seed) and the noise "
                   "test's")


def _band(text: str) -> tuple[float, float]:
    parts = text.split(",")
    if len(parts) != 2:
        raise UsageError(f"--band {text!r}: expected F1,F2 (Hz)")
    try:
        f1, f2 = (float(p) for p in parts)
    except ValueError:
        raise UsageError(f"--band {text!r}: expected two numbers F1,F2 (Hz)") from None
    return f1, f2


def _needed_signals(cfg, channel: str) -> list[str]:
    """Command, Output and every mode's feedback of ``channel`` in the station file."""
    ch = next((c for c in cfg.channels if c.name == channel), None)
    if ch is None:
        known = ", ".join(f'"{c.name}"' for c in cfg.channels) or "none"
        raise UsageError(f'--channel: no control channel "{channel}" in {cfg.path} '
                         f"(channels: {known})")
    return list(dict.fromkeys([ch.command_signal, ch.output, *(m.feedback for m in ch.modes)]))


def _default_amplitude(station, channel: str) -> float:
    rt = station.runtime
    fb = rt.active_feedback(channel)
    lo, hi = rt.full_scale(fb)
    half = (hi - lo) / 2.0
    if not (math.isfinite(half) and 0.0 < half < 1e12):
        raise UsageError(f'"{fb}" has no full scale to take a default amplitude from; give '
                         "--amplitude")
    return DEFAULT_AMPLITUDE * half


def _describe(ex, sigs, center: float, unit: str) -> str:
    d = ex.description
    if ex.test == "sine":
        what = f"sine dwell {d['frequency_hz']:g} Hz, {d['cycles']} cycles"
    elif ex.test == "square":
        what = f"square wave {d['frequency_hz']:g} Hz, {d['cycles']} cycles"
    elif ex.test == "sweep":
        f1, f2 = d["band_hz"]
        what = f"{d['sweep']} sine sweep {f1:g}-{f2:g} Hz over {d['repeat_s']:g} s"
    else:
        f1, f2 = d["band_hz"]
        what = f"noise {f1:g}-{f2:g} Hz for {d['repeat_s']:g} s (seed {d['seed']})"
    reps = f" x {ex.repeats}" if ex.repeats > 1 else ""
    return (f'{what}{reps}, amplitude {ex.amplitude:g} {unit} about {center:g} {unit} on '
            f'"{sigs.channel}" ({sigs.active_mode} mode)')


def run(args: argparse.Namespace) -> int:
    """Run the test the arguments ask for.

    Parameters
    ----------
    args : argparse.Namespace
        As ``add_arguments`` parses them.

    Returns
    -------
    int
        0 completed, 1 bad input or not started, 3 the station tripped during the test.
    """
    from vcontroller.api import Station
    from vcontroller.ident.characterize import (
        CharacterizeError,
        identify_command,
        run_characterization,
    )
    from vcontroller.ident.excitation import ExcitationError, make_excitation
    from vcontroller.station.build import StationBuildError
    from vcontroller.station.config import StationConfigError, load_station

    err = sys.stderr
    events: list[str] = []

    def log(line: str) -> None:
        events.append(line)
        err.write(line + "\n")

    sets = list(args.set) + ([f"station.seed={args.seed}"] if args.seed is not None else [])
    try:
        band = _band(args.band) if args.band is not None else None
        try:
            cfg = load_station(args.station, sets)
        except StationConfigError as exc:
            err.write(f"{exc}\n")
            return 1
        needed = _needed_signals(cfg, args.channel)
        if cfg.record.signals is not None:  # the test's signals are recorded whatever it says
            cfg.record.signals = list(dict.fromkeys([*cfg.record.signals, *needed]))
        if not any(s.strip().startswith("record.decimation") for s in args.set):
            cfg.record.decimation = 1  # identification wants every tick
        try:
            station = Station(cfg, log=log)
        except StationBuildError as exc:
            err.write(f"{exc}\n")
            return 1
        if station.diagnostics:
            err.write(station.diagnostics + "\n")
        amplitude = (args.amplitude if args.amplitude is not None
                     else _default_amplitude(station, args.channel))
        excitation = make_excitation(args.test, station.system_rate, amplitude, args.duration,
                                     frequency=args.frequency, band=band, repeats=args.repeats,
                                     sweep=args.sweep,
                                     seed=args.seed if args.seed is not None else cfg.seed)
    except (UsageError, ExcitationError) as exc:
        err.write(f"{PROG}: error: {exc}\n")
        return 1
    path = Path(args.record) if args.record else Path(
        f"{Path(args.station).stem}-{args.test}.h5")
    try:
        result = run_characterization(station, args.channel, excitation, path,
                                      clock=args.clock, events=events)
    except CharacterizeError as exc:
        err.write(f"{PROG}: error: {exc}\n")
        return 1
    sigs = result.signals
    unit = station.runtime.program.signals[sigs.feedbacks[0]].unit
    out = sys.stdout
    out.write(f"{_describe(excitation, sigs, result.center, unit)}\n")
    out.write(f"recorded {result.rows} rows to {path} (excitation from t = "
              f"{result.start_s:.6f} s): " + ", ".join(f'"{s}"' for s in sigs.recorded) + "\n")
    if not result.completed:
        out.flush()
        err.write(f"{PROG}: the test stopped at t = {result.end_s:.6f} s: {result.message}; "
                  f"the recording is kept up to there ({path})\n")
    # the identified-plant station is a copy of the station file: only when no --set changed
    # what ran (docs/characterization.md)
    into = args.station if not args.set else None
    out.write(f"next: {identify_command(path, sigs, into=into)}\n")
    out.flush()
    return 0 if result.completed else EXIT_TRIPPED
