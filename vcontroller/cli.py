"""The `vcontroller` command line.

Each subcommand is a module of vcontroller/commands with ``add_arguments(parser)`` and
``run(args) -> int``, listed once in ``COMMANDS``.  The modules import what they need when they
run, so `vcontroller check` starts in a tenth of a second and never pays for numpy, scipy or
python-control.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence

__all__ = ["COMMANDS", "build_parser", "main"]

# name -> (one-line help, description); the module is vcontroller.commands.<name>
COMMANDS: dict[str, tuple[str, str]] = {
    "check": (
        "compile calculation scripts (and station files) and report every problem",
        "Compile each file and print every error and warning GCC-style (FILE:LINE:COL). Exit "
        "status 0 when there are no errors, 1 when there are.",
    ),
    "calc": (
        "run one calculation script on its own and print its signals as CSV",
        "Run a calculation script for N ticks at the given system rate and print tick, time "
        "and the signals it writes as CSV (full double precision).",
    ),
    "run": (
        "run a virtual station (station file) at its system rate",
        "Run the station's fixed-rate loop: command, PIDF per control channel, valve Output, "
        "calculated signals, limits and interlocks, recording.",
    ),
    "rehearse": (
        "rehearse a hybrid test: a numerical model coupled to the station in process",
        "Couple a model file's numerical substructure to the station through its genericClient "
        "port session (no socket), step by step; print the stability verdict and the "
        "benchmark's J's; docs/rehearsal.md.",
    ),
    "margin": (
        "predict a hybrid test's delay margin: critical delay, its frequency, the margin",
        "Linearise the coupled loop per experimental DOF (the model's receptance, the "
        "experimental substructure, the station's command -> displacement response measured "
        "by a short noise test in the fast clock) and print the critical delay, the frequency "
        "it would go unstable at and the margin over the station's present delay; "
        "docs/margin.md.",
    ),
    "sweep": (
        "a what-if study: rehearsals over a grid or Latin hypercube of values, in parallel",
        "Rehearse the model on the station once per case of --vary values (station --set "
        "keys, model.KEY model-file keys) in worker processes; write results.csv case by "
        "case (resumable), sweep.json and plots; docs/sweeps.md.",
    ),
    "keys": (
        "list every key --set accepts on a station, with its value, unit and meaning",
        "Print each settable key of a station file as KEY=VALUE (the by-name form --set "
        "reads, the value as TOML), its unit and what it means; calculation parameters come "
        "with their script's @param text and default.",
    ),
    "plot": (
        "plot a recording: time histories and x-y (hysteresis) loops as PNG",
        "Write PNGs of a recording's time histories and of x-y pairs.",
    ),
    "characterize": (
        "run a characterization test (square, sine, sweep, noise) and record it",
        "Drive a control channel's command with a square wave, a sine dwell, a sine sweep or "
        "band-limited noise about its current command; record command, Output and feedbacks "
        "to HDF5; print the identify command that fits them.",
    ),
    "tune": (
        "tune a control channel's PIDF on the station (square wave, sweep, fit, design, verify)",
        "Measure the channel's response on the station in the fast clock (square wave, sine "
        "sweep), fit the plant the PIDF sees (Output -> feedback, delay included), design P, I, "
        "D and the forward-loop filter for the target on the exact discrete loop "
        "(python-control checks it), verify on the station and print before/after; "
        "docs/tuning.md.",
    ),
    "identify": (
        "fit a filter plus a pure delay to a rig's input/output data (recording or CSV)",
        "Estimate the FRF (Welch H1 with coherence, or sine dwells), fit "
        "e^(-jw delay) num(z^-1)/den(z^-1) at the data's rate (order by BIC), and report "
        "delay, DC gain, bandwidth and fit quality; docs/identification.md.",
    ),
}


def _command(name: str):
    return importlib.import_module(f"vcontroller.commands.{name}")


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
    for name, (help_text, description) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=description)
        _command(name).add_arguments(p)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(_command(args.command).run(args) or 0)
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # e.g. `vcontroller calc ... | head`: stop quietly
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0


if __name__ == "__main__":
    raise SystemExit(main())
