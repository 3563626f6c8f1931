"""Check a calculation and generate the Python that runs it once per system tick.

One pass over the syntax tree resolves names (local variable -> calculation parameter ->
signal; quoted names skip locals), types every expression with C rules (int is 32-bit two's
complement, real is float64), reports problems with positions, and emits straight-line Python.

Safety: the generated code is built from the tree only.  Script identifiers and quoted names
never appear in it; they map to numbered internal names (``u0_v3``) chosen here, and numbers
appear as literals re-printed from their parsed values.  Speed: parameters are baked in as
literals, every variable is a local of the host's loop function, stateful built-ins keep their
state in locals too, and 32-bit wrapping is applied lazily, only where a non-modular operation
needs the canonical value.

This module is the tree walker; the pieces it uses live beside it: ``values`` (the typed code
fragments), ``folding`` (compile-time values with run-time semantics), ``builtins`` (one record
per built-in function: arity, signature, emitter) and ``pragmas`` (@param/@input/@output).
"""

from __future__ import annotations

import contextlib
import math
import re
from collections.abc import Callable
from dataclasses import dataclass, field

from vcontroller.calc import ast
from vcontroller.calc.builtins import BUILTIN_FUNCTIONS, BUILTINS
from vcontroller.calc.diagnostics import DiagnosticBag, Span
from vcontroller.calc.folding import fold_binary
from vcontroller.calc.pragmas import ParamDoc, Pragmas, SignalDoc, scan_pragmas
from vcontroller.calc.runtime import DEFAULT_BUDGET, to_int, wrap32
from vcontroller.calc.values import Abort, Val, lit, quote, safe_comment
from vcontroller.text import did_you_mean

__all__ = [
    "BUILTIN_FUNCTIONS",
    "BUILTIN_SIGNALS",
    "DEFAULT_BUDGET",
    "MAX_ARRAY",
    "MAX_STATE",
    "CalcContext",
    "CalcUnit",
    "Compiler",
    "FaultSite",
    "ParamDoc",
    "Pragmas",
    "SignalDoc",
    "StateVar",
    "compile_program",
    "quote",
    "safe_comment",
    "scan_pragmas",
]

BUILTIN_SIGNALS = ("Time", "System Tick Count")
MAX_ARRAY = 1 << 20
# All the state one script may hold, in elements: declared variables and arrays, delay()
# buffers and filter() states (parameter arrays come from the host, already in memory).  Each
# element is a slot
# in a Python list (8 bytes, more for distinct values); without a cap a few hundred array
# declarations asked for gigabytes at load.  See docs/calc-language.md, Limits.
MAX_STATE = 1 << 21
# Nesting limits.  The compiler recurses over the tree and Python refuses generated code with
# more than 200 nested brackets, 100 indentation levels or 20 nested loops/try blocks, so a
# script beyond these gets a diagnostic instead of a RecursionError or a SyntaxError at load.
MAX_EXPR_DEPTH = 100
MAX_STMT_DEPTH = 64
MAX_LOOP_DEPTH = 12
MAX_INDENT = 80
_SPILL = 40  # brackets in one generated expression before it is bound to a temporary


# ---------------------------------------------------------------- host interface
@dataclass(slots=True)
class CalcContext:
    """What the host (a station or the standalone runner) tells the compiler."""

    rate: int = 1024
    params: dict[str, float | tuple[float, ...]] = field(default_factory=dict)
    # Known signal names, or None when any name may be a signal (a script checked on its own).
    signals: frozenset[str] | None = None
    # Signals this calculation may assign, or None for "any signal except the built-ins".
    writable: frozenset[str] | None = None
    budget: int = DEFAULT_BUDGET
    prefix: str = "u0_"


@dataclass(slots=True)
class StateVar:
    ident: str
    init: float | int | list | tuple
    array: bool = False
    note: str = ""  # what it holds in the script's terms, for comments in dumped code


@dataclass(slots=True)
class FaultSite:
    span: Span
    message: str


