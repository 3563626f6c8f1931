"""`vcontroller run STATION.toml`: run a virtual station at its system rate."""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path

__all__ = [
    "EPILOG",
    "EXIT_ERROR",
    "EXIT_OK",
    "EXIT_RECORDING_LOST",
    "EXIT_STATION_FAULT",
    "add_arguments",
    "close_recording",
    "command_line",
    "effective_overrides",
    "hybrid_clients",
    "load_runtime",
    "open_services",
    "port_overrides",
    "run",
    "start_recording",
]

EXIT_OK = 0
EXIT_ERROR = 1  # the station file, the ports or the recording could not be set up
EXIT_STATION_FAULT = 3  # a calculation fault, an interlock or a stopping limit (docs/running.md)
EXIT_RECORDING_LOST = 4  # the recording writer died; the file keeps what it wrote before

EPILOG = """\
how a run ends:
  --duration S ends the run after S s of simulated time, with either clock.  With the fast
  clock and hybrid ports open, simulated time advances as the connected clients ask; while no
  client is connected the fast clock runs freely to the end of the duration (the channels a
  port owns hold their command).  Without --duration the run ends on Ctrl-C or SIGTERM, and
  with ports open the fast clock waits for clients.

exit status:
  0  the run ended as asked (--duration, Ctrl-C, SIGTERM) without a station fault
  1  the station file, the ports or the recording could not be set up
  3  a station fault: a calculation's run-time fault, an interlock, or a limit whose action
     is "interlock", "station power off" or "program stop" tripped during the run
  4  the recording was lost (its writer process died); the file keeps the rows written
     before, and the run itself went on to its end
  A station fault (3) takes precedence over a lost recording (4).  See docs/running.md.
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
    p.add_argument("--summary-json", metavar="FILE",
                   help="write the run summary (ticks, lateness, faults) as JSON")


def effective_overrides(overrides: list[str], seed: int | None) -> list[str]:
    """The --set list load_runtime applies: the given ones, then --seed."""
    return [*overrides, *([f"station.seed={seed}"] if seed is not None else [])]


def load_runtime(station: str, overrides: list[str], seed: int | None, log=None):
    """Station file -> running StationRuntime; errors print and raise SystemExit(1)."""
    from vcontroller.station.build import StationBuildError, build_station
    from vcontroller.station.config import StationConfigError, load_station
    from vcontroller.station.runtime import StationRuntime

    sets = effective_overrides(overrides, seed)
    try:
        cfg = load_station(station, sets)
        program = build_station(cfg)
    except StationConfigError as exc:
        sys.stderr.write("\n".join(exc.problems) + "\n")
        raise SystemExit(1) from None
    except StationBuildError as exc:
        if exc.rendered:
            sys.stderr.write(exc.rendered + "\n")
        sys.stderr.write("\n".join(p for p in exc.problems if not p.endswith("has errors"))
                         + "\n")
        raise SystemExit(1) from None
    for bag in program.bags:
        if bag.items:
            sys.stderr.write(bag.render() + "\n")
    return StationRuntime(program, log=log)


def start_recording(runtime, path: str, fast: bool = False, overrides: list[str] | None = None,
                    command_line: str = ""):
    """Spawn the HDF5 writer and attach a preallocated block buffer to the station.

    The file's attributes hold the recording's provenance (vcontroller.record.provenance):
    the station as it ran after every override, the overrides, the seed, the command line.
    """
    import numpy as np

    from vcontroller.record.provenance import to_toml
    from vcontroller.record.recorder import Recorder
    from vcontroller.station.runtime import RecordingBuffer

    prog = runtime.program
    names = prog.recorded
    meta = [(n, prog.signals[n].unit, prog.signals[n].dimension) for n in names]
    attrs = {
        "station": prog.cfg.name,
        "system_units": "mm, kN, s",
        "station_file": prog.cfg.text,
        "station_path": str(prog.cfg.path),
        "seed": prog.cfg.seed,
        "station_effective": to_toml(prog.cfg.raw),
        "overrides": json.dumps(list(overrides or [])),
        "command_line": command_line,
    }
    # the fast clock waits for the writer (every row kept, runs reproducible); real time never
    # waits for a disk and drops a block instead (counted and reported)
    recorder = Recorder(path, meta, runtime.system_rate, decimation=runtime.every,
                        attrs=attrs, overwrite=True, on_full="wait" if fast else "drop")
    recorder.start()
    cols = 1 + len(names)
    rows = recorder.slot_rows

    def sink(view: memoryview, n: int) -> None:
        block = np.frombuffer(view, dtype="<f8").reshape(n, cols)
        recorder.write_decimated(block, n)

    runtime.attach_recording(RecordingBuffer(cols, rows, sink))
    return recorder


def command_line() -> str:
    """This process's command line as a shell would take it (provenance of a recording)."""
    return shlex.join(["vcontroller", *sys.argv[1:]])


def hybrid_clients(ports) -> int:
    """Clients connected to the station's hybrid and CSI ports (not the console)."""
    n = 0
    for p in ports:
        n += len(getattr(p, "clients", ())) + len(getattr(p, "conns", ()))
    return n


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


