"""`vcontroller run STATION.toml`: run a virtual station at its system rate."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("station", metavar="STATION.toml")
    p.add_argument("--clock", choices=("realtime", "fast"), default="realtime",
                   help="realtime: ticks paced by the wall clock; fast: simulated time as fast "
                   "as the CPU allows (deterministic for a seed)")
    p.add_argument("--strategy", choices=("sleep", "sleep-spin", "spin"), default="sleep-spin",
                   help="how the real-time clock waits for a deadline (default sleep-spin)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="seconds to run (default: until Ctrl-C or SIGTERM)")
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


def load_runtime(station: str, overrides: list[str], seed: int | None, log=None):
    """Station file -> running StationRuntime; errors print and raise SystemExit(1)."""
    from vcontroller.station.build import StationBuildError, build_station
    from vcontroller.station.config import StationConfigError, load_station
    from vcontroller.station.runtime import StationRuntime

    sets = list(overrides)
    if seed is not None:
        sets.append(f"station.seed={seed}")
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


def start_recording(runtime, path: str, fast: bool = False):
    """Spawn the HDF5 writer and attach a preallocated block buffer to the station."""
    import numpy as np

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

    sets = list(args.set)
    if any(v is not None for v in (args.port, args.protocol, args.bind)) or args.udp:
        sets += port_overrides(args, args.station)
    runtime = load_runtime(args.station, sets, args.seed)
    if (args.port is not None or args.protocol or args.udp) and not runtime.cfg.ports:
        sys.stderr.write(f"vcontroller run: {args.station} has no [[ports]] entry for --port, "
                         "--protocol or --udp to change\n")
        return 1
    try:
        hub, _ports = open_services(runtime, args)
    except (OSError, ValueError) as exc:
        sys.stderr.write(f"vcontroller run: cannot open the ports: {exc}\n")
        return 1
    services = [hub] if hub is not None else []
    recorder = None
    if args.record:
        try:
            recorder = start_recording(runtime, args.record, fast=args.clock == "fast")
        except Exception as exc:
            sys.stderr.write(f"vcontroller run: cannot record to {args.record}: {exc}\n")
            return 1
    status = None if args.quiet else StatusLine(runtime)
    runtime.start()
    try:
        if args.clock == "fast":
            result = run_fast(runtime, args.duration, services, status=status)
        else:
            result = run_realtime(runtime, args.duration, args.strategy, services, status=status)
    finally:
        if hub is not None:
            hub.close()
        if runtime.recording is not None:
            runtime.recording.flush()
        if recorder is not None:
            recorder.close()
    summary = {
        "station": runtime.name,
        "clock": args.clock,
        "ticks": result.ticks,
        "simulated_s": round(result.sim_s, 6),
        "wall_s": round(result.wall_s, 3),
        "stopped_by": result.stopped_by,
        "faults": result.faults,
        "interlocks": runtime.interlocks(),
        "limit_trips": runtime.trip_count,
    }
    if result.lateness:
        summary["lateness"] = result.lateness
    if recorder is not None:
        summary["recording"] = {"path": args.record, "rows": recorder.rows_written,
                                "dropped_rows": recorder.dropped_rows}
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
    sys.stderr.write("\n".join(lines) + "\n")
    if args.summary_json:
        Path(args.summary_json).write_text(json.dumps(summary, indent=2) + "\n")
    return 0