@dataclass(slots=True)
class CalcUnit:
    """A compiled calculation, ready for a host to splice into its tick function."""

    filename: str
    reads: list[str]  # signals read, in order of first appearance
    writes: list[str]  # signals written, in order of first appearance
    signal_idents: dict[str, str]  # signal name -> the identifier the host chose for it
    state: list[StateVar]  # persistent locals with their load-time values
    lines: list[tuple[int, str, Span | None]]  # (indent, python, script span) for one tick
    faults: list[FaultSite]
    noise: list[tuple[str, int]]  # (identifier, site number) of NoiseSource objects to bind
    params: dict[str, float | tuple[float, ...]]
    has_loops: bool

    def source(self, indent: int = 0) -> str:
        pad = "    "
        return "\n".join(pad * (indent + i) + code for i, code, _ in self.lines)

    def names(self) -> dict[str, str]:
        """Identifier -> what it is in the script (``signal "Aux Input A"``, ``real h[5]``)."""
        out = {ident: f"signal {quote(name)}" for name, ident in self.signal_idents.items()}
        out.update((v.ident, v.note) for v in self.state if v.note)
        return out

    def line_note(self, i: int, names: dict[str, str] | None = None) -> str:
        """A comment for tick line ``i``: its script position and the names it uses."""
        _indent, code, span = self.lines[i]
        names = self.names() if names is None else names
        used = dict.fromkeys(w for w in _WORD.findall(code) if w in names)
        where = f"line {span.line}" if span is not None else ""
        what = ", ".join(f"{w} = {names[w]}" for w in used)
        return safe_comment("; ".join(p for p in (where, what) if p))

    def annotated_source(self, indent: int = 0) -> str:
        """``source()`` with a trailing comment per line; the same lines, so the same numbers."""
        names = self.names()
        pad = "    "
        out = []
        for k, (i, code, _span) in enumerate(self.lines):
            note = self.line_note(k, names)
            out.append(pad * (indent + i) + code + (f"  # {note}" if note else ""))
        return "\n".join(out)

    def span_table(self, first_line: int) -> dict[int, Span]:
        """Generated line number -> script span, for the tick lines placed from ``first_line``.

        Kept at generation time, so a host maps a traceback's line number to the script
        without matching the text of lines.
        """
        return {first_line + k: span for k, (_i, _code, span) in enumerate(self.lines)
                if span is not None}


_WORD = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


_BINARY_INT_ONLY = {"%", "<<", ">>", "&", "|", "^"}
_COMPARE = {"<", ">", "<=", ">=", "==", "!="}


class _Symbol:
    __slots__ = ("array", "ident", "name", "size", "span", "type")

    def __init__(self, name: str, typ: str, ident: str, span: Span, size: int | None):
        self.name, self.type, self.ident, self.span, self.size = name, typ, ident, span, size
        self.array = size is not None


class _Loop:
    __slots__ = ("step",)

    def __init__(self, step: list[tuple[int, str]]):
        self.step = step  # lines to run before `continue` (a for statement's step)


def _suggest(name: str, options) -> str:
    hint = did_you_mean(name, options, cutoff=0.75)
    return f"; {hint}" if hint else ""