def open_services(runtime, args: argparse.Namespace):
    """The hub with the station's ports and the console; None when there is nothing to serve."""
    from vcontroller.ports.console import Console
    from vcontroller.ports.server import open_ports
    from vcontroller.ports.transport import Hub

    cfg = runtime.cfg
    if getattr(args, "no_ports", False):
        cfg.ports = []
    console = args.console or (f"tcp:{cfg.console.tcp}" if cfg.console.tcp is not None
                               else cfg.console.serial)
    if not cfg.ports and not console:
        return None, []
    hub = Hub(log=runtime.log)
    ports = open_ports(hub, runtime, cfg.ports, runtime.log)
    if console:
        bind = args.bind or cfg.console.bind
        con = Console(hub, runtime, console, bind=bind, log=runtime.log)
        if console == "pty":
            sys.stdout.write(f"console pty {con.name}\n")
            sys.stdout.flush()
        elif con.port is not None:  # tcp:PORT; with tcp:0 this is the port the OS chose
            sys.stdout.write(f"console tcp {con.port}\n")
            sys.stdout.flush()
    for p in ports:
        sys.stdout.write(f"listening {p.cfg.protocol} {p.port}\n")
    sys.stdout.flush()
    return hub, ports


def run(args: argparse.Namespace) -> int:
    from vcontroller.loop.runner import StatusLine, run_fast, run_realtime
    from vcontroller.loop.watch import GrowthWatch

    sets = list(args.set)
    if any(v is not None for v in (args.port, args.protocol, args.bind)) or args.udp:
        sets += port_overrides(args, args.station)
    runtime = load_runtime(args.station, sets, args.seed)
    if (args.port is not None or args.protocol or args.udp) and not runtime.cfg.ports:
        sys.stderr.write(f"vcontroller run: {args.station} has no [[ports]] entry for --port, "
                         "--protocol or --udp to change\n")
        return EXIT_ERROR
    try:
        hub, ports = open_services(runtime, args)
    except (OSError, ValueError) as exc:
        sys.stderr.write(f"vcontroller run: cannot open the ports: {exc}\n")
        return EXIT_ERROR
    services = [hub] if hub is not None else []
    recorder = None
    if args.record:
        try:
            recorder = start_recording(runtime, args.record, fast=args.clock == "fast",
                                       overrides=effective_overrides(sets, args.seed),
                                       command_line=command_line())
        except Exception as exc:
            if hub is not None:
                hub.close()
            sys.stderr.write(f"vcontroller run: cannot record to {args.record}: {exc}\n")
            return EXIT_ERROR
    status = None if args.quiet else StatusLine(runtime)
    watch = GrowthWatch(runtime, runtime.log)
    runtime.start()
    try:
        if args.clock == "fast":
            result = run_fast(runtime, args.duration, services, status=status,
                              clients=lambda: hybrid_clients(ports), watch=watch)
        else:
            result = run_realtime(runtime, args.duration, args.strategy, services,
                                  status=status, watch=watch)
    finally:
        if hub is not None:
            hub.close()
        if runtime.recording is not None:
            runtime.recording.flush()
        recording_error = close_recording(recorder)
    summary = {
        "station": runtime.name,
        "clock": args.clock,
        "ticks": result.ticks,
        "simulated_s": round(result.sim_s, 6),
        "wall_s": round(result.wall_s, 3),
        "stopped_by": result.stopped_by,
        "faults": result.faults,
        "interlocks": runtime.interlocks(),
        "interlocks_during_run": result.interlocks,
        "stopping_limits": result.stops,
        "limit_trips": runtime.trip_count,
        "growing_oscillations": result.oscillations,
    }
    if result.lateness:
        summary["lateness"] = result.lateness
    if recorder is not None:
        summary["recording"] = {"path": args.record, "rows": recorder.rows_written,
                                "dropped_rows": recorder.dropped_rows,
                                "error": recording_error}
    lines = [f"{runtime.name}: {result.ticks} ticks, {result.sim_s:.3f} s simulated in "
             f"{result.wall_s:.3f} s ({result.stopped_by})"]
    if result.lateness:
        lat = result.lateness
        lines.append(f"  real time ({lat['strategy']}): {lat['late_ticks']} late ticks of "
                     f"{lat['ticks']} ({lat['late_fraction']:.2e}); lateness p50 "
                     f"{lat['lateness_p50_us']:.0f} us, p99 {lat['lateness_p99_us']:.0f} us, max "
                     f"{lat['lateness_max_us']:.0f} us")
    if runtime.interlocks():
        lines.append("  interlocked: " + "; ".join(runtime.interlocks()))
    code = EXIT_OK
    if recording_error is not None:
        lines.append(f"  recording lost: {recording_error}; {args.record} keeps the "
                     f"{recorder.rows_written} rows written before (vcontroller plot reads it; "
                     "vcontroller.record.repair_recording makes a plain-HDF5 copy)")
        code = EXIT_RECORDING_LOST
    if result.station_fault:
        what = [f"{len(result.faults)} calculation fault(s)"] if result.faults else []
        what += [f"interlock ({c})" for c in result.interlocks]
        what += [f"limit {s}" for s in result.stops]
        lines.append("  station fault: " + "; ".join(what))
        code = EXIT_STATION_FAULT
    sys.stderr.write("\n".join(lines) + "\n")
    if args.summary_json:
        summary["exit_status"] = code
        Path(args.summary_json).write_text(json.dumps(summary, indent=2) + "\n")
    return code


def close_recording(recorder) -> str | None:
    """Finish the recording; the writer's failure as a message (None when it went well)."""
    if recorder is None:
        return None
    from vcontroller.record.recorder import RecorderError

    try:
        recorder.close()
    except RecorderError as exc:
        return str(exc)
    return recorder.error
