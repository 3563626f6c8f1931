"""`vcontroller margin STATION.toml --model MODEL.toml`: a hybrid test's delay margin, predicted.

The coupled loop is linearised per experimental DOF (vcontroller/hybrid/margin.py): the
model's receptance, the experimental substructure's dynamic stiffness and the station's
command -> displacement response measured by a short noise test in the fast clock; the
critical delay, its frequency and the margin over the station's present delay are
docs/margin.md's.  Station options as ``vcontroller rehearse``'s.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

from vcontroller.loop.exit_status import EXIT_ERROR

__all__ = ["add_arguments", "run"]

EPILOG = """\
exit status:
  0  the prediction was made (whatever the margin: a negative one is a test that would go
     unstable)
  1  bad input: the model file (its message names the key and the line), the station file,
     a model that does not fit the station's port, an experimental substructure that is
     known neither from the model's [reference] nor from the station's [specimen], a
     response test that stopped, or a file that cannot be written
See docs/margin.md.
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.epilog = EPILOG
    p.formatter_class = argparse.RawDescriptionHelpFormatter
    p.add_argument("station", metavar="STATION.toml")
    p.add_argument("--model", metavar="MODEL.toml", required=True,
                   help="the numerical substructure (docs/model-file.md)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a station-file value by its dotted path (TOML value)")
    p.add_argument("--model-set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a model-file value, e.g. reference.stiffness=2e6")
    p.add_argument("--seed", type=int, default=None, help="noise seed (overrides station.seed)")
    p.add_argument("--amplitude", type=float, default=None, metavar="A",
                   help="peak of the response test's noise, station length units (default "
                   "the smaller of 1 and 1 %% of the displacement's full scale)")
    p.add_argument("--fit", action="store_true",
                   help="use a discrete filter plus a delay fitted to the measured response "
                   "(identify's fit) instead of the measured bins")
    p.add_argument("--json", metavar="FILE.json", help="write the prediction as JSON")
    p.add_argument("--quiet", "-q", action="store_true",
                   help="no station log lines on stderr (the prediction still goes to stdout)")


def _clean(value):
    """JSON without NaN or numpy scalars: floats, None for what is not finite."""
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    if isinstance(value, bool) or value is None or isinstance(value, str | int):
        return value
    v = float(value)
    return v if math.isfinite(v) else None


def run(args: argparse.Namespace) -> int:
    from vcontroller.commands.run import load_station
    from vcontroller.hybrid.model import ModelError, load_model

    if args.amplitude is not None and not (math.isfinite(args.amplitude)
                                           and args.amplitude > 0):
        sys.stderr.write(f"vcontroller margin: --amplitude {args.amplitude:g}: the noise's "
                         "peak must be a positive number of station length units\n")
        return EXIT_ERROR
    try:
        model = load_model(args.model, args.model_set)
    except (ModelError, OSError) as exc:
        sys.stderr.write(f"vcontroller margin: {exc}\n")
        return EXIT_ERROR
    log = (lambda message: None) if args.quiet else None
    station = load_station(args.station, list(args.set), args.seed, log=log)
    from vcontroller.api import StationConfigError, StationError
    from vcontroller.hybrid.margin import MarginError, predict_margin

    station.startup()
    try:
        result = predict_margin(station, model, amplitude=args.amplitude, fit=args.fit)
    except (MarginError, StationError, StationConfigError) as exc:
        sys.stderr.write(f"vcontroller margin: {exc}\n")
        return EXIT_ERROR
    sys.stdout.write("\n".join(result.lines()) + "\n")
    sys.stdout.flush()
    if args.json:
        doc = _clean({**result.summary(), "model": args.model})
        try:
            with open(args.json, "w", encoding="utf-8") as fh:
                json.dump(doc, fh, indent=2)
                fh.write("\n")
        except OSError as exc:
            sys.stderr.write(f"vcontroller margin: cannot write {exc.filename}: "
                             f"{exc.strerror}\n")
            return EXIT_ERROR
    return 0
