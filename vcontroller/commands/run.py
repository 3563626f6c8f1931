"""`vcontroller run STATION.toml`: run a virtual station at its system rate.

A thin user of the Python API (vcontroller/api.py): it turns the arguments into a
``Station`` (``from_file`` with the overrides and the seed), its served ports and console
(``serve(background=False)``), a recording (``start_recording``), runs the loop in this
thread (single-threaded, as loop/runner.py says) and prints ``report``'s summary.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path

from vcontroller.loop.exit_status import (
    EXIT_ERROR,
    EXIT_OK,
    EXIT_RECORDING_LOST,
    EXIT_STATION_FAULT,
)

__all__ = ["EXIT_ERROR", "EXIT_OK", "EXIT_RECORDING_LOST", "EXIT_STATION_FAULT",
           "add_arguments", "run"]

EPILOG = """\
how a run ends:
  --duration S ends the run after S s of simulated time, with either clock.  With the fast
  clock and hybrid ports open, simulated time advances as the connected clients ask; while no
  client is connected the fast clock runs freely to the end of the duration (the channels a
  port owns hold their command).  Without --duration the run ends on Ctrl-C or SIGTERM, and
  with ports open the fast clock waits for clients.  --until-done ends it once a hybrid or
  CSI client has connected and the last one has left (a genericClient's DIE at the end of
  its analysis, or a closed connection), as OpenFresco's SimAppSiteServer does.

exit status:
  0  the run ended as asked (--duration, Ctrl-C, SIGTERM) without a station fault
  1  the station file, the ports or the recording could not be set up (or, with
     --require-rt, the real-time scheduling)
  3  a station fault: a calculation's run-time fault, an interlock, or a limit whose action
     is "interlock", "station power off" or "program stop" tripped during the run
  4  the recording was lost (its writer process died); the file keeps the rows written
     before, and the run itself went on to its end
  A station fault (3) takes precedence over a lost recording (4).  See docs/running.md.

real-time scheduling (docs/realtime.md):
  --rt-priority N runs the real-time loop's thread under SCHED_FIFO at priority N (1-99) with
  its memory locked; --cpu N pins it to CPU N.  What the system refuses is said in one line
  (and how to allow it) and the run goes on with normal scheduling; --require-rt makes that
  exit status 1 instead.
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.epilog = EPILOG
    p.formatter_class = argparse.RawDescriptionHelpFormatter
    p.add_argument("station", metavar="STATION.toml")
    p.add_argument("--clock", choices=("realtime", "fast"), default="realtime",
                   help="realtime: ticks paced by the wall clock; fast: simulated time as fast "
                   "as the CPU allows (deterministic for a seed)")
    p.add_argument("--strategy", choices=("sleep", "sleep-spin", "spin"), default="sleep-spin",
                   help="how the real-time clock waits for a deadline (default sleep-spin)")
    p.add_argument("--until-done", action="store_true",
                   help="end the run once a hybrid or CSI client has connected and the last "
                   "one has left")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="simulated seconds to run (default: until Ctrl-C or SIGTERM); with "
                   "ports open and no client connected the fast clock runs freely to the end")
    p.add_argument("--record", metavar="FILE.h5", help="record signals to an HDF5 file")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a station-file value by its dotted path (TOML value)")
    p.add_argument("--seed", type=int, default=None, help="noise seed (overrides station.seed)")
    p.add_argument("--quiet", "-q", action="store_true", help="no live status line")
    g = p.add_argument_group("hybrid ports and console")
    g.add_argument("--port", type=int, default=None, metavar="N",
                   help="the first [[ports]] entry's port number (0: any free port)")
    g.add_argument("--protocol", choices=("genericclient", "shadowsite", "generictcp", "csi"),
                   default=None, help="the first [[ports]] entry's protocol")
    g.add_argument("--udp", action="store_true", help="put a genericclient port on UDP")
    g.add_argument("--bind", default=None, metavar="ADDR",
                   help="address the ports and console bind to (default 127.0.0.1)")
    g.add_argument("--no-ports", action="store_true",
                   help="do not serve the station's [[ports]] (a run with its own command)")
    g.add_argument("--console", default=None, metavar="SPEC",
                   help="serve the console: tcp:PORT, pty, or a pyserial URL")
    p.add_argument("--time-scale", type=float, default=None, metavar="X",
                   help="run the hybrid test X times slower: each port's ramp_time (and a "
                   "predictor-corrector's substeps) times X, as [integrator] time_scale does "
                   "in rehearse (docs/methods/predictor-corrector.md)")
    p.add_argument("--summary-json", metavar="FILE",
                   help="write the run summary (ticks, lateness, faults) as JSON")
    add_realtime_arguments(p)


