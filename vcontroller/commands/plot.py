"""`vcontroller plot FILE.h5`: PNGs of time histories and x-y (hysteresis) loops.

The command line lives here and stays free of numpy until it runs; the plotting itself is
vcontroller.record.plot, which knows nothing of the command line.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

__all__ = ["add_arguments", "run"]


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
    parser.add_argument("--from", dest="t_from", type=float, metavar="S",
                        help="plot from this station time (s) on")
    parser.add_argument("--to", dest="t_to", type=float, metavar="S",
                        help="plot up to this station time (s)")
    parser.add_argument("--info", action="store_true",
                        help="print how the recording was made (station as it ran, overrides, "
                        "seed, version, command line) and plot nothing")


def run(args: argparse.Namespace) -> int:
    """Run ``vcontroller plot``: print each PNG written; 2 for a bad name, 1 for a bad file."""
    from vcontroller.record.plot import plot_recording
    from vcontroller.record.reader import RecordingError, read_provenance

    try:
        if getattr(args, "info", False):
            sys.stdout.write(read_provenance(args.file).describe())
            return 0
        paths = plot_recording(args.file, args.signals, args.xy, args.out,
                               t_from=getattr(args, "t_from", None),
                               t_to=getattr(args, "t_to", None))
    except RecordingError as exc:
        print(f"vcontroller plot: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"vcontroller plot: {exc}", file=sys.stderr)
        return 1
    for p in paths:
        print(p)
    return 0
