"""`vcontroller calc FILE ...`: run one calculation on its own and print CSV.

With ``--dump-source`` it prints the Python generated for the script instead: the function the
runner executes, each state slot, signal and tick line with a comment naming what it is in the
script (the same text tracebacks and pdb show for the generated code).
"""

from __future__ import annotations

import argparse
import csv
import json
import sys

__all__ = [
    "CHUNK",
    "UsageError",
    "add_arguments",
    "parse_assignment",
    "parse_number",
    "parse_param",
    "read_inputs_csv",
    "run",
]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The `vcontroller calc` options."""
    parser.add_argument("file", metavar="FILE")
    parser.add_argument("--rate", type=int, default=1024, metavar="HZ", help="system rate (1024)")
    parser.add_argument("--ticks", type=int, default=None, metavar="N",
                   help="ticks to run (required unless --dump-source)")
    parser.add_argument("--dump-source", action="store_true",
                   help="print the generated Python (names in comments) instead of running")
    parser.add_argument("--input", action="append", default=[], metavar="NAME=VALUE",
                   help="a constant input signal (repeatable)")
    parser.add_argument("--inputs", metavar="FILE.csv",
                   help="input signals per tick: header = signal names, row k = tick k; "
                   "the last row holds after the end")
    parser.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="a calculation parameter; arrays as 'b=[1, -0.5]' (repeatable)")
    parser.add_argument("--output", action="append", default=None, metavar="NAME",
                   help="print only these signals (repeatable; default: all it writes)")
    parser.add_argument("--every", type=int, default=1, metavar="K", help="print every K-th tick")
    parser.add_argument("--seed", type=int, default=0, metavar="S", help="noise seed (0)")
    parser.add_argument("--budget", type=int, default=None, metavar="OPS",
                   help="per-tick operation budget for loops (the watchdog)")


CHUNK = 1 << 16


class UsageError(Exception):
    """A bad command-line argument: reported in one line, exit status 2."""


def parse_assignment(text: str, what: str) -> tuple[str, str]:
    name, sep, value = text.rpartition("=")
    name = name.strip().strip('"')
    if not sep or not name:
        raise UsageError(f"{what} {text!r}: expected NAME=VALUE")
    return name, value.strip()


def parse_number(text: str, what: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise UsageError(f"{what}: {text!r} is not a number") from None


def parse_param(text: str) -> tuple[str, float | tuple[float, ...]]:
    name, value = parse_assignment(text, "--param")
    if value.startswith("["):
        try:
            items = json.loads(value)
            if not isinstance(items, list) or not items:
                raise ValueError
            return name, tuple(float(v) for v in items)
        except (ValueError, TypeError):
            raise UsageError(f"--param {name}: {value!r} is not a list of numbers") from None
    return name, parse_number(value, f"--param {name}")


def read_inputs_csv(path: str) -> dict[str, list[float]]:
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            rows = list(csv.reader(fh))
    except (OSError, UnicodeDecodeError) as exc:
        raise UsageError(f"--inputs {path}: {exc}") from None
    rows = [r for r in rows if r and not (len(r) == 1 and not r[0].strip())]
    if not rows:
        raise UsageError(f"--inputs {path}: the file is empty")
    header = [h.strip() for h in rows[0]]
    if len(set(header)) != len(header):
        raise UsageError(f"--inputs {path}: repeated column names in the header")
    columns: dict[str, list[float]] = {h: [] for h in header}
    for lineno, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            raise UsageError(
                f"{path}:{lineno}: {len(row)} values for {len(header)} columns"
            )
        for h, cell in zip(header, row, strict=True):
            columns[h].append(parse_number(cell.strip(), f"{path}:{lineno} ({h})"))
    if len(rows) < 2:
        raise UsageError(f"--inputs {path}: no data rows after the header")
    return columns


def run(args: argparse.Namespace) -> int:
    from vcontroller.calc import compile_file
    from vcontroller.calc.program import CalcProgram, print_rows

    err = sys.stderr
    try:
        dump = getattr(args, "dump_source", False)
        if args.rate <= 0:
            raise UsageError("--rate must be a positive number of ticks per second")
        if args.ticks is None and not dump:
            raise UsageError("the following arguments are required: --ticks")
        if args.ticks is not None and args.ticks < 0:
            raise UsageError("--ticks must not be negative")
        if args.every < 1:
            raise UsageError("--every must be at least 1")
        params = dict(parse_param(p) for p in args.param)
        inputs: dict[str, float | list[float]] = {}
        if args.inputs:
            inputs.update(read_inputs_csv(args.inputs))
        for item in args.input:
            name, value = parse_assignment(item, "--input")
            inputs[name] = parse_number(value, f"--input {name}")
    except UsageError as exc:
        err.write(f"vcontroller calc: error: {exc}\n")
        return 2

    result = compile_file(args.file, rate=args.rate, params=params, budget=args.budget)
    if result.bag.items:
        err.write(result.bag.render() + "\n")
    if not result.ok:
        return 1
    unit = result.unit
    for name in inputs:
        if name in unit.writes:
            err.write(f"vcontroller calc: error: input \"{name}\" is a signal the script writes\n")
            return 2
        if name not in unit.reads:
            err.write(f"vcontroller calc: warning: input \"{name}\" is not read by the script\n")
    for name in unit.reads:
        if name not in inputs and name not in unit.writes and name not in ("Time",
                                                                           "System Tick Count"):
            err.write(f"vcontroller calc: warning: signal \"{name}\" has no input; it reads 0\n")
    outputs = args.output if args.output is not None else list(unit.writes)
    for name in outputs:
        if name not in unit.signal_idents:
            known = ", ".join(f'"{w}"' for w in unit.writes) or "none"
            err.write(f"vcontroller calc: error: --output \"{name}\" is not a signal of the "
                      f"script (it writes: {known})\n")
            return 2
    program = CalcProgram(unit, args.rate, inputs=inputs, outputs=outputs, seed=args.seed,
                          script_name=args.file)
    out = sys.stdout
    if dump:
        out.write(f"# {program.codename}: generated from {args.file!r} at {args.rate} Hz\n")
        out.write(program.annotated_source)
        out.flush()
        return 0
    csv.writer(out, lineterminator="\n").writerow(["tick", "time", *outputs])
    remaining = args.ticks
    while remaining > 0 and program.fault is None:
        n = min(CHUNK, remaining)
        rows = program.run(n, args.every)
        print_rows(rows, args.rate, out)
        remaining -= n
    out.flush()
    if program.fault is not None:
        err.write(f"{program.fault}\n")
        return 3
    return 0
