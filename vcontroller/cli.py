"""The `vcontroller` command line.

Each subcommand imports what it needs when it runs, so `vcontroller check` starts in a tenth of
a second and never pays for numpy, scipy or python-control.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable, Sequence

__all__ = ["build_parser", "main"]


def _check(args: argparse.Namespace) -> int:
    from vcontroller.commands.check import run

    return run(args)


def _calc(args: argparse.Namespace) -> int:
    from vcontroller.commands.calc import run

    return run(args)


def _run(args: argparse.Namespace) -> int:
    from vcontroller.commands.run import run

    return run(args)


def _keys(args: argparse.Namespace) -> int:
    from vcontroller.commands.keys import run

    return run(args)


def _plot(args: argparse.Namespace) -> int:
    from vcontroller.commands.plot import run

    return run(args)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="vcontroller",
        description="A virtual MTS FlexTest/793-style test controller for rehearsing hybrid "
        "simulations.",
    )
    from vcontroller import __version__

    parser.add_argument("--version", action="version", version=f"vcontroller {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    p = sub.add_parser(
        "check",
        help="compile calculation scripts (and station files) and report every problem",
        description="Compile each file and print every error and warning GCC-style "
        "(FILE:LINE:COL). Exit status 0 when there are no errors, 1 when there are.",
    )
    p.add_argument("files", nargs="+", metavar="FILE", help="a .calc script or a station .toml")
    p.add_argument("--rate", type=int, default=None, help="system rate in Hz (default 1024)")
    p.add_argument("--quiet", "-q", action="store_true", help="print diagnostics only")
    p.add_argument("--dump-source", action="store_true",
                   help="print each station's generated tick function (diagnostics to stderr)")
    p.set_defaults(func=_check)

    p = sub.add_parser(
        "calc",
        help="run one calculation script on its own and print its signals as CSV",
        description="Run a calculation script for N ticks at the given system rate and print "
        "tick, time and the signals it writes as CSV (full double precision).",
    )
    p.add_argument("file", metavar="FILE")
    p.add_argument("--rate", type=int, default=1024, metavar="HZ", help="system rate (1024)")
    p.add_argument("--ticks", type=int, default=None, metavar="N",
                   help="ticks to run (required unless --dump-source)")
    p.add_argument("--dump-source", action="store_true",
                   help="print the generated Python (names in comments) instead of running")
    p.add_argument("--input", action="append", default=[], metavar="NAME=VALUE",
                   help="a constant input signal (repeatable)")
    p.add_argument("--inputs", metavar="FILE.csv",
                   help="input signals per tick: header = signal names, row k = tick k; "
                   "the last row holds after the end")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="a calculation parameter; arrays as 'b=[1, -0.5]' (repeatable)")
    p.add_argument("--output", action="append", default=None, metavar="NAME",
                   help="print only these signals (repeatable; default: all it writes)")
    p.add_argument("--every", type=int, default=1, metavar="K", help="print every K-th tick")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="noise seed (0)")
    p.add_argument("--budget", type=int, default=None, metavar="OPS",
                   help="per-tick operation budget for loops (the watchdog)")
    p.set_defaults(func=_calc)

    from vcontroller.commands import run as run_cmd

    p = sub.add_parser(
        "run",
        help="run a virtual station (station file) at its system rate",
        description="Run the station's fixed-rate loop: command, PIDF per control channel, valve "
        "Output, calculated signals, limits and interlocks, recording.",
    )
    run_cmd.add_arguments(p)
    p.set_defaults(func=_run)

    p = sub.add_parser(
        "keys",
        help="list every key --set accepts on a station, with its value, unit and meaning",
        description="Print each settable key of a station file as KEY=VALUE (the by-name form "
        "--set reads, the value as TOML), its unit and what it means; calculation parameters "
        "come with their script's @param text and default.",
    )
    from vcontroller.commands import keys as keys_cmd

    keys_cmd.add_arguments(p)
    p.set_defaults(func=_keys)

    p = sub.add_parser(
        "plot",
        help="plot a recording: time histories and x-y (hysteresis) loops as PNG",
        description="Write PNGs of a recording's time histories and of x-y pairs.",
    )
    from vcontroller.commands import plot as plot_cmd

    plot_cmd.add_arguments(p)
    p.set_defaults(func=_plot)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    func: Callable[[argparse.Namespace], int] = args.func
    try:
        return int(func(args) or 0)
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # e.g. `vcontroller calc ... | head`: stop quietly
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0


if __name__ == "__main__":
    raise SystemExit(main())