def add_realtime_arguments(p: argparse.ArgumentParser) -> None:
    """--rt-priority, --cpu, --require-rt (vcontroller.loop.realtime; docs/realtime.md)."""
    g = p.add_argument_group("real-time scheduling (docs/realtime.md)")
    g.add_argument("--rt-priority", metavar="N", default=None,
                   help="run the real-time loop under SCHED_FIFO at priority N (1-99), memory "
                   "locked; not with --strategy spin")
    g.add_argument("--cpu", metavar="N", default=None,
                   help="pin the real-time loop to CPU N")
    g.add_argument("--require-rt", action="store_true",
                   help="stop (exit status 1) if the system refuses --rt-priority or --cpu, "
                   "instead of going on with normal scheduling")


def configure_realtime(args: argparse.Namespace, command: str) -> bool:
    """Check and configure the scheduling options; False (message written): exit status 1.

    With --require-rt the request is tried at once (and undone), so a refusal stops the
    command before it opens anything; otherwise the loop says what was refused when it starts.
    """
    from vcontroller.loop import realtime

    try:
        request = realtime.parse_request(args.rt_priority, args.cpu, args.require_rt,
                                         args.strategy, args.clock)
    except ValueError as exc:
        sys.stderr.write(f"vcontroller {command}: {exc}\n")
        return False
    refused = realtime.probe(request) if request.require else []
    if refused:
        sys.stderr.write(f"vcontroller {command}: {realtime.refusal_line(refused, True)}\n")
        return False
    realtime.configure(request, lambda line: sys.stderr.write(f"vcontroller {command}: "
                                                              f"{line}\n"))
    return True


def effective_overrides(overrides: list[str], seed: int | None) -> list[str]:
    """The --set list the station is loaded with: the given ones, then --seed."""
    return [*overrides, *([f"station.seed={seed}"] if seed is not None else [])]


def load_station(station: str, overrides: list[str], seed: int | None, log=None):
    """Station file -> ``Station`` (start-up hydraulics not yet requested); errors print
    and raise SystemExit(1)."""
    from vcontroller.api import Station, StationBuildError, StationConfigError

    try:
        st = Station.from_file(station, overrides, seed, log=log, startup=False)
    except StationConfigError as exc:
        sys.stderr.write("\n".join(exc.problems) + "\n")
        raise SystemExit(1) from None
    except StationBuildError as exc:
        if exc.rendered:
            sys.stderr.write(exc.rendered + "\n")
        sys.stderr.write("\n".join(p for p in exc.problems if not p.endswith("has errors"))
                         + "\n")
        raise SystemExit(1) from None
    if st.diagnostics:
        sys.stderr.write(st.diagnostics + "\n")
    return st


def command_line() -> str:
    """This process's command line as a shell would take it (provenance of a recording)."""
    return shlex.join(["vcontroller", *sys.argv[1:]])


def port_overrides(args: argparse.Namespace, station: str) -> list[str]:
    """--port/--protocol/--udp/--bind as --set overrides of the first [[ports]] entry."""
    sets = []
    if args.port is not None:
        sets.append(f"ports[0].port={args.port}")
    if args.protocol is not None:
        sets.append(f'ports[0].protocol="{args.protocol}"')
    if args.udp:
        sets.append("ports[0].udp=true")
    if args.bind is not None:
        sets.append(f'ports[0].bind="{args.bind}"')
    return sets


def open_services(station, args: argparse.Namespace):
    """The station's ports and console served (loop in this thread); None: nothing to serve.

    Raises StationConfigError when a port or the console cannot be opened.
    """
    cfg = station.runtime.cfg
    serve_ports = bool(cfg.ports) and not args.no_ports
    console = args.console or (f"tcp:{cfg.console.tcp}" if cfg.console.tcp is not None
                               else cfg.console.serial)
    if not serve_ports and not console:
        return None
    server = station.serve(port=None, protocol=None, clock=args.clock, console=console or None,
                           bind=args.bind, ports=serve_ports, background=False,
                           strategy=args.strategy)
    if console == "pty":
        sys.stdout.write(f"console pty {server.console_pty}\n")
    elif server.console_port is not None:  # tcp:PORT; with tcp:0 the port the OS chose
        sys.stdout.write(f"console tcp {server.console_port}\n")
    for protocol, port in server.listening:
        sys.stdout.write(f"listening {protocol} {port}\n")
    sys.stdout.flush()
    return server



