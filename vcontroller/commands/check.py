"""`vcontroller check FILE...`: every problem in every file, GCC-style, never a traceback.

``--dump-source`` prints each station's generated tick function instead (valid Python, each
state slot and signal named in a comment; docs/python-api.md), with the report on stderr so
the output can be saved and read.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

__all__ = ["add_arguments", "check_calc", "check_station_file", "run", "station_source"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The `vcontroller check` options."""
    parser.add_argument("files", nargs="+", metavar="FILE",
                        help="a .calc script or a station .toml")
    parser.add_argument("--rate", type=int, default=None,
                        help="system rate in Hz (default 1024)")
    parser.add_argument("--quiet", "-q", action="store_true", help="print diagnostics only")
    parser.add_argument("--dump-source", action="store_true",
                   help="print each station's generated tick function (diagnostics to stderr)")


def check_calc(path: str, rate: int) -> tuple[int, int, str]:
    """(errors, warnings, rendered diagnostics) of one calculation script."""
    from vcontroller.calc import compile_file

    result = compile_file(path, rate=rate, strict_params=False)
    bag = result.bag
    return len(bag.errors), len(bag.warnings), bag.render()


def check_station_file(path: str, rate: int | None) -> tuple[int, int, str]:
    from vcontroller.station.check import check_station

    return check_station(path)


def station_source(path: str) -> str | None:
    """The generated tick function of a station that builds; None if it has errors."""
    from vcontroller.station.build import StationBuildError, build_station
    from vcontroller.station.config import StationConfigError, load_station

    try:
        return build_station(load_station(path)).source
    except (StationConfigError, StationBuildError):
        return None


def run(args: argparse.Namespace) -> int:
    errors = warnings = 0
    dump = getattr(args, "dump_source", False)
    out = sys.stderr if dump else sys.stdout
    for path in args.files:
        try:
            if Path(path).suffix.lower() == ".toml":
                e, w, text = check_station_file(path, args.rate)
                if dump and e == 0:
                    source = station_source(path)
                    if source is not None:
                        sys.stdout.write(source)
            else:
                e, w, text = check_calc(path, args.rate or 1024)
        except Exception as exc:  # a bug must still not look like a crash to the user
            e, w, text = 1, 0, f"{path}:1:1: error: internal error while checking: {exc!r}"
        errors += e
        warnings += w
        if text:
            out.write(text + "\n")
        if not args.quiet and e == 0:
            note = f" ({w} warning{'s' if w != 1 else ''})" if w else ""
            out.write(f"{path}: ok{note}\n")
    if not args.quiet:
        n = len(args.files)
        out.write(
            f"{n} file{'s' if n != 1 else ''} checked: {errors} error{'s' if errors != 1 else ''}, "
            f"{warnings} warning{'s' if warnings != 1 else ''}\n"
        )
    return 1 if errors else 0
