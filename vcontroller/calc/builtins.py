"""The built-in functions of the calculation language: one record per built-in.

A record holds everything the compiler needs about a built-in: its arity, the signature shown
in a diagnostic, and its emitter (generated code for a call); pure math functions also carry
the inline template and the folding function that gives a constant argument's value.  An
emitter gets the compiler (for its expression helpers, temporaries and state) and the call.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from vcontroller.calc import ast
from vcontroller.calc.runtime import (
    NoiseSource,
    c_ceil,
    c_cosh,
    c_exp,
    c_floor,
    c_fmod,
    c_log,
    c_log10,
    c_pow,
    c_quantize,
    c_sinh,
    wrap32,
)
from vcontroller.calc.values import Abort, Val, lit, quote

if TYPE_CHECKING:
    from vcontroller.calc.compiler import Compiler

__all__ = ["BUILTINS", "BUILTIN_FUNCTIONS", "Builtin"]

_UNROLL = 16  # avg()/sum() over at most this many elements are written out


@dataclass(frozen=True, slots=True)
class Builtin:
    """One built-in function."""

    name: str
    min_args: int
    max_args: int
    signature: str  # shown when a call has the wrong number of arguments
    emit: Callable[[Compiler, ast.Call], Val]
    template: str | None = None  # pure math: inline code, {x} (and {y}, {t}) filled in
    fold: Callable[..., float] | None = None  # pure math: the value of constant arguments


def _emit_math(c: Compiler, e: ast.Call) -> Val:
    return (_math1 if BUILTINS[e.func].max_args == 1 else _math2)(c, e.func, e)


def _math1(c: Compiler, name: str, e: ast.Call) -> Val:
    x = c.real_arg(e.args[0])
    b = BUILTINS[name]
    template, fold = b.template, b.fold
    if x.is_const:
        return lit(fold(float(x.const)), "real")
    if "{t}" in template:
        if x.simple:
            code = template.replace("({t} := {x})", "{x}").format(t=x.code, x=x.code)
        else:
            code = template.format(t=c.tmp(), x=x.code)
    else:
        code = template.format(x=x.code)
    return Val(code, "real")


def _math2(c: Compiler, name: str, e: ast.Call) -> Val:
    x, y = c.real_arg(e.args[0]), c.real_arg(e.args[1])
    b = BUILTINS[name]
    template, fold = b.template, b.fold
    if x.is_const and y.is_const:
        return lit(fold(float(x.const), float(y.const)), "real")
    return Val(template.format(x=x.code, y=y.code), "real")


def _emit_abs(c: Compiler, e: ast.Call) -> Val:
    v = c.expr(e.args[0])
    if v.type == "real":
        return _math1(c, "fabs", e)
    v = c.canon(v)
    if v.is_const:
        return lit(wrap32(abs(int(v.const))), "int")
    first, later = c.reuse(v)
    return Val(f"({later} if {first} >= 0 else -{later})", "int", False)


def _minmax(c: Compiler, e: ast.Call, op: str) -> Val:
    typ, (a, b) = c.unify([c.expr(e.args[0]), c.expr(e.args[1])])
    if a.is_const and b.is_const:
        return lit(a.const if (a.const < b.const) == (op == "<") else b.const, typ)
    fa, la = c.reuse(a)
    fb, lb = c.reuse(b)
    return Val(f"({la} if {fa} {op} {fb} else {lb})", typ)


def _emit_min(c: Compiler, e: ast.Call) -> Val:
    return _minmax(c, e, "<")


def _emit_max(c: Compiler, e: ast.Call) -> Val:
    return _minmax(c, e, ">")


def _emit_sign(c: Compiler, e: ast.Call) -> Val:
    v = c.canon(c.expr(e.args[0]))
    one, zero = ("1", "0") if v.type == "int" else ("1.0", "0.0")
    if v.is_const:
        c = v.const
        return lit(1 if c > 0 else (-1 if c < 0 else (0 if c == 0 else c)), v.type)
    first, later = c.reuse(v)
    tail = zero if v.type == "int" else f"({zero} if {later} == 0.0 else {later})"
    return Val(f"({one} if {first} > {zero} else (-{one} if {later} < {zero} else {tail}))",
               v.type)


def _emit_clamp(c: Compiler, e: ast.Call) -> Val:
    typ, (x, lo, hi) = c.unify([c.expr(a) for a in e.args])
    if x.is_const and lo.is_const and hi.is_const:
        c = lo.const if x.const < lo.const else (hi.const if x.const > hi.const else x.const)
        return lit(c, typ)
    fx, lx = c.reuse(x)
    flo, llo = c.reuse(lo)
    fhi, lhi = c.reuse(hi)
    return Val(f"({llo} if {fx} < {flo} else ({lhi} if {lx} > {fhi} else {lx}))", typ)


def _emit_SystemRate(c: Compiler, e: ast.Call) -> Val:
    return lit(c.ctx.rate, "int")


def _emit_dt(c: Compiler, e: ast.Call) -> Val:
    return lit(1.0 / c.ctx.rate, "real")


def _emit_Pi(c: Compiler, e: ast.Call) -> Val:
    return lit(math.pi, "real")


def _emit_e(c: Compiler, e: ast.Call) -> Val:
    return lit(math.e, "real")


def _emit_shift(c: Compiler, e: ast.Call) -> Val:
    ident, size, typ, _ = c.array_arg(e.args[0], "shift", writable=True)
    x = c.expr(e.args[1])
    x = c.convert(x, typ, e.args[1].span, f"an element of '{e.args[0].name}'")
    if size <= 8:
        if not x.simple:  # evaluate the argument before shifting: shift(h, h[1])
            t = c.tmp()
            c.pre.append((0, f"{t} = {x.code}"))
            x = Val(t, x.type, simple=True)
        for k in range(size - 1, 0, -1):
            c.pre.append((0, f"{ident}[{k}] = {ident}[{k - 1}]"))
        c.pre.append((0, f"{ident}[0] = {x.code}"))
    else:
        t = c.tmp()
        c.pre.append((0, f"{t} = {x.code}"))
        c.pre.append((0, f"{ident}.pop()"))
        c.pre.append((0, f"{ident}.insert(0, {t})"))
    return Val("None", "void")


def _avgsum(c: Compiler, e: ast.Call, fname: str) -> Val:
    ident, size, typ, values = c.array_arg(e.args[0], fname, writable=False)
    n = c.expr(e.args[1])
    if n.type != "int":
        c.bag.error(f"{fname}(): n must be an int", e.args[1].span)
        raise Abort
    n = c.canon(n)
    if n.is_const:
        k = int(n.const)
        low = 1 if fname == "avg" else 0
        if not low <= k <= size:
            c.bag.error(
                f"{fname}(): n = {k} is outside {low}..{size} (the size of "
                f"'{e.args[0].name}')",
                e.args[1].span,
            )
            raise Abort
        if values is not None:
            total = sum(values[:k])
            return lit(total / k if fname == "avg" else total, "real")
        if k <= _UNROLL:
            terms = " + ".join(f"{ident}[{i}]" for i in range(k)) or "0.0"
            if typ == "int":
                terms = f"_float({terms})"
            return Val(f"(({terms}) / {k}.0)" if fname == "avg" else f"({terms})", "real")
        return Val(f"_{fname}_n({ident}, {k})", "real")
    if values is not None and not ident:  # a parameter array with a run-time n
        ident = c.new_state(tuple(values), array=True, kind="p",
                            note=f"parameter {quote(e.args[0].name)}")
        c.param_arrays[e.args[0].name] = ident
    return Val(f"_{fname}_n({ident}, {n.code})", "real")


def _emit_avg(c: Compiler, e: ast.Call) -> Val:
    return _avgsum(c, e, "avg")


def _emit_sum(c: Compiler, e: ast.Call) -> Val:
    return _avgsum(c, e, "sum")


def _emit_deriv(c: Compiler, e: ast.Call) -> Val:
    x = c.real_arg(e.args[0])
    prev, first = c.new_state(0.0), c.new_state(False)
    t, r = c.once(x), c.tmp()
    rate = float(c.ctx.rate)
    c.pre += [
        (0, f"{r} = ({t} - {prev}) * {rate!r} if {first} else 0.0"),
        (0, f"{prev} = {t}"),
        (0, f"{first} = True"),
    ]
    return Val(r, "real", simple=True)


def _emit_integ(c: Compiler, e: ast.Call) -> Val:
    x = c.real_arg(e.args[0])
    acc, prev, first = c.new_state(0.0), c.new_state(0.0), c.new_state(False)
    t = c.once(x)
    half_dt = 0.5 / c.ctx.rate
    c.pre += [
        (0, f"if {first}:"),
        (1, f"{acc} += ({t} + {prev}) * {half_dt!r}"),
        (0, f"{prev} = {t}"),
        (0, f"{first} = True"),
    ]
    return Val(acc, "real", simple=True)


def _alpha(c: Compiler, fc: Val, highpass: bool) -> Val:
    """1 - exp(-2*pi*fc/rate) for a low-pass, exp(-2*pi*fc/rate) for a high-pass."""
    k = -2.0 * math.pi / c.ctx.rate
    if fc.is_const:
        beta = c_exp(k * float(fc.const))
        return lit(beta if highpass else 1.0 - beta, "real")
    t = c.tmp()
    c.pre.append((0, f"{t} = _c_exp({k!r} * {fc.code})"))
    return Val(t if highpass else f"(1.0 - {t})", "real", simple=highpass)


def _emit_lowpass(c: Compiler, e: ast.Call) -> Val:
    x = c.real_arg(e.args[0])
    a = _alpha(c, c.real_arg(e.args[1]), highpass=False)
    y = c.new_state(0.0)
    c.pre.append((0, f"{y} += {a.code} * ({x.code} - {y})"))
    return Val(y, "real", simple=True)


def _emit_highpass(c: Compiler, e: ast.Call) -> Val:
    x = c.real_arg(e.args[0])
    b = _alpha(c, c.real_arg(e.args[1]), highpass=True)
    y, xp = c.new_state(0.0), c.new_state(0.0)
    t = c.once(x)
    c.pre += [
        (0, f"{y} = {b.code} * ({y} + {t} - {xp})"),
        (0, f"{xp} = {t}"),
    ]
    return Val(y, "real", simple=True)


def _emit_delay(c: Compiler, e: ast.Call) -> Val:
    x = c.real_arg(e.args[0])
    n = c.const_int_arg(e.args[1], "delay(): the number of ticks")
    if n == 0:
        return x
    if not c.reserve(n, e.span):
        raise Abort
    buf, pos = c.new_state([0.0] * n, array=True), c.new_state(0)
    r = c.tmp()
    c.pre += [
        (0, f"{r} = {buf}[{pos}]"),
        (0, f"{buf}[{pos}] = {x.code}"),
        (0, f"{pos} = {pos} + 1 if {pos} < {n - 1} else 0"),
    ]
    return Val(r, "real", simple=True)


def _emit_ratelimit(c: Compiler, e: ast.Call) -> Val:
    x = c.real_arg(e.args[0])
    r = c.real_arg(e.args[1])
    y = c.new_state(0.0)
    if r.is_const:
        step = lit(abs(float(r.const)) / c.ctx.rate, "real")
    else:
        step = Val(c.tmp(), "real", simple=True)
        c.pre.append((0, f"{step.code} = _fabs({r.code}) * {1.0 / c.ctx.rate!r}"))
    t, d = c.once(x), c.tmp()
    s = step.code
    c.pre += [
        (0, f"{d} = {t} - {y}"),
        (0, f"if {d} > {s}:"),
        (1, f"{y} += {s}"),
        (0, f"elif {d} < -{s}:"),
        (1, f"{y} -= {s}"),
        (0, "else:"),
        (1, f"{y} = {t}"),
    ]
    return Val(y, "real", simple=True)


def _emit_deadband(c: Compiler, e: ast.Call) -> Val:
    x = c.real_arg(e.args[0])
    w = c.real_arg(e.args[1])
    y = c.new_state(0.0)
    if w.is_const:
        hw = lit(abs(float(w.const)) / 2.0, "real")
    else:
        hw = Val(c.tmp(), "real", simple=True)
        c.pre.append((0, f"{hw.code} = _fabs({w.code}) * 0.5"))
    t = c.once(x)
    h = hw.code
    c.pre += [
        (0, f"if {y} < {t} - {h}:"),
        (1, f"{y} = {t} - {h}"),
        (0, f"elif {y} > {t} + {h}:"),
        (1, f"{y} = {t} + {h}"),
        (0, f"elif {t} != {t}:"),
        (1, f"{y} = {t}"),
    ]
    return Val(y, "real", simple=True)


def _emit_quantize(c: Compiler, e: ast.Call) -> Val:
    x = c.real_arg(e.args[0])
    q = c.real_arg(e.args[1])
    if x.is_const and q.is_const:
        return lit(c_quantize(float(x.const), float(q.const)), "real")
    if q.is_const and float(q.const) != 0.0 and math.isfinite(float(q.const)):
        t = c.tmp()
        qc = q.code
        return Val(f"(_round({t} / {qc}) * {qc} if ({t} := {x.code}) - {t} == 0.0 "
                   f"and abs({t} / {qc}) < 4.5e15 else {t})", "real")
    return Val(f"_c_quantize({x.code}, {q.code})", "real")


def _emit_noise(c: Compiler, e: ast.Call) -> Val:
    sigma = c.real_arg(e.args[0])
    site = len(c.noise)
    src = f"{c.p}g{site}"
    c.noise.append((src, site))
    buf, pos = c.new_state([], kind="n"), c.new_state(1 << 30)  # buf is rebound
    r = c.tmp()
    c.pre += [
        (0, f"if {pos} >= {NoiseSource.BLOCK}:"),
        (1, f"{buf} = {src}.block()"),
        (1, f"{pos} = 0"),
        (0, f"{r} = {buf}[{pos}] * {sigma.code}"),
        (0, f"{pos} += 1"),
    ]
    return Val(r, "real", simple=True)


def _emit_filter(c: Compiler, e: ast.Call) -> Val:
    x = c.real_arg(e.args[0])
    bi, nb, _bt, bv = c.array_arg(e.args[1], "filter", writable=False)
    ai, na, _at, av = c.array_arg(e.args[2], "filter", writable=False)
    if nb < 1 or na < 1:
        c.bag.error("filter(): the coefficient arrays must not be empty", e.span)
        raise Abort
    order = max(nb, na) - 1
    if not c.reserve(order, e.span):
        raise Abort
    t, y = c.tmp(), c.tmp()
    zs = [c.new_state(0.0) for _ in range(order)]

    def coef(ident: str, values, k: int, n: int) -> Val | None:
        if k >= n:
            return None
        if values is not None:
            return lit(values[k], "real")
        return Val(f"{ident}[{k}]", "real")

    if av is not None and bv is not None:
        a0 = float(av[0])
        if a0 == 0.0:
            c.bag.error("filter(): a[0] must not be zero (it normalises)", e.args[2].span)
            raise Abort
        norm = lambda v: None if v is None else lit(float(v.const) / a0, "real")  # noqa: E731
    else:
        inv = c.tmp()
        a0c = coef(ai, av, 0, na).code
        c.pre.append((0, f"{inv} = 1.0 / {a0c} if {a0c} else _nan"))
        norm = lambda v: None if v is None else Val(f"({v.code} * {inv})", "real")  # noqa: E731

    def term(k: Val | None, var: str) -> str:
        if k is None or (k.is_const and k.const == 0.0):
            return ""
        return f" + {k.code} * {var}"

    b = [norm(coef(bi, bv, k, nb)) for k in range(order + 1)]
    a = [norm(coef(ai, av, k, na)) for k in range(order + 1)]
    c.pre.append((0, f"{t} = {x.code}"))
    first = (f"{zs[0]}" if order else "0.0") + term(b[0], t)
    c.pre.append((0, f"{y} = {first}"))
    for k in range(order):
        rest = zs[k + 1] if k + 1 < order else "0.0"
        negated = None if a[k + 1] is None else (
            lit(-float(a[k + 1].const), "real") if a[k + 1].is_const
            else Val(f"(-{a[k + 1].code})", "real"))
        c.pre.append((0, f"{zs[k]} = {rest}{term(b[k + 1], t)}{term(negated, y)}"))
    return Val(y, "real", simple=True)


# Every built-in, in the order the language documents them.  Pure math: the inline template
# (using {t} for a temporary) and the folding function with the same C semantics.
_RECORDS = [
    Builtin("sqrt", 1, 1, "sqrt(x)", _emit_math,
            "(_sqrt({t}) if ({t} := {x}) >= 0.0 else _nan)",
            lambda x: math.sqrt(x) if x >= 0.0 else math.nan),
    Builtin("exp", 1, 1, "exp(x)", _emit_math,
            "(_exp({t}) if ({t} := {x}) < 709.0 else _c_exp({t}))", c_exp),
    Builtin("log", 1, 1, "log(x)", _emit_math,
            "(_log({t}) if ({t} := {x}) > 0.0 else _c_log({t}))", c_log),
    Builtin("log10", 1, 1, "log10(x)", _emit_math,
            "(_log10({t}) if ({t} := {x}) > 0.0 else _c_log10({t}))", c_log10),
    Builtin("sin", 1, 1, "sin(x)", _emit_math,
            "(_sin({t}) if ({t} := {x}) - {t} == 0.0 else _nan)",
            lambda x: math.sin(x) if x - x == 0.0 else math.nan),
    Builtin("cos", 1, 1, "cos(x)", _emit_math,
            "(_cos({t}) if ({t} := {x}) - {t} == 0.0 else _nan)",
            lambda x: math.cos(x) if x - x == 0.0 else math.nan),
    Builtin("tan", 1, 1, "tan(x)", _emit_math,
            "(_tan({t}) if ({t} := {x}) - {t} == 0.0 else _nan)",
            lambda x: math.tan(x) if x - x == 0.0 else math.nan),
    Builtin("asin", 1, 1, "asin(x)", _emit_math,
            "(_asin({t}) if -1.0 <= ({t} := {x}) <= 1.0 else _nan)",
            lambda x: math.asin(x) if -1.0 <= x <= 1.0 else math.nan),
    Builtin("acos", 1, 1, "acos(x)", _emit_math,
            "(_acos({t}) if -1.0 <= ({t} := {x}) <= 1.0 else _nan)",
            lambda x: math.acos(x) if -1.0 <= x <= 1.0 else math.nan),
    Builtin("atan", 1, 1, "atan(x)", _emit_math,
            "_atan({x})", math.atan),
    Builtin("sinh", 1, 1, "sinh(x)", _emit_math,
            "_c_sinh({x})", c_sinh),
    Builtin("cosh", 1, 1, "cosh(x)", _emit_math,
            "_c_cosh({x})", c_cosh),
    Builtin("tanh", 1, 1, "tanh(x)", _emit_math,
            "_tanh({x})", math.tanh),
    # copysign keeps C's sign of a zero result: floor(-0.0) and ceil(-0.5) are -0.0
    Builtin("floor", 1, 1, "floor(x)", _emit_math,
            "(_copysign(_floor({t}), {t}) if ({t} := {x}) - {t} == 0.0 else {t})", c_floor),
    Builtin("ceil", 1, 1, "ceil(x)", _emit_math,
            "(_copysign(_ceil({t}), {t}) if ({t} := {x}) - {t} == 0.0 else {t})", c_ceil),
    Builtin("fabs", 1, 1, "fabs(x)", _emit_math,
            "_fabs({x})", math.fabs),
    Builtin("pow", 2, 2, "pow(x, y)", _emit_math,
            "_c_pow({x}, {y})", c_pow),
    Builtin("atan2", 2, 2, "atan2(y, x)", _emit_math,
            "_atan2({x}, {y})", math.atan2),
    Builtin("fmod", 2, 2, "fmod(x, y)", _emit_math,
            "_c_fmod({x}, {y})", c_fmod),
    Builtin("abs", 1, 1, "abs(x)", _emit_abs),
    Builtin("min", 2, 2, "min(a, b)", _emit_min),
    Builtin("max", 2, 2, "max(a, b)", _emit_max),
    Builtin("sign", 1, 1, "sign(x)", _emit_sign),
    Builtin("clamp", 3, 3, "clamp(x, lo, hi)", _emit_clamp),
    Builtin("shift", 2, 2, "shift(array, x)", _emit_shift),
    Builtin("avg", 2, 2, "avg(array, n)", _emit_avg),
    Builtin("sum", 2, 2, "sum(array, n)", _emit_sum),
    Builtin("SystemRate", 0, 0, "SystemRate()", _emit_SystemRate),
    Builtin("dt", 0, 0, "dt()", _emit_dt),
    Builtin("Pi", 0, 0, "Pi()", _emit_Pi),
    Builtin("e", 0, 0, "e()", _emit_e),
    Builtin("deriv", 1, 1, "deriv(x)", _emit_deriv),
    Builtin("integ", 1, 1, "integ(x)", _emit_integ),
    Builtin("lowpass", 2, 2, "lowpass(x, fc)", _emit_lowpass),
    Builtin("highpass", 2, 2, "highpass(x, fc)", _emit_highpass),
    Builtin("delay", 2, 2, "delay(x, n)", _emit_delay),
    Builtin("ratelimit", 2, 2, "ratelimit(x, rate)", _emit_ratelimit),
    Builtin("deadband", 2, 2, "deadband(x, width)", _emit_deadband),
    Builtin("filter", 3, 3, "filter(x, b, a)", _emit_filter),
    Builtin("noise", 1, 1, "noise(sigma)", _emit_noise),
    Builtin("quantize", 2, 2, "quantize(x, lsb)", _emit_quantize),
]


BUILTINS: dict[str, Builtin] = {b.name: b for b in _RECORDS}
BUILTIN_FUNCTIONS = frozenset(BUILTINS)