# ---------------------------------------------------------------- the compiler
class Compiler:
    """The tree walker: checks one calculation and emits its per-tick Python."""

    def __init__(
        self,
        bag: DiagnosticBag,
        ctx: CalcContext,
        signal_ident: Callable[[str], str],
    ):
        self.bag = bag
        self.ctx = ctx
        self.signal_ident = signal_ident
        self.p = ctx.prefix
        self.scopes: list[dict[str, _Symbol]] = [{}]
        self.nvars = 0
        self.ntemps = 0
        self.lines: list[tuple[int, str, Span | None]] = []
        self.indent = 0
        self.pre: list[tuple[int, str]] = []
        self.state: list[StateVar] = []
        self.faults: list[FaultSite] = []
        self.noise: list[tuple[str, int]] = []
        self.reads: dict[str, None] = {}  # ordered sets: first appearance
        self.writes: dict[str, None] = {}
        self.sig_idents: dict[str, str] = {}
        self.loops: list[_Loop] = []
        self.has_loops = False
        self.literal_only = False  # array sizes: literals and arithmetic only
        self.params_used: dict[str, float | tuple[float, ...]] = {}
        self.param_arrays: dict[str, str] = {}
        self.nan_sites: dict[str, int] = {}  # output signal -> fault site of its NaN check
        self.stmt_span: Span | None = None
        self.expr_depth = 0
        self.stmt_depth = 0
        self.state_elements = 0  # against MAX_STATE
        self.calling: tuple[str, Span] | None = None  # the built-in being emitted
        self.state_full = False

    def reserve(self, n: int, span: Span) -> bool:
        """Count ``n`` more elements of state; False (reported once) beyond MAX_STATE."""
        self.state_elements += n
        if self.state_elements <= MAX_STATE:
            return True
        if not self.state_full:
            self.state_full = True
            self.bag.error(
                f"the script holds too much state: {self.state_elements} elements so far "
                f"(variables, arrays, delay buffers and filter states) exceed the limit of "
                f"{MAX_STATE} per script",
                span,
            )
        return False

    # ----- small helpers
    def tmp(self) -> str:
        self.ntemps += 1
        return f"{self.p}t{self.ntemps}"

    def new_state(self, init, array: bool = False, kind: str = "z", note: str = "") -> str:
        self.nvars += 1
        ident = f"{self.p}{kind}{self.nvars}"
        if not note and self.calling is not None:
            name, span = self.calling
            note = f"state of {name}() at {span.line}:{span.col}"
        self.state.append(StateVar(ident, init, array, safe_comment(note)))
        return ident

    def fault(self, span: Span, message: str) -> int:
        self.faults.append(FaultSite(span, message))
        return len(self.faults) - 1

    def emit(self, code: str, span: Span | None = None) -> None:
        self.lines.append((self.indent, code, span or self.stmt_span))

    def flush_pre(self) -> None:
        for rel, code in self.pre:
            self.lines.append((self.indent + rel, code, self.stmt_span))
        self.pre = []

    def signal(self, name: str, span: Span, write: bool) -> str:
        if self.ctx.signals is not None and name not in self.ctx.signals and (
            name not in BUILTIN_SIGNALS
        ):
            hint = _suggest(name, self.ctx.signals)
            kind = "cannot assign unknown signal" if write else "unknown signal"
            self.bag.error(f'{kind} "{name}"{hint}', span)
            return "_nan"  # keep checking the rest; nothing is generated with errors
        if write:
            if name in BUILTIN_SIGNALS:
                self.bag.error(f'cannot assign built-in signal "{name}"', span)
            elif self.ctx.writable is not None and name not in self.ctx.writable:
                outs = ", ".join(f'"{w}"' for w in sorted(self.ctx.writable)) or "none"
                self.bag.error(
                    f'cannot assign signal "{name}": it is not an output of this calculation '
                    f"(outputs: {outs})",
                    span,
                )
            self.writes.setdefault(name)
        else:
            self.reads.setdefault(name)
        ident = self.sig_idents.get(name)
        if ident is None:
            ident = self.signal_ident(name)
            self.sig_idents[name] = ident
        return ident

    def lookup(self, name: str) -> _Symbol | None:
        for scope in reversed(self.scopes):
            sym = scope.get(name)
            if sym is not None:
                return sym
        return None

    def canon(self, v: Val) -> Val:
        if v.type != "int" or v.wrapped:
            return v
        return Val(f"(((({v.code}) + 2147483648) & 4294967295) - 2147483648)", "int", True)

    def as_real(self, v: Val) -> Val:
        if v.type == "real":
            return v
        v = self.canon(v)
        if v.is_const:
            return lit(float(v.const), "real")
        return Val(f"({v.code} + 0.0)", "real")  # exact for 32-bit ints, cheaper than float()

    def truth(self, v: Val) -> str:
        """A Python expression that is truthy exactly when the C value is non-zero."""
        if v.boolean:
            return v.code
        return self.canon(v).code

    def as_bool(self, v: Val) -> str:
        """A Python bool for the C truth value."""
        if v.boolean:
            return v.code
        v = self.canon(v)
        return f"({v.code} != 0)" if v.type == "int" else f"({v.code} != 0.0)"

    def reuse(self, v: Val) -> tuple[str, str]:
        """Code for a first use (binding a temporary when needed) and for later uses."""
        if v.simple:
            return v.code, v.code
        t = self.tmp()
        return f"({t} := {v.code})", t

    def convert(self, v: Val, target: str, span: Span, what: str) -> Val:
        """Assignment conversion, with the 793's warning for an implicit int->real."""
        if target == v.type:
            return self.canon(v) if target == "int" else v
        if target == "real":
            self.bag.warning(f"implicit conversion from int to real in assignment to {what}", span)
            return self.as_real(v)
        self.bag.warning(
            f"implicit conversion from real to int in assignment to {what} (truncates)", span
        )
        if v.is_const:
            return lit(to_int(float(v.const)), "int")
        return Val(f"_toint({v.code})", "int")

    # ----- expressions
    def expr(self, e: ast.Expr) -> Val:
        self.expr_depth += 1
        try:
            if self.expr_depth > MAX_EXPR_DEPTH:
                self.bag.error(
                    f"expression nested too deeply (more than {MAX_EXPR_DEPTH} levels); "
                    "split it with variables",
                    e.span,
                )
                raise Abort
            v = getattr(self, "x_" + type(e).__name__)(e)
        finally:
            self.expr_depth -= 1
        if v.type == "void":
            self.bag.error(f"{e.func}() does not return a value", e.span)  # type: ignore[attr-defined]
            raise Abort
        return self.bounded(v)

    def bounded(self, v: Val) -> Val:
        """Bind a deeply bracketed value to a temporary, within Python's bracket limit."""
        if not v.simple and len(v.code) > 2 * _SPILL and _brackets(v.code) > _SPILL:
            t = self.tmp()
            self.pre.append((0, f"{t} = {v.code}"))
            v = Val(t, v.type, v.wrapped, v.boolean, None, True)
        return v

    def check_only(self, *es: ast.Expr | None) -> None:
        """Compile expressions for their diagnostics only, after an error next to them."""
        mark = len(self.pre)
        for e in es:
            if e is None:
                continue
            with contextlib.suppress(Abort):
                self.expr(e)
        del self.pre[mark:]

    def x_Num(self, e: ast.Num) -> Val:
        return lit(e.value, "int" if e.is_int else "real")

    def x_Name(self, e: ast.Name) -> Val:
        if self.literal_only:
            self.bag.error(f"'{e.name}' is not a constant; an array size must be a literal", e.span)
            raise Abort
        if not e.quoted:
            sym = self.lookup(e.name)
            if sym is not None:
                if sym.array:
                    self.bag.error(f"array '{e.name}' needs an index here", e.span)
                    raise Abort
                return Val(sym.ident, sym.type, True, False, None, True)
        if e.name in self.ctx.params:
            value = self.ctx.params[e.name]
            self.params_used[e.name] = value
            if isinstance(value, tuple):
                self.bag.error(f"calculation parameter '{e.name}' is an array; index it", e.span)
                raise Abort
            return lit(value, "real")
        return Val(self.signal(e.name, e.span, write=False), "real", simple=True)

    def array_ref(self, name: ast.Name, *, writable: bool) -> tuple[str, int, str, tuple | None]:
        """(identifier, size, element type, constant values) for an array argument."""
        if not name.quoted:
            sym = self.lookup(name.name)
            if sym is not None:
                if not sym.array:
                    self.bag.error(f"'{name.name}' is not an array", name.span)
                    raise Abort
                return sym.ident, sym.size or 0, sym.type, None
        if name.name in self.ctx.params and isinstance(self.ctx.params[name.name], tuple):
            values = self.ctx.params[name.name]
            self.params_used[name.name] = values
            if writable:
                self.bag.error(f"cannot modify calculation parameter '{name.name}'", name.span)
                raise Abort
            ident = self.param_arrays.get(name.name, "")
            return ident, len(values), "real", values
        self.bag.error(f"undeclared array '{name.name}'", name.span)
        raise Abort

    def x_Index(self, e: ast.Index) -> Val:
        if self.literal_only:
            self.bag.error("an array size must be a literal", e.span)
            raise Abort
        ident, size, typ, values = self.array_ref(e.target, writable=False)
        idx = self.expr(e.index)
        if idx.type != "int":
            self.bag.error("array index must be an int; convert it with int(...)", e.index.span)
            raise Abort
        idx = self.canon(idx)
        if idx.is_const:
            k = int(idx.const)
            if not 0 <= k < size:
                self.bag.error(
                    f"index {k} is out of bounds for '{e.target.name}' (size {size})", e.index.span
                )
                raise Abort
            if values is not None:
                return lit(values[k], "real")
            return Val(f"{ident}[{k}]", typ)
        if values is not None and not ident:  # a parameter array indexed at run time
            ident = self.new_state(tuple(values), array=True, kind="p",
                                   note=f"parameter {quote(e.target.name)}")
            self.param_arrays[e.target.name] = ident
        site = self.fault(
            e.index.span, f"array index out of bounds for '{e.target.name}' (size {size})"
        )
        t = self.tmp()
        code = f"({ident}[{t}] if 0 <= ({t} := {idx.code}) < {size} else _flt({site}))"
        return Val(code, typ)

    def x_Cast(self, e: ast.Cast) -> Val:
        v = self.expr(e.operand)
        if e.type == "real":
            return self.as_real(v)
        if v.type == "int":
            return self.canon(v)
        if v.is_const:
            return lit(to_int(float(v.const)), "int")
        return Val(f"_toint({v.code})", "int")

    def x_Unary(self, e: ast.Unary) -> Val:
        v = self.expr(e.operand)
        if e.op == "+":
            return v
        if e.op == "-":
            if v.is_const:
                return lit(wrap32(-int(v.const)) if v.type == "int" else -float(v.const), v.type)
            return Val(f"(-{v.code})", v.type, v.type != "int")
        if e.op == "!":
            if v.is_const:
                return lit(int(not v.const), "int")
            return Val(f"(not {self.truth(v)})", "int", True, True)
        # "~"
        if v.type != "int":
            self.bag.error("operand of '~' must be an int", e.operand.span)
            raise Abort
        if v.is_const:
            return lit(~int(v.const), "int")
        return Val(f"(~{v.code})", "int", v.wrapped)

    def x_Binary(self, e: ast.Binary) -> Val:
        op = e.op
        if op in ("&&", "||"):
            return self.logical(e)
        # a left-associative chain (a + b + c + ...) is walked in a loop, not recursively,
        # so a long sum is not "nested too deeply"
        chain = [e]
        while isinstance(chain[-1].left, ast.Binary) and chain[-1].left.op not in ("&&", "||"):
            chain.append(chain[-1].left)
        chain.reverse()
        rights = [n.right for n in chain]
        try:
            a = self.expr(chain[0].left)
        except Abort:
            self.check_only(*rights)
            raise
        for k, node in enumerate(chain):
            try:
                b = self.expr(node.right)
                a = self.bounded(self.binary(node.op, a, b, node))
            except Abort:
                self.check_only(*rights[k + 1 :])
                raise
        return a

    def binary(self, op: str, a: Val, b: Val, e: ast.Binary | ast.Assign) -> Val:
        span = e.op_span
        both_int = a.type == "int" and b.type == "int"
        if op in _BINARY_INT_ONLY and not both_int:
            hint = "; use fmod() for reals" if op == "%" else ""
            self.bag.error(f"operands of '{op}' must be ints{hint}", span)
            raise Abort
        typ = "int" if both_int else "real"
        if op in _COMPARE:
            typ = "int"
        if a.is_const and b.is_const:
            folded = fold_binary(op, a.const, b.const, "int" if both_int else "real")
            if folded is not None:
                return lit(folded, typ)
        if op in _COMPARE:
            a, b = self.canon(a), self.canon(b)
            return Val(f"({a.code} {op} {b.code})", "int", True, True)
        if both_int:
            if op in ("+", "-", "*"):
                return Val(f"({a.code} {op} {b.code})", "int", False)
            if op == "/":
                return Val(f"_idiv({self.canon(a).code}, {self.canon(b).code})", "int")
            if op == "%":
                return Val(f"_imod({self.canon(a).code}, {self.canon(b).code})", "int")
            if op == "<<":
                return Val(f"({a.code} << ({b.code} & 31))", "int", False)
            if op == ">>":
                return Val(f"({self.canon(a).code} >> ({b.code} & 31))", "int", True)
            return Val(f"({a.code} {op} {b.code})", "int", a.wrapped and b.wrapped)
        a, b = self.canon(a), self.canon(b)
        if op in ("*", "/") and b.is_const and float(b.const) == 1.0 and a.type == "real":
            return a  # x*1 and x/1 are exactly x in IEEE arithmetic, NaN and -0.0 included
        if op == "*" and a.is_const and float(a.const) == 1.0 and b.type == "real":
            return b
        if op != "/":
            return Val(f"({a.code} {op} {b.code})", "real")
        if b.is_const and float(b.const) != 0.0 and a.type == "real":
            return Val(f"({a.code} / {b.code})", "real")
        num = a.code if a.type == "real" else f"_float({a.code})"
        t = self.tmp()
        if a.simple:
            return Val(f"({num} / {t} if ({t} := {b.code}) else _div0({num}, {t}))", "real")
        n = self.tmp()
        return Val(
            f"({n} / {t} if (({n} := {num}) is not None and ({t} := {b.code})) "
            f"else _div0({n}, {t}))",
            "real",
        )

    def guarded(self, e: ast.Expr) -> tuple[Val, list[tuple[int, str]]]:
        """Generate ``e``, returning its value and the preparation lines it needed."""
        mark = len(self.pre)
        v = self.expr(e)
        prep = self.pre[mark:]
        del self.pre[mark:]
        return v, prep

    def logical(self, e: ast.Binary) -> Val:
        try:
            a = self.expr(e.left)
        except Abort:
            self.check_only(e.right)
            raise
        b, prep = self.guarded(e.right)
        if a.is_const and b.is_const and not prep:
            ta, tb = a.const != 0, b.const != 0
            return lit(int(ta and tb) if e.op == "&&" else int(ta or tb), "int")
        pyop = "and" if e.op == "&&" else "or"
        if not prep:
            return Val(f"({self.as_bool(a)} {pyop} {self.as_bool(b)})", "int", True, True)
        # The right operand has side effects (a stateful built-in): evaluate it only when C would.
        t = self.tmp()
        self.pre.append((0, f"{t} = {self.as_bool(a)}"))
        self.pre.append((0, f"if {'' if e.op == '&&' else 'not '}{t}:"))
        self.pre.extend((rel + 1, code) for rel, code in prep)
        self.pre.append((1, f"{t} = {self.as_bool(b)}"))
        return Val(t, "int", True, True, None, True)

    def x_Ternary(self, e: ast.Ternary) -> Val:
        try:
            c = self.expr(e.cond)
        except Abort:
            self.check_only(e.then, e.other)
            raise
        try:
            a, prep_a = self.guarded(e.then)
        except Abort:
            self.check_only(e.other)
            raise
        b, prep_b = self.guarded(e.other)
        typ = "int" if a.type == b.type == "int" else "real"
        if typ == "real":
            a, b = self.as_real(a), self.as_real(b)
        else:
            a, b = self.canon(a), self.canon(b)
        if c.is_const and not prep_a and not prep_b:
            return a if c.const != 0 else b
        if not prep_a and not prep_b:
            return Val(f"({a.code} if {self.truth(c)} else {b.code})", typ, True,
                       a.boolean and b.boolean)
        t = self.tmp()
        self.pre.append((0, f"if {self.truth(c)}:"))
        self.pre.extend((rel + 1, code) for rel, code in prep_a)
        self.pre.append((1, f"{t} = {a.code}"))
        self.pre.append((0, "else:"))
        self.pre.extend((rel + 1, code) for rel, code in prep_b)
        self.pre.append((1, f"{t} = {b.code}"))
        return Val(t, typ, True, False, None, True)

    # ----- calls
    def x_Call(self, e: ast.Call) -> Val:
        name = e.func
        builtin = BUILTINS.get(name)
        if builtin is None:
            hint = _suggest(name, BUILTINS)
            self.bag.error(f"unknown function '{name}'{hint}", e.func_span)
            self.check_only(*e.args)
            raise Abort
        lo, hi = builtin.min_args, builtin.max_args
        if not lo <= len(e.args) <= hi:
            want = f"{lo}" if lo == hi else f"{lo} to {hi}"
            self.bag.error(
                f"{name}() takes {want} argument{'s' if hi != 1 else ''} "
                f"({len(e.args)} given); usage: {builtin.signature}",
                e.func_span,
            )
            self.check_only(*e.args)
            raise Abort
        saved, self.calling = self.calling, (name, e.span)
        try:
            return builtin.emit(self, e)
        finally:
            self.calling = saved

    def real_arg(self, e: ast.Expr) -> Val:
        return self.as_real(self.expr(e))

    def unify(self, vals: list[Val]) -> tuple[str, list[Val]]:
        if all(v.type == "int" for v in vals):
            return "int", [self.canon(v) for v in vals]
        return "real", [self.as_real(v) for v in vals]

    def const_int_arg(self, e: ast.Expr, what: str, minimum: int = 0) -> int:
        v = self.expr(e)
        if not v.is_const:
            self.bag.error(f"{what} must be a constant (a literal or a parameter)", e.span)
            raise Abort
        c = v.const
        if isinstance(c, float):
            if c != c or abs(c) > MAX_ARRAY or c != math.floor(c):
                self.bag.error(f"{what} must be a whole number (got {c!r})", e.span)
                raise Abort
            c = int(c)
        if not minimum <= c <= MAX_ARRAY:
            self.bag.error(f"{what} must be between {minimum} and {MAX_ARRAY} (got {c})", e.span)
            raise Abort
        return c

    def array_arg(self, e: ast.Expr, fname: str, *, writable: bool):
        if not isinstance(e, ast.Name):
            self.bag.error(f"{fname}() needs an array name here", e.span)
            raise Abort
        return self.array_ref(e, writable=writable)

    def once(self, v: Val) -> str:
        """A name holding ``v`` for a built-in that uses it several times (no copy if it is
        already a name or a literal)."""
        if v.simple:
            return v.code
        t = self.tmp()
        self.pre.append((0, f"{t} = {v.code}"))
        return t

    # stateful built-ins: each textual call owns locals that persist from tick to tick
    # ----- statements
    def stmt(self, s: ast.Stmt) -> None:
        self.stmt_span = s.span
        self.stmt_depth += 1
        try:
            if self.stmt_depth > MAX_STMT_DEPTH:
                self.bag.error(f"statements nested too deeply (more than {MAX_STMT_DEPTH} levels)",
                               s.span)
                return
            getattr(self, "s_" + type(s).__name__)(s)
        except Abort:
            self.pre = []
        finally:
            self.stmt_depth -= 1

    def body(self, s: ast.Stmt | None) -> None:
        """Emit a nested statement (an if/loop body), never leaving the block empty."""
        mark = len(self.lines)
        self.indent += 1
        if s is not None:
            self.stmt(s)
        if len(self.lines) == mark:
            self.emit("pass")
        self.indent -= 1

    def s_Empty(self, s: ast.Empty) -> None:
        return None

    def s_Block(self, s: ast.Block) -> None:
        self.scopes.append({})
        for item in s.body:
            self.stmt(item)
        self.scopes.pop()

    def s_Declaration(self, s: ast.Declaration) -> None:
        for d in s.declarators:
            self.declare(s.type, d)

    def declare(self, typ: str, d: ast.Declarator) -> None:
        scope = self.scopes[-1]
        if d.name in scope:
            prev = scope[d.name].span
            self.bag.error(
                f"'{d.name}' is already declared in this block (line {prev.line})", d.span
            )
            return
        size = None
        if d.size is not None:
            self.literal_only = True
            try:
                v = self.expr(d.size)
            except Abort:
                v = None
            finally:
                self.literal_only = False
                self.pre = []
            if v is None:
                return
            if not v.is_const or v.type != "int":
                self.bag.error("array size must be a constant integer", d.size.span)
                return
            size = int(v.const)
            if not 1 <= size <= MAX_ARRAY:
                self.bag.error(f"array size must be between 1 and {MAX_ARRAY}", d.size.span)
                return
        zero: float | int = 0.0 if typ == "real" else 0
        if not self.reserve(size or 1, d.span):  # nothing is generated: do not allocate
            scope[d.name] = _Symbol(d.name, typ, f"{self.p}v0", d.span, size)
            return
        init: float | int | list = [zero] * size if size is not None else zero
        if d.init is not None:
            values = self.initializer(typ, d, size)
            if values is None:
                return
            init = values
        self.nvars += 1
        ident = f"{self.p}v{self.nvars}"
        note = f"{typ} {d.name}" + (f"[{size}]" if size is not None else "")
        self.state.append(StateVar(ident, init, size is not None, safe_comment(note)))
        scope[d.name] = _Symbol(d.name, typ, ident, d.span, size)

    def initializer(self, typ: str, d: ast.Declarator, size: int | None):
        items = d.init if isinstance(d.init, list) else [d.init]
        if isinstance(d.init, list) and size is None:
            self.bag.error(f"'{d.name}' is not an array; a {{...}} initializer needs one", d.span)
            return None
        if size is not None and not isinstance(d.init, list):
            self.bag.error(f"array '{d.name}' needs a {{...}} initializer", d.init.span)
            return None
        if size is not None and len(items) > size:
            self.bag.error(f"too many initializers for '{d.name}[{size}]'", items[size].span)
            return None
        values = []
        for item in items:
            mark = len(self.pre)
            try:
                v = self.expr(item)
            except Abort:
                return None
            if not v.is_const or len(self.pre) > mark:
                del self.pre[mark:]
                self.bag.error(
                    "an initializer must be a constant (literals, parameters and pure "
                    "built-ins); it is applied once, at load",
                    item.span,
                )
                return None
            v = self.convert(v, typ, item.span, f"'{d.name}'")
            values.append(v.const)
        if size is None:
            return values[0]
        zero = 0.0 if typ == "real" else 0
        return values + [zero] * (size - len(values))

    def s_Assign(self, s: ast.Assign) -> None:
        target = s.target
        if isinstance(target, ast.Index):
            self.assign_element(s, target)
            return
        name = target.name
        sym = None if target.quoted else self.lookup(name)
        if sym is not None and sym.array:
            self.bag.error(f"cannot assign array '{name}' as a whole; assign elements", target.span)
            self.check_only(s.value)
            return
        if sym is None and name in self.ctx.params:
            self.bag.error(f"cannot assign to calculation parameter '{name}'", target.span)
            self.check_only(s.value)
            return
        if sym is not None:
            ident, typ, what = sym.ident, sym.type, f"'{name}'"
        else:
            ident, typ, what = self.signal(name, target.span, write=True), "real", f'"{name}"'
        value = self.expr(s.value)
        if s.op != "=":
            current = Val(ident, typ, True, False, None, True)
            value = self.binary(s.op[0], current, value, s)
        int_source = value.type == "int"
        value = self.convert(value, typ, s.value.span, what)
        self.flush_pre()
        self.emit(f"{ident} = {value.code}")
        if sym is None and not int_source and name not in self.nan_sites:
            # checked once, after the script: a NaN result makes the signal INVALID
            self.nan_sites[name] = self.fault(s.span, f'NaN assigned to output signal "{name}"')

    def assign_element(self, s: ast.Assign, target: ast.Index) -> None:
        try:
            ident, size, typ, _ = self.array_ref(target.target, writable=True)
        except Abort:
            self.check_only(target.index, s.value)
            return
        idx = self.expr(target.index)
        if idx.type != "int":
            self.bag.error("array index must be an int; convert it with int(...)",
                           target.index.span)
            self.check_only(s.value)
            return
        idx = self.canon(idx)
        what = f"an element of '{target.target.name}'"
        if idx.is_const:
            k = int(idx.const)
            if not 0 <= k < size:
                self.bag.error(
                    f"index {k} is out of bounds for '{target.target.name}' (size {size})",
                    target.index.span,
                )
                return
            slot = f"{ident}[{k}]"
        else:
            t = self.tmp()
            site = self.fault(
                target.index.span,
                f"array index out of bounds for '{target.target.name}' (size {size})",
            )
            self.pre.append((0, f"{t} = {idx.code}"))
            self.pre.append((0, f"if not 0 <= {t} < {size}:"))
            self.pre.append((1, f"raise _Fault({site})"))
            slot = f"{ident}[{t}]"
        value = self.expr(s.value)
        if s.op != "=":
            value = self.binary(s.op[0], Val(slot, typ, True, False, None, True), value, s)
        value = self.convert(value, typ, s.value.span, what)
        self.flush_pre()
        self.emit(f"{slot} = {value.code}")

    def s_CallStmt(self, s: ast.CallStmt) -> None:
        self.x_Call(s.call)  # a pure call has no effect: only its preparation lines remain
        self.flush_pre()

    def s_If(self, s: ast.If) -> None:
        try:
            c = self.expr(s.cond)
        except Abort:  # keep checking the branches
            self.pre = []
            c = lit(1, "int")
        self.flush_pre()
        if c.is_const:  # still check both branches; emit only the one that runs
            self.emit("if True:" if c.const != 0 else "if False:")
        else:
            self.emit(f"if {self.truth(c)}:")
        self.body(s.then)
        if s.other is not None:
            self.stmt_span = s.other.span
            self.emit("else:")
            self.body(s.other)

    def budget_check(self, span: Span, cost: int) -> None:
        site = self.fault(
            span,
            f"operation budget of {self.ctx.budget} per tick exhausted (a loop that does not "
            "end?)",
        )
        ops = f"{self.p}ops"
        self.emit(f"{ops} -= {cost}")
        self.emit(f"if {ops} < 0:")
        self.indent += 1
        self.emit(f"raise _Fault({site})")
        self.indent -= 1

    def loop(self, s: ast.While | ast.For, cond: ast.Expr | None, step: ast.Assign | None,
             body: ast.Stmt) -> None:
        self.has_loops = True
        if len(self.loops) >= MAX_LOOP_DEPTH:
            self.bag.error(f"loops nested too deeply (more than {MAX_LOOP_DEPTH} levels)", s.span)
            return
        step_lines: list[tuple[int, str]] = []
        if step is not None:  # generate the step once, in isolation, to reuse at `continue`
            saved_lines, saved_indent = self.lines, self.indent
            self.lines, self.indent = [], 0
            self.stmt(step)
            step_lines = [(i, code) for i, code, _ in self.lines]
            self.lines, self.indent = saved_lines, saved_indent
            self.stmt_span = s.span
        self.emit("while True:")
        self.indent += 1
        self.budget_check(s.span, 1 + _count(body))
        if cond is not None:
            try:
                c = self.expr(cond)
            except Abort:  # keep checking the body
                self.pre = []
                c = lit(1, "int")
            self.flush_pre()
            if c.is_const:
                if c.const == 0:
                    self.emit("break")
            else:
                self.emit(f"if not {self.truth(c)}:")
                self.indent += 1
                self.emit("break")
                self.indent -= 1
        self.loops.append(_Loop(step_lines))
        self.indent -= 1
        self.body(body)
        self.indent += 1
        self.loops.pop()
        for i, code in step_lines:
            self.lines.append((self.indent + i, code, s.span))
        self.indent -= 1

    def s_While(self, s: ast.While) -> None:
        self.loop(s, s.cond, None, s.body)

    def s_For(self, s: ast.For) -> None:
        if s.init is not None:
            self.stmt(s.init)
            self.stmt_span = s.span
        self.loop(s, s.cond, s.step, s.body)

    def s_Break(self, s: ast.Break) -> None:
        if not self.loops:
            self.bag.error("'break' outside a loop", s.span)
            return
        self.emit("break")

    def s_Continue(self, s: ast.Continue) -> None:
        if not self.loops:
            self.bag.error("'continue' outside a loop", s.span)
            return
        for i, code in self.loops[-1].step:
            self.lines.append((self.indent + i, code, s.span))
        self.emit("continue")

    def program(self, prog: ast.Program) -> None:
        if self.has_loops_in(prog):
            self.lines.append((0, f"{self.p}ops = {int(self.ctx.budget)}", None))
        for s in prog.body:
            self.stmt(s)
        self.stmt_span = None
        self.nan_check()
        for indent, _code, span in self.lines:
            if indent > MAX_INDENT:
                self.bag.error("statements and conditions nested too deeply", span or Span.at(1, 1))
                break

    def nan_check(self) -> None:
        """Fault when a real-valued output holds NaN after the script (one test in the
        common case: a sum is NaN if any term is; inf - inf false alarms fall through)."""
        if not self.nan_sites:
            return
        idents = [self.sig_idents[n] for n in self.nan_sites]
        if len(idents) == 1:
            self.emit(f"if {idents[0]} != {idents[0]}:")
            self.indent += 1
            self.emit(f"raise _Fault({next(iter(self.nan_sites.values()))})")
            self.indent -= 1
            return
        t = self.tmp()
        self.emit(f"if ({t} := {' + '.join(idents)}) != {t}:")
        self.indent += 1
        for ident, site in zip(idents, self.nan_sites.values(), strict=True):
            self.emit(f"if {ident} != {ident}:")
            self.emit(f"    raise _Fault({site})")
        self.indent -= 1
    def has_loops_in(self, node) -> bool:
        if isinstance(node, ast.While | ast.For):
            return True
        for attr in ("body", "then", "other"):
            child = getattr(node, attr, None)
            if isinstance(child, list):
                if any(self.has_loops_in(c) for c in child):
                    return True
            elif isinstance(child, ast.Stmt) and self.has_loops_in(child):
                return True
        return False


