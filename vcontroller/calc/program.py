"""Run one calculation on its own, tick by tick: `vcontroller calc`, tests and benchmarks.

The station splices compiled calculations into its own generated tick function; this module
is the small host that does the same for a single script, with inputs given as constants or
per-tick columns.  The generated loop keeps every signal and state variable in locals and
writes them back to a state list between calls, so a run can be split into chunks.
"""

from __future__ import annotations

import itertools
import linecache
import sys
import traceback
import weakref
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

from vcontroller.calc.compiler import BUILTIN_SIGNALS, CalcUnit
from vcontroller.calc.diagnostics import Span
from vcontroller.calc.runtime import CalcFault, CalcRuntimeError, NoiseSource, helper_namespace
from vcontroller.calc.values import lit, quote

__all__ = ["CalcProgram", "RunFault", "format_value", "print_rows"]

_SERIAL = itertools.count(1)  # makes each program's code name unique, for linecache


def register_source(codename: str, text: str, owner: object) -> None:
    """Show ``text`` for ``codename`` in tracebacks and pdb until ``owner`` is collected.

    The code object's file name is a key of linecache only; an entry without a modification
    time is never re-read from disk.
    """
    linecache.cache[codename] = (len(text), None, text.splitlines(keepends=True), codename)
    weakref.finalize(owner, linecache.cache.pop, codename, None)

_HELPERS = tuple(helper_namespace())


@dataclass(slots=True)
class RunFault:
    """A run-time fault: where in the script, at which tick, and why."""

    tick: int
    span: Span | None
    message: str
    filename: str
    error: BaseException | None = field(default=None, compare=False, repr=False)

    def __str__(self) -> str:
        where = f"{self.filename}:{self.span.line}:{self.span.col}" if self.span else self.filename
        return f"{where}: run-time fault at tick {self.tick}: {self.message}"


