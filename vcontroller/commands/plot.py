"""`vcontroller plot FILE.h5`: PNGs of time histories and x-y (hysteresis) loops.

Only the argument definitions live here, so building the command line stays free of numpy;
the plotting itself is vcontroller.record.plot.
"""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``vcontroller plot``."""
    parser.add_argument("file", type=Path, help="recording (HDF5) written with --record")
    parser.add_argument(
        "--signals",
        nargs="+",
        action="extend",
        metavar="NAME",
        help='signals for the time history (default all); quote names: "Ch 1 Force"',
    )
    parser.add_argument(
        "--xy",
        action="append",
        metavar="X,Y",
        help='x-y (hysteresis) plot of Y against X, e.g. "Ch 1 Displacement,Ch 1 Force"',
    )
    parser.add_argument("--out", type=Path, metavar="DIR", help="where the PNGs go")


def run(args: argparse.Namespace) -> int:
    from vcontroller.record.plot import run as plot

    return plot(args)