def _brackets(code: str) -> int:
    """The deepest bracket nesting in generated code (it holds no string literals)."""
    depth = deepest = 0
    for ch in code:
        if ch == "(" or ch == "[":
            depth += 1
            if depth > deepest:
                deepest = depth
        elif ch == ")" or ch == "]":
            depth -= 1
    return deepest


def _count(s: ast.Stmt | None) -> int:
    """Statements in a loop body: the cost of one iteration against the budget."""
    if s is None:
        return 0
    if isinstance(s, ast.Block):
        return sum(_count(c) for c in s.body)
    if isinstance(s, ast.If):
        return 1 + _count(s.then) + _count(s.other)
    if isinstance(s, ast.While | ast.For):
        return 1 + _count(s.body)
    return 1


def compile_program(
    prog: ast.Program,
    bag: DiagnosticBag,
    ctx: CalcContext,
    signal_ident: Callable[[str], str],
) -> CalcUnit | None:
    """Check and generate one calculation; None when it has errors (they are in ``bag``)."""
    comp = Compiler(bag, ctx, signal_ident)
    try:
        comp.program(prog)
    except RecursionError:  # the limits above should prevent this; never a traceback
        bag.error("the script is nested too deeply to compile", Span.at(1, 1))
    if bag.has_errors():
        return None
    return CalcUnit(
        filename=bag.filename,
        reads=list(comp.reads),
        writes=list(comp.writes),
        signal_idents=comp.sig_idents,
        state=comp.state,
        lines=comp.lines,
        faults=comp.faults,
        noise=comp.noise,
        params=comp.params_used,
        has_loops=comp.has_loops,
    )