class CalcProgram:
    """A compiled calculation with its own signal table and persistent state."""

    def __init__(
        self,
        unit: CalcUnit,
        rate: int,
        *,
        inputs: Mapping[str, float | Sequence[float]] | None = None,
        outputs: Sequence[str] | None = None,
        seed: int = 0,
        script_name: str = "",
    ):
        self.unit = unit
        self.rate = int(rate)
        self.filename = unit.filename
        inputs = dict(inputs or {})
        self.outputs = list(outputs) if outputs is not None else list(unit.writes)
        idents = dict(unit.signal_idents)
        for out in self.outputs:
            if out not in idents:
                raise KeyError(out)
        self.signal_names = list(idents)  # every signal the script touches
        self.state_names = [v.ident for v in unit.state]
        self._state: list = [v.init if not isinstance(v.init, list) else list(v.init)
                             for v in unit.state]
        self._signals: list[float] = [0.0] * len(self.signal_names)
        self._columns: list[tuple[str, list[float]]] = []
        ns: dict[str, object] = dict(helper_namespace())
        ns["_CalcFault"] = CalcFault
        key = zlib.crc32((script_name or unit.filename).encode("utf-8", "replace"))
        for ident, site in unit.noise:
            ns[ident] = NoiseSource(seed, (key, site))

        lines: list[str] = []
        notes: list[str] = []  # a comment per line, for the dumped and linecache'd source
        spans: dict[int, Span | None] = {}  # generated line number -> script span

        def add(code: str, indent: int, span: Span | None = None, note: str = "") -> None:
            lines.append("    " * indent + code)
            notes.append(note)
            spans[len(lines)] = span

        add("def _run(_S, _G, _k0, _n, _OUT, _every, _IN):", 0)
        for h in _HELPERS:
            add(f"{h} = _H_{h}", 1)
        for i, v in enumerate(unit.state):
            add(f"{v.ident} = _S[{i}]", 1, note=v.note)
        sig_ident = {n: idents[n] for n in self.signal_names}
        for i, n in enumerate(self.signal_names):
            add(f"{sig_ident[n]} = _G[{i}]", 1, note=f"signal {quote(n)}")
        column_idents = []
        for n in self.signal_names:
            if n in BUILTIN_SIGNALS or n not in inputs:
                continue
            value = inputs[n]
            ident = sig_ident[n]
            if isinstance(value, int | float):
                add(f"{ident} = {lit(float(value), 'real').code}", 1)  # inf/NaN too
            else:
                values = [float(v) for v in value]
                if not values:
                    raise ValueError(f"input column for {n!r} is empty")
                j = len(self._columns)
                self._columns.append((n, values))
                add(f"_c{j}, _c{j}n, _c{j}last = _IN[{j}], len(_IN[{j}]), _IN[{j}][-1]", 1)
                column_idents.append((ident, j))
        out_tuple = ", ".join(sig_ident[o] for o in self.outputs)
        add("_fault = None", 1)
        add("_k = _k0", 1)
        add("try:", 1)
        add("for _k in range(_k0, _k0 + _n):", 2)
        if "Time" in sig_ident:
            add(f"{sig_ident['Time']} = _k / {float(self.rate)!r}", 3)
        if "System Tick Count" in sig_ident:
            add(f"{sig_ident['System Tick Count']} = _float(_k)", 3)
        for ident, j in column_idents:
            add(f"{ident} = _c{j}[_k] if _k < _c{j}n else _c{j}last", 3)
        names = unit.names()
        for k, (indent, code, span) in enumerate(unit.lines):
            add(code, 3 + indent, span, unit.line_note(k, names))
        add("if _k % _every == 0:", 3)
        add(f"_OUT.append((_k, {out_tuple}{',' if len(self.outputs) == 1 else ''}))", 4)
        add("else:", 2)
        add("_k = _k0 + _n", 3)
        add("except _CalcFault as _f:", 1)
        add("_fault = (_k, _f.args[0])", 2)
        add("except Exception as _x:", 1)
        add("_fault = (_k, _x)", 2)
        for i, ident in enumerate(self.state_names):
            add(f"_S[{i}] = {ident}", 1)
        for i, n in enumerate(self.signal_names):
            add(f"_G[{i}] = {sig_ident[n]}", 1)
        add("return _k, _fault", 1)
        # What runs is built from the tree only (no script text, see docs/calc-language.md,
        # Safety); the annotated copy, with the script's names in comments, is only shown.
        self.source = "\n".join(lines) + "\n"
        self.annotated_source = "".join(
            f"{code}  # {note}\n" if note else f"{code}\n"
            for code, note in zip(lines, notes, strict=True)
        )
        self.span_table = {k: span for k, span in spans.items() if span is not None}
        self.codename = f"<calc {script_name or unit.filename}#{next(_SERIAL)}>"
        self._codename = self.codename
        for h in _HELPERS:
            ns[f"_H_{h}"] = ns[h]
        exec(compile(self.source, self.codename, "exec"), ns)  # built from the tree only
        register_source(self.codename, self.annotated_source, self)
        self._run = ns["_run"]
        self.tick = 0
        self.fault: RunFault | None = None

    def value(self, name: str) -> float:
        return self._signals[self.signal_names.index(name)]

    def run(self, ticks: int, every: int = 1, out: list | None = None) -> list:
        """Run ``ticks`` ticks; returns the output rows (tick, values...) of every K-th tick.

        On a run-time fault the rows before it are returned and ``self.fault`` says why; the
        calculation then stays stopped, as on the 793.
        """
        rows: list = [] if out is None else out
        if self.fault is not None or ticks <= 0:
            return rows
        columns = [c for _, c in self._columns]
        k, fault = self._run(self._state, self._signals, self.tick, ticks, rows, every, columns)
        self.tick = k
        if fault is not None:  # the faulting tick's row was never appended
            self.fault = self._describe(*fault)
        return rows

    def _describe(self, tick: int, what) -> RunFault:
        if isinstance(what, int):
            site = self.unit.faults[what]
            return RunFault(tick, site.span, site.message, self.filename)
        span = None
        tb = what.__traceback__
        for frame, lineno in traceback.walk_tb(tb):
            if frame.f_code.co_filename == self._codename:
                span = self.span_table.get(lineno)
        message = str(what) or type(what).__name__
        if not isinstance(what, CalcRuntimeError | ArithmeticError | ValueError | IndexError |
                          TypeError):
            message = f"{type(what).__name__}: {message}"
        return RunFault(tick, span, message, self.filename, what)


def format_value(v: float) -> str:
    """Full double precision, shortest round-trip form."""
    return repr(float(v))


def print_rows(rows: list, rate: int, stream=sys.stdout) -> None:
    write = stream.write
    r = float(rate)
    for row in rows:
        k = row[0]
        write(f"{k},{k / r!r}," + ",".join(repr(float(v)) for v in row[1:]) + "\n")
