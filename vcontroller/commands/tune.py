"""`vcontroller tune STATION --channel NAME`: tune a control channel as a lab does.

Only the arguments live here, so building the command line stays free of numpy; the work is
vcontroller.tune (docs/tuning.md).
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
import sys
from pathlib import Path

__all__ = ["add_arguments", "run"]


def _number(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a number") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"{text!r}: expected a finite number")
    return v


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Arguments of ``vcontroller tune``."""
    p.add_argument("station", metavar="STATION.toml")
    p.add_argument("--channel", required=True, metavar="NAME", help="the control channel")
    p.add_argument("--mode", metavar="MODE",
                   help="the control mode to tune (default: the channel's active mode)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a station-file value first (as vcontroller run does)")
    p.add_argument("--overshoot", type=_number, default=5.0, metavar="PCT",
                   help="largest step and 0.05 s ramp overshoot, %% (default 5)")
    p.add_argument("--bandwidth", type=_number, metavar="HZ",
                   help="closed-loop -3 dB bandwidth to reach (default: the widest the "
                   "overshoot and margins allow)")
    p.add_argument("--phase-margin", type=_number, metavar="DEG",
                   help="least phase margin (default 30 degrees; gain margin >= 6 dB always)")
    p.add_argument("--amplitude", type=_number, metavar="X",
                   help="test amplitude in the feedback's unit (default 0.2 %% of its full "
                   "scale: 1 mm on +-250 mm)")
    p.add_argument("--json", metavar="FILE", help="write the result as JSON")
    p.add_argument("--write", metavar="FILE",
                   help="write a copy of the station file with the new gains (comments kept)")
    p.add_argument("--plot", metavar="FILE.png",
                   help="PNG: square-wave response before/after, Bode of the loop")


def command_line(args: argparse.Namespace) -> str:
    """The command as typed (for the station file's comment)."""
    words = ["vcontroller", "tune", args.station, "--channel", args.channel]
    if args.mode:
        words += ["--mode", args.mode]
    for s in args.set:
        words += ["--set", s]
    if args.overshoot != 5.0:
        words += ["--overshoot", f"{args.overshoot:g}"]
    for opt, v in (("--bandwidth", args.bandwidth), ("--phase-margin", args.phase_margin),
                   ("--amplitude", args.amplitude)):
        if v is not None:
            words += [opt, f"{v:g}"]
    return " ".join(shlex.quote(w) for w in words)


def run(args: argparse.Namespace) -> int:
    from vcontroller.tune.core import Target, TuneError, tune

    if not Path(args.station).is_file():
        sys.stderr.write(f"vcontroller tune: {args.station}: no such file\n")
        return 1
    target = Target(args.overshoot, args.bandwidth, args.phase_margin)
    try:
        res = tune(args.station, args.channel, mode=args.mode, overrides=list(args.set),
                   target=target, amplitude=args.amplitude)
    except TuneError as exc:
        sys.stderr.write(f"vcontroller tune: {exc}\n")
        return 1
    except (ArithmeticError, ValueError) as exc:  # numbers the design cannot work with
        sys.stderr.write(f"vcontroller tune: cannot tune {args.channel}: {exc}\n")
        return 1
    from vcontroller.tune.report import table, write_png

    print(table(res))
    try:
        if args.json:
            Path(args.json).write_text(json.dumps(res.to_json(), indent=2) + "\n")
        if args.write:
            from vcontroller.tune.tomledit import set_mode_values

            text = Path(args.station).read_text(encoding="utf-8")
            values = res.after.as_dict()
            if values["lowpass"] == 0 and res.before.lowpass == 0:
                del values["lowpass"]  # off before and after: no new line for it
            new = set_mode_values(text, res.channel, res.mode, values)
            Path(args.write).write_text(new, encoding="utf-8")
        if args.plot:
            write_png(res, args.plot)
    except (OSError, ValueError) as exc:
        sys.stderr.write(f"vcontroller tune: {exc}\n")
        return 1
    print(f"tuned with: {command_line(args)}")
    return 0
