"""`vcontroller keys STATION.toml [--set KEY=VALUE ...]`: what a what-if can vary.

Lists every key ``--set`` accepts with its value, unit and meaning (docs/station-file.md,
"Changing values"); with ``--set`` it lists the station as those overrides leave it.
"""

from __future__ import annotations

import argparse
import sys

__all__ = ["add_arguments", "run"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("station", metavar="STATION.toml")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a station-file value first (as vcontroller run does)")


def run(args: argparse.Namespace) -> int:
    from vcontroller.station.build import StationBuildError, build_station
    from vcontroller.station.config import StationConfigError, load_station
    from vcontroller.station.keys import format_keys, settable_keys

    try:
        cfg = load_station(args.station, list(args.set))
    except StationConfigError as exc:
        sys.stderr.write("\n".join(exc.problems) + "\n")
        return 1
    status, units = 0, None
    try:
        program = build_station(cfg)
        units = {name: s.unit for name, s in program.signals.items()}
    except StationBuildError as exc:  # still list the keys: they are how to fix it
        sys.stderr.write("\n".join(p for p in exc.problems if not p.endswith("has errors"))
                         + "\n")
        status = 1
    sys.stdout.write(format_keys(settable_keys(cfg, units)) + "\n")
    return status
