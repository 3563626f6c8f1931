"""`vcontroller sweep STATION.toml --model MODEL.toml --vary KEY=SPEC ... --out DIR`.

A what-if study: one rehearsal (docs/rehearsal.md) per case of a grid or a Latin hypercube
of station and model-file values, in parallel worker processes, written case by case to
DIR/results.csv so an interrupted sweep continues with the same command
(vcontroller/hybrid/sweep.py; docs/sweeps.md); ``--dask ADDRESS`` runs the cases on a Dask
cluster's workers instead (hybrid/sweep_dask.py).
"""

from __future__ import annotations

import argparse
import sys

from vcontroller.loop.exit_status import EXIT_ERROR

__all__ = ["add_arguments", "run"]

EPILOG = """\
SPEC: a list a,b,c (TOML values), a range a:b:n or a:b:n:log, or a distribution
normal(mu,sigma) / uniform(a,b) (with --design lhs --samples N).  KEY: any --set key of the
station, or model.KEY for a model-file key (model.excitation.scale).

exit status:
  0  every case ran (a failed case is a row with its error in `status`, not an exit status)
  1  bad input: a SPEC, an unknown key or bad value (checked on the first case before any
     case runs), the station or model file, DIR holding another sweep, or no Dask
     scheduler at --dask ADDRESS
  130  interrupted (Ctrl-C): run the same command again to continue
See docs/sweeps.md.
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.epilog = EPILOG
    p.formatter_class = argparse.RawDescriptionHelpFormatter
    p.add_argument("station", metavar="STATION.toml")
    p.add_argument("--model", metavar="MODEL.toml", required=True,
                   help="the numerical substructure (docs/model-file.md)")
    p.add_argument("--vary", action="append", default=[], metavar="KEY=SPEC",
                   help="a varied key and its values (repeat for more keys)")
    p.add_argument("--out", metavar="DIR", required=True,
                   help="results.csv, sweep.json and the plots go here")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="a value fixed for every case (a station key, or model.KEY)")
    p.add_argument("--design", choices=("grid", "lhs"), default="grid",
                   help="grid (default): every combination; lhs: a Latin hypercube of "
                   "--samples cases")
    p.add_argument("--samples", type=int, default=None, metavar="N",
                   help="the number of cases of --design lhs")
    p.add_argument("--seed", type=int, default=0,
                   help="the design's seed and the base of every case's station seed "
                   "(default 0)")
    p.add_argument("--jobs", type=int, default=None, metavar="N",
                   help="worker processes (default: every core)")
    p.add_argument("--dask", metavar="ADDRESS",
                   help="run the cases on the workers of a Dask scheduler "
                   "(tcp://HOST:8786; needs the dask extra) instead of local processes")
    p.add_argument("--timeout", type=float, default=None, metavar="S",
                   help="a case running longer than S seconds is ended (status 'timeout')")
    p.add_argument("--boundary", metavar="KEY=LO:HI",
                   help="instead of a sweep: find the value of KEY in [LO, HI] at which the "
                   "test turns unstable, for every combination of the --vary keys")
    p.add_argument("--tol", type=float, default=0.01,
                   help="--boundary's relative tolerance (default 0.01)")
    p.add_argument("--metric", default="J2",
                   help="the metric of the plots (a results.csv column, default J2)")


def run(args: argparse.Namespace) -> int:
    from vcontroller.hybrid.sweep import METRICS, SweepError, load_study, run_sweep, validate
    from vcontroller.hybrid.sweep_spec import SpecError

    def fail(message: str) -> int:
        sys.stderr.write(f"vcontroller sweep: {message}\n")
        return EXIT_ERROR

    if args.metric not in METRICS:
        return fail(f"--metric {args.metric}: not a results.csv metric; one of "
                    f"{', '.join(METRICS)}")
    if args.jobs is not None and args.jobs < 1:
        return fail(f"--jobs {args.jobs}: at least 1")
    if args.timeout is not None and not args.timeout > 0:
        return fail(f"--timeout {args.timeout:g}: a positive number of seconds")
    try:
        study = load_study(args.station, args.model, args.set, args.vary, args.design,
                           args.samples, args.seed, boundary=args.boundary is not None)
        if args.boundary is not None:
            return _boundary(args, study)
        validate(study)
    except (SpecError, SweepError) as exc:
        return fail(str(exc))
    try:
        rows = run_sweep(study, args.out, jobs=args.jobs, timeout=args.timeout, dask=args.dask)
    except SweepError as exc:
        return fail(str(exc))
    except OSError as exc:
        return fail(f"cannot write {exc.filename or args.out}: {exc.strerror}")
    from vcontroller.hybrid.sweep import row_unstable, write_plots

    plots = write_plots(study, rows, args.out, args.metric)
    ok = sum(r["status"] == "ok" for r in rows)
    unstable = sum(r["status"] == "ok" and row_unstable(r) for r in rows)
    sys.stdout.write(f"sweep: {len(rows)} cases in {args.out}/results.csv: {ok} ok "
                     f"({unstable} unstable), {len(rows) - ok} failed; "
                     f"{len(plots)} plot(s)\n")
    return 0


def _boundary(args: argparse.Namespace, study) -> int:
    """--boundary: a search per combination of the --vary keys; boundary.csv, one line each."""
    from vcontroller.hybrid.sweep import SweepError, validate
    from vcontroller.hybrid.sweep_boundary import find_boundaries, parse_boundary

    b = parse_boundary(args.boundary, args.tol)
    if b.key in study.keys:
        sys.stderr.write(f"vcontroller sweep: --boundary {b.key}: also a --vary key\n")
        return EXIT_ERROR
    validate(study, study.task_for(0, [*study.keys, b.key], (*study.cases[0], b.lo), 0))

    def say(line: str) -> None:
        sys.stdout.write(line + "\n")
        sys.stdout.flush()

    try:
        find_boundaries(study, b, args.out, jobs=args.jobs, timeout=args.timeout, log=say,
                        dask=args.dask)
    except SweepError as exc:
        sys.stderr.write(f"vcontroller sweep: {exc}\n")
        return EXIT_ERROR
    except OSError as exc:
        sys.stderr.write(f"vcontroller sweep: cannot write {exc.filename or args.out}: "
                         f"{exc.strerror}\n")
        return EXIT_ERROR
    return 0