def slow_ports(runtime, scale: float) -> None:
    """``--time-scale``: each port's ramp_time (and a predictor-corrector's substeps) times
    ``scale``, so a model step takes ``scale`` times its station time; a ramp_time of 0 (the
    trial in one tick) counts as that tick."""
    tick = 1.0 / runtime.system_rate
    for pc in runtime.cfg.ports:
        if pc.command == "predictor-corrector":
            base = pc.substeps or max(10, round(pc.ramp_time * runtime.system_rate))
            pc.substeps = round(base * scale)
        pc.ramp_time = max(pc.ramp_time, tick) * scale

def run(args: argparse.Namespace) -> int:
    from vcontroller.api import StationConfigError, StationError, report
    from vcontroller.loop.runner import StatusLine

    if not configure_realtime(args, "run"):
        return EXIT_ERROR
    sets = list(args.set)
    if any(v is not None for v in (args.port, args.protocol, args.bind)) or args.udp:
        sets += port_overrides(args, args.station)
    station = load_station(args.station, sets, args.seed)
    runtime = station.runtime
    if (args.port is not None or args.protocol or args.udp) and not runtime.cfg.ports:
        sys.stderr.write(f"vcontroller run: {args.station} has no [[ports]] entry for --port, "
                         "--protocol or --udp to change\n")
        return EXIT_ERROR
    if args.until_done and (args.no_ports or not runtime.cfg.ports):
        sys.stderr.write(f"vcontroller run: --until-done waits for hybrid clients, and "
                         f"{args.station} serves no [[ports]] here\n")
        return EXIT_ERROR
    if args.time_scale is not None:  # station seconds per model second, as in rehearse
        if not args.time_scale > 0:
            sys.stderr.write("vcontroller run: --time-scale must be a positive number\n")
            return EXIT_ERROR
        slow_ports(runtime, args.time_scale)
    try:
        server = open_services(station, args)
    except StationConfigError as exc:  # "cannot open the ports: ..."
        sys.stderr.write(f"vcontroller run: {exc}\n")
        return EXIT_ERROR
    recorder = None
    if args.record:
        # the fast clock waits for the writer (every row kept, runs reproducible); real time
        # never waits for a disk and drops a block instead (counted and reported)
        try:
            recorder = station.start_recording(
                args.record, on_full="wait" if args.clock == "fast" else "drop",
                command_line=command_line())
        except StationError as exc:  # "cannot record to FILE: ..."
            if server is not None:
                server.stop()
            sys.stderr.write(f"vcontroller run: {exc}\n")
            return EXIT_ERROR
    status = None if args.quiet else StatusLine(runtime)
    from vcontroller.ports import predictor

    opened = getattr(server, "_opened", [])
    if status is not None and any(getattr(p, "substeps", None) for p in opened):
        status.extra = lambda: predictor.status_text(opened)
    station.startup()
    from vcontroller.loop.realtime import RealtimeRefused, describe

    try:
        if server is not None:
            result = server.run(args.duration, status=status, until_done=args.until_done)
        else:
            result = station.run_loop(args.clock, args.duration, strategy=args.strategy,
                                      status=status)
    except RealtimeRefused as exc:  # refused between the check and the loop's start
        sys.stderr.write(f"vcontroller run: {exc}\n")
        return EXIT_ERROR
    finally:
        if server is not None:
            server.stop()
        recording_error = station.stop_recording()
    rep = report(runtime, args.clock, result, args.record, recorder, recording_error)
    sched = (result.lateness or {}).get("scheduling")
    if sched:  # beside the late-tick figures
        rep.lines.insert(2 if len(rep.lines) > 1 else 1, f"  scheduling: {describe(sched)}")
    figures = predictor.port_figures(opened)
    if figures:  # the predictor-corrector ports' counters, before exit_status
        rep.lines[1:1] = predictor.summary_lines(figures, runtime.system_rate)
        rep.summary = {**{k: v for k, v in rep.summary.items() if k != "exit_status"},
                       "predictor_corrector": figures, "exit_status": rep.exit_status}
    sys.stderr.write("\n".join(rep.lines) + "\n")
    if args.summary_json:
        Path(args.summary_json).write_text(json.dumps(rep.summary, indent=2) + "\n")
    return rep.exit_status
