"""The 793-style calculation language: parse, check and compile calculation scripts.

A small facade in the manner of lark's: ``compile_source`` / ``compile_file`` give a
``CalcResult`` with the compiled unit (or None) and every diagnostic; ``CalcProgram`` runs a
compiled unit on its own.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

from vcontroller.calc.builtins import BUILTIN_FUNCTIONS
from vcontroller.calc.compiler import BUILTIN_SIGNALS, CalcContext, CalcUnit, compile_program
from vcontroller.calc.diagnostics import CalcCompileError, Diagnostic, DiagnosticBag, Span
from vcontroller.calc.pragmas import Pragmas, scan_pragmas

__all__ = [
    "BUILTIN_FUNCTIONS",
    "BUILTIN_SIGNALS",
    "CalcCompileError",
    "CalcContext",
    "CalcResult",
    "CalcUnit",
    "Diagnostic",
    "DiagnosticBag",
    "Pragmas",
    "Span",
    "compile_file",
    "compile_source",
    "read_script",
]


@dataclass(slots=True)
class CalcResult:
    unit: CalcUnit | None
    bag: DiagnosticBag
    pragmas: Pragmas
    params: dict[str, float | tuple[float, ...]]  # the values compiled in

    @property
    def ok(self) -> bool:
        return self.unit is not None and not self.bag.has_errors()


def _default_ident(prefix: str) -> Callable[[str], str]:
    names: dict[str, str] = {}

    def ident(name: str) -> str:
        if name not in names:
            names[name] = f"{prefix}S{len(names)}"
        return names[name]

    return ident


def compile_source(
    text: str,
    filename: str = "<calc>",
    *,
    params: Mapping[str, float | tuple[float, ...] | list[float]] | None = None,
    rate: int = 1024,
    signals: frozenset[str] | set[str] | None = None,
    writable: frozenset[str] | set[str] | None = None,
    budget: int | None = None,
    prefix: str = "u0_",
    signal_ident: Callable[[str], str] | None = None,
    strict_params: bool = True,
) -> CalcResult:
    """Check and compile script text.

    ``params`` override the defaults the script documents with ``@param``; with
    ``strict_params`` a value for a parameter the script does not document is an error (when it
    documents any), which catches misspelt station keys.
    """
    bag = DiagnosticBag(filename, text)
    pragmas = scan_pragmas(text, bag)
    values: dict[str, float | tuple[float, ...]] = {n: p.default for n, p in pragmas.params.items()}
    for name, value in (params or {}).items():
        if strict_params and pragmas.params and name not in pragmas.params:
            documented = ", ".join(sorted(pragmas.params))
            bag.error(
                f"the script has no calculation parameter '{name}' (it documents: {documented})",
                Span.at(1, 1),
            )
            continue
        values[name] = tuple(float(v) for v in value) if isinstance(value, list | tuple) else (
            float(value)
        )
    ctx = CalcContext(
        rate=int(rate),
        params=values,
        # a signal the script may write is a signal it may read
        signals=frozenset(signals) | frozenset(writable or ()) if signals is not None else None,
        writable=frozenset(writable) if writable is not None else None,
        prefix=prefix,
    )
    if budget is not None:
        ctx.budget = int(budget)
    from vcontroller.calc.parser import parse  # lark: only when a script is compiled

    tree = parse(text, bag)
    unit = None
    if tree is not None:
        unit = compile_program(tree, bag, ctx, signal_ident or _default_ident(prefix))
    if bag.has_errors():
        unit = None
    return CalcResult(unit, bag, pragmas, values)


def read_script(path: str | Path) -> tuple[str | None, DiagnosticBag]:
    """Read a script file; unreadable, binary or non-UTF-8 files become diagnostics."""
    name = str(path)
    bag = DiagnosticBag(name)
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        bag.error(f"cannot read file: {exc.strerror or exc}", Span.at(1, 1))
        return None, bag
    from vcontroller.calc.parser import decode_source

    text = decode_source(data, bag)
    if text is not None:
        bag.source = text
    return text, bag


def compile_file(path: str | Path, **kwargs) -> CalcResult:
    text, bag = read_script(path)
    if text is None:
        return CalcResult(None, bag, Pragmas(), {})
    return compile_source(text, str(path), **kwargs)
