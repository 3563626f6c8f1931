"""`vcontroller rehearse STATION.toml --model MODEL.toml`: a hybrid test rehearsed in process.

The numerical model (docs/model-file.md) is coupled to the station through the same
genericClient port session a TCP client uses (vcontroller/hybrid/rehearsal.py); the verdict,
the benchmark's J's and the rest of the summary are docs/rehearsal.md's.  Station options as
``vcontroller run``'s (its parsing helpers, commands/run.py).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys

from vcontroller.loop.exit_status import EXIT_ERROR

__all__ = ["add_arguments", "run"]

EPILOG = """\
exit status:
  0  the rehearsal finished, whatever its verdict (stable or not: see the summary)
  1  bad input: the model file (its message names the key and the line), the station file,
     a model that does not fit the station's port, or a file that cannot be written
  3  a station fault: a calculation's run-time fault, an interlock, or a limit whose action
     is "interlock", "station power off" or "program stop" (the rehearsal stops there)
  4  the --record file was lost (its writer died); the rehearsal itself went on
See docs/rehearsal.md; --rt-priority, --cpu and --require-rt (with --clock realtime) as
vcontroller run's, docs/realtime.md.
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.epilog = EPILOG
    p.formatter_class = argparse.RawDescriptionHelpFormatter
    p.add_argument("station", metavar="STATION.toml")
    p.add_argument("--model", metavar="MODEL.toml",
                   help="the numerical substructure (docs/model-file.md), rehearsed in process")
    p.add_argument("--client", metavar="COMMAND",
                   help="instead of --model: an external hybrid model (openseespy, OpenSees "
                   "Tcl) started with this command; it finds the port in VCONTROLLER_PORT and "
                   "as {port} in COMMAND")
    p.add_argument("--clock", choices=("realtime", "fast"), default="fast",
                   help="fast (default): station time advances only as the model asks; "
                   "realtime: every tick on the wall clock")
    p.add_argument("--strategy", choices=("sleep", "sleep-spin", "spin"), default="sleep-spin",
                   help="how the real-time clock waits for a deadline (default sleep-spin)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a station-file value by its dotted path (TOML value)")
    p.add_argument("--model-set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a model-file value, e.g. excitation.scale=0.2")
    p.add_argument("--seed", type=int, default=None, help="noise seed (overrides station.seed)")
    p.add_argument("--record", metavar="FILE.h5", help="record the station's signals to HDF5")
    p.add_argument("--summary", metavar="FILE.json", help="write the summary as JSON")
    p.add_argument("--history", metavar="FILE.csv",
                   help="write one row per model step as CSV (columns named with units)")
    p.add_argument("--plots", metavar="DIR",
                   help="write the rehearsal's plots (PNG) into DIR")
    p.add_argument("--quiet", "-q", action="store_true",
                   help="no station log lines on stderr (the summary still goes to stdout)")
    p.add_argument("--time-scale", type=float, default=None, metavar="X",
                   help="rehearse X times slower than the files say: the model's [integrator] "
                   "time_scale times X (--model), or each port's ramp_time and a "
                   "predictor-corrector's substeps times X (--client), as run --time-scale")
    from vcontroller.commands.run import add_realtime_arguments

    add_realtime_arguments(p)


def run(args: argparse.Namespace) -> int:
    from vcontroller.commands.run import command_line, configure_realtime, load_station, slow_ports
    from vcontroller.hybrid.model import ModelError, load_model
    from vcontroller.loop import realtime

    if (args.model is None) == (args.client is None):
        sys.stderr.write("vcontroller rehearse: give --model MODEL.toml (rehearsed in "
                         "process) or --client COMMAND (an external model), one of them\n")
        return EXIT_ERROR
    if not configure_realtime(args, "rehearse"):
        return EXIT_ERROR
    if args.time_scale is not None and not args.time_scale > 0:
        sys.stderr.write("vcontroller rehearse: --time-scale must be a positive number\n")
        return EXIT_ERROR
    model = None
    if args.model is not None:
        try:
            model = load_model(args.model, args.model_set)
        except ModelError as exc:
            sys.stderr.write(f"vcontroller rehearse: {exc}\n")
            return EXIT_ERROR
        if args.time_scale is not None:
            spec = model.integrator
            model = dataclasses.replace(model, integrator=dataclasses.replace(
                spec, time_scale=spec.time_scale * args.time_scale))
    log = (lambda message: None) if args.quiet else None
    station = load_station(args.station, list(args.set), args.seed, log=log)
    if args.time_scale is not None and model is None:  # the client's steps through the ports
        slow_ports(station.runtime, args.time_scale)
    from vcontroller.api import StationConfigError, StationError
    from vcontroller.hybrid.client import ClientError
    from vcontroller.hybrid.history import write_history, write_summary
    from vcontroller.hybrid.rehearsal import RehearsalError, rehearse, rehearse_client

    station.startup()
    try:
        if model is not None:
            result = rehearse(station, model, clock=args.clock, record=args.record,
                              strategy=args.strategy, command_line=command_line())
        else:
            result = rehearse_client(station, args.client, clock=args.clock,
                                     record=args.record, strategy=args.strategy,
                                     command_line=command_line())
    except (RehearsalError, StationError, StationConfigError, ClientError,
            realtime.RealtimeRefused) as exc:
        sys.stderr.write(f"vcontroller rehearse: {exc}\n")
        return EXIT_ERROR
    finally:
        realtime.release()  # the in-process rehearsal's clock engaged it in this thread
    sched = realtime.last_engaged() if args.clock == "realtime" else None
    if sched is not None:
        result.summary["scheduling"] = sched.as_dict()
        result.lines.append(f"  scheduling: {realtime.describe(sched.as_dict())}")
    sys.stdout.write("\n".join(result.lines) + "\n")
    sys.stdout.flush()
    try:
        if args.summary:
            write_summary(args.summary, result.summary)
        if args.history:
            write_history(args.history, result)
        if args.plots:
            write_plots(args.plots, result, model)
    except OSError as exc:
        sys.stderr.write(f"vcontroller rehearse: cannot write {exc.filename}: "
                         f"{exc.strerror}\n")
        return EXIT_ERROR
    return result.exit_status


def write_plots(out_dir: str, result, model) -> None:
    """--plots: hybrid/plots.py's PNGs, with the reference response when the model has one."""
    from vcontroller.hybrid.plots import write_plots as write
    from vcontroller.hybrid.reference import reference_response

    reference = reference_response(model) if model is not None else None
    write(result.history, out_dir, reference=reference, dof_names=result.dof_names,
          units=result.units, title=result.summary["station"])
