"""Property test: random int and real expressions compute exactly what C computes.

Each expression tree is rendered twice, as calculation-language text and as C, with the same
minimal parenthesisation (so both parsers apply their own precedence and associativity), and
compiled both ways: by vcontroller.calc and by gcc (-O0 -fwrapv, many expressions per program).
Ints must agree exactly and reals bit for bit (any NaN equals any NaN).

Undefined behaviour in C is kept out: int division and remainder get a non-zero divisor and
never INT_MIN / -1, shift counts are masked to 0..31 in the tree itself, and a real converted
to int is in range.  That needs the values of subtrees; ``Evaluator`` computes them with plain
Python floats and ints (the same IEEE doubles and libm as C), only to steer the generator.
"""

from __future__ import annotations

import math
import os
import shutil
import struct
import subprocess
from dataclasses import dataclass

import pytest
from calc_helpers import INT_MAX, INT_MIN
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vcontroller.calc import compile_source
from vcontroller.calc.program import CalcProgram

INT_VARS = ["ia", "ib", "ic", "id"]
REAL_VARS = ["ra", "rb", "rc", "rd"]
MATH1 = ["fabs", "sqrt", "exp", "log", "log10", "sin", "cos", "tan", "asin", "acos", "atan",
         "sinh", "cosh", "tanh", "floor", "ceil"]
MATH2 = ["pow", "atan2", "fmod"]
INT_OPS = ["+", "-", "*", "/", "%", "<<", ">>", "&", "|", "^"]
REAL_OPS = ["+", "-", "*", "/"]
CMP_OPS = ["<", ">", "<=", ">=", "==", "!="]
LOGIC_OPS = ["&&", "||"]
PREC = {
    "||": 4, "&&": 5, "|": 6, "^": 7, "&": 8, "==": 9, "!=": 9, "<": 10, ">": 10, "<=": 10,
    ">=": 10, "<<": 11, ">>": 11, "+": 12, "-": 12, "*": 13, "/": 13, "%": 13,
}
TERNARY, UNARY, PRIMARY = 3, 14, 16


def wrap(v: int) -> int:
    return ((v + 2**31) & 0xFFFFFFFF) - 2**31


# ------------------------------------------------------------------ expression trees
@dataclass(frozen=True)
class Node:
    kind: str  # lit | var | un | bin | tern | cast | call
    type: str  # int | real
    value: object = None  # literal value, variable name, operator, cast type or function
    kids: tuple = ()
    hex: bool = False
    paren: bool = False  # redundant parentheses, to exercise them too


def lit_i(v: int, hex_: bool = False) -> Node:
    return Node("lit", "int", v, hex=hex_)


def lit_r(v: float) -> Node:
    return Node("lit", "real", v)


int_literal = st.one_of(
    st.integers(0, 9), st.integers(0, 100), st.integers(0, INT_MAX),
    st.sampled_from([INT_MAX, 2**31 - 2, 65536, 46341, 0x40000000, 255]),
).map(lit_i)
hex_literal = st.one_of(
    st.integers(0, 0xFF), st.integers(0, 0xFFFFFFFF),
    st.sampled_from([0x7FFFFFFF, 0x80000000, 0xFFFFFFFF, 0x80000001]),
).map(lambda v: lit_i(v, True))
real_literal = st.one_of(
    st.sampled_from([0.0, 0.5, 1.0, 2.0, 3.0, 10.0, 0.1, 1e300, 1e-300, 5e-324, 1e308,
                     2147483647.5, 4294967296.0, 0.3333333333333333]),
    st.floats(0.0, 1e6, allow_nan=False, allow_infinity=False),
    st.floats(0.0, allow_nan=False, allow_infinity=False),
).map(lit_r)


def unary(op: str, kid: Node, typ: str) -> Node:
    return Node("un", typ, op, (kid,))


@st.composite
def int_expr(draw, depth: int) -> Node:
    if depth <= 0 or draw(st.integers(0, 9)) < 2:
        leaf = draw(st.sampled_from(["lit", "hex", "var", "var"]))
        if leaf == "lit":
            return draw(int_literal)
        if leaf == "hex":
            return draw(hex_literal)
        return Node("var", "int", draw(st.sampled_from(INT_VARS)))
    kind = draw(st.sampled_from(
        ["int_op"] * 6 + ["shift", "cmp", "cmp", "logic", "unary", "unary", "not", "tern",
                          "cast"]))
    d = depth - 1
    if kind == "int_op":
        op = draw(st.sampled_from([o for o in INT_OPS if o not in ("<<", ">>")]))
        node = Node("bin", "int", op, (draw(int_expr(d)), draw(int_expr(d))))
    elif kind == "shift":
        count = Node("bin", "int", "&", (draw(int_expr(d)), lit_i(31)), paren=True)
        node = Node("bin", "int", draw(st.sampled_from(["<<", ">>"])), (draw(int_expr(d)), count))
    elif kind == "cmp":
        node = Node("bin", "int", draw(st.sampled_from(CMP_OPS)),
                    (draw(any_expr(d)), draw(any_expr(d))))
    elif kind == "logic":
        node = Node("bin", "int", draw(st.sampled_from(LOGIC_OPS)),
                    (draw(any_expr(d)), draw(any_expr(d))))
    elif kind == "unary":
        node = unary(draw(st.sampled_from(["-", "+", "~", "!"])), draw(int_expr(d)), "int")
    elif kind == "not":
        node = unary("!", draw(real_expr(d)), "int")
    elif kind == "tern":
        node = Node("tern", "int", None, (draw(any_expr(d)), draw(int_expr(d)), draw(int_expr(d))))
    else:
        node = Node("cast", "int", "int", (draw(real_expr(d)),))
    return Node(node.kind, node.type, node.value, node.kids, paren=draw(st.integers(0, 7)) == 0)


@st.composite
def real_expr(draw, depth: int) -> Node:
    if depth <= 0 or draw(st.integers(0, 9)) < 2:
        if draw(st.booleans()):
            return draw(real_literal)
        return Node("var", "real", draw(st.sampled_from(REAL_VARS)))
    kind = draw(st.sampled_from(
        ["op"] * 5 + ["mixed", "mixed", "unary", "tern", "cast", "call1", "call1", "call2"]))
    d = depth - 1
    if kind == "op":
        node = Node("bin", "real", draw(st.sampled_from(REAL_OPS)),
                    (draw(real_expr(d)), draw(real_expr(d))))
    elif kind == "mixed":  # one int operand promotes to real
        kids = (draw(real_expr(d)), draw(int_expr(d)))
        node = Node("bin", "real", draw(st.sampled_from(REAL_OPS)),
                    kids if draw(st.booleans()) else kids[::-1])
    elif kind == "unary":
        node = unary(draw(st.sampled_from(["-", "+"])), draw(real_expr(d)), "real")
    elif kind == "tern":
        branches = (draw(real_expr(d)), draw(any_expr(d)))
        if draw(st.booleans()):
            branches = branches[::-1]
        node = Node("tern", "real", None, (draw(any_expr(d)), *branches))
    elif kind == "cast":
        node = Node("cast", "real", "real", (draw(int_expr(d)),))
    elif kind == "call1":
        node = Node("call", "real", draw(st.sampled_from(MATH1)), (draw(any_expr(d)),))
    else:
        node = Node("call", "real", draw(st.sampled_from(MATH2)),
                    (draw(any_expr(d)), draw(any_expr(d))))
    return Node(node.kind, node.type, node.value, node.kids, paren=draw(st.integers(0, 7)) == 0)


def any_expr(depth: int):
    return st.one_of(int_expr(depth), real_expr(depth))


# ------------------------------------------------------------------ steering values
def _odd_integer(y: float) -> bool:
    return math.isfinite(y) and y == math.floor(y) and math.fmod(y, 2.0) != 0.0


def _fcall(name: str, fn, *args: float) -> float:
    """libm's value, with the C99 (Annex F) results where Python's math raises instead.

    The steering must be exact: a comparison of a wrong NaN here could hide a zero divisor.
    """
    try:
        return float(fn(*args))
    except OverflowError:
        x = args[0]
        if name == "pow":
            return -math.inf if x < 0 and _odd_integer(args[1]) else math.inf
        return math.copysign(math.inf, x) if name == "sinh" else math.inf
    except ValueError:
        x = args[0]
        if name in ("log", "log10") and x == 0.0:
            return -math.inf
        if name == "pow" and x == 0.0 and args[1] < 0:
            return math.copysign(math.inf, x) if _odd_integer(args[1]) else math.inf
        return math.nan  # a domain error


def _fdiv(a: float, b: float) -> float:
    if b != 0.0:
        return a / b
    if a != a or a == 0.0:
        return math.nan
    return math.copysign(math.inf, a) * math.copysign(1.0, b)


class Evaluator:
    """C values of subtrees, used to patch away undefined behaviour before rendering."""

    def __init__(self, ints: dict[str, int], reals: dict[str, float]):
        self.vars = {**ints, **reals}

    def fix(self, n: Node) -> tuple[Node, float | int]:
        kids, vals = [], []
        for k in n.kids:
            fk, v = self.fix(k)
            kids.append(fk)
            vals.append(v)
        n = Node(n.kind, n.type, n.value, tuple(kids), n.hex, n.paren)
        if n.kind == "lit":
            v = n.value
            if n.hex and v > INT_MAX:
                v -= 2**32
            return n, v
        if n.kind == "var":
            return n, self.vars[n.value]
        if n.kind == "un":
            (x,) = vals
            if n.value == "-":
                return n, wrap(-x) if n.type == "int" else -x
            if n.value == "+":
                return n, x
            if n.value == "!":
                return n, int(x == 0)
            return n, ~x
        if n.kind == "cast":
            (x,) = vals
            if n.value == "real":
                return n, float(x)
            if not (x == x and -2.0e9 < x < 2.0e9):  # out of range is undefined in C
                n = Node("cast", "int", "int", (lit_r(12345.75),), paren=n.paren)
                return n, 12345
            return n, int(x)
        if n.kind == "tern":
            c, a, b = vals
            v = a if c != 0 else b
            return n, float(v) if n.type == "real" else v
        if n.kind == "call":
            f = {"fabs": math.fabs, "sqrt": math.sqrt, "exp": math.exp, "log": math.log,
                 "log10": math.log10, "sin": math.sin, "cos": math.cos, "tan": math.tan,
                 "asin": math.asin, "acos": math.acos, "atan": math.atan, "sinh": math.sinh,
                 "cosh": math.cosh, "tanh": math.tanh, "floor": math.floor, "ceil": math.ceil,
                 "pow": math.pow, "atan2": math.atan2, "fmod": math.fmod}[n.value]
            args = [float(v) for v in vals]
            if n.value in ("floor", "ceil"):  # C keeps the sign of a zero result
                x = args[0]
                return n, math.copysign(f(x), x) if math.isfinite(x) else x
            return n, _fcall(n.value, f, *args)
        op = n.value
        a, b = vals
        if n.type == "int" and op in ("/", "%"):
            # gcc folds -(a / b) into a / -b even with -fwrapv, so INT_MIN / 1 can trap too
            if b == 0 or (a == INT_MIN and b in (-1, 1)):
                b = 7 if b == 0 else -2
                n = Node("bin", "int", op, (kids[0], lit_i(b)), paren=n.paren)
            q = abs(a) // abs(b)
            q = q if (a < 0) == (b < 0) else -q
            return n, wrap(q) if op == "/" else a - b * q
        if op in CMP_OPS:
            return n, int({"<": a < b, ">": a > b, "<=": a <= b, ">=": a >= b, "==": a == b,
                           "!=": a != b}[op])
        if op == "&&":
            return n, int(a != 0 and b != 0)
        if op == "||":
            return n, int(a != 0 or b != 0)
        if n.type == "real":
            a, b = float(a), float(b)
            if op == "/":
                return n, _fdiv(a, b)
            return n, a + b if op == "+" else (a - b if op == "-" else a * b)
        ops = {"+": lambda: a + b, "-": lambda: a - b, "*": lambda: a * b,
               "<<": lambda: a << b, ">>": lambda: a >> b, "&": lambda: a & b,
               "|": lambda: a | b, "^": lambda: a ^ b}
        return n, wrap(ops[op]())


# ------------------------------------------------------------------ rendering
def prec(n: Node) -> int:
    if n.paren or n.kind in ("lit", "var", "call", "cast", "index"):
        return PRIMARY
    if n.kind == "un":
        return UNARY
    if n.kind == "tern":
        return TERNARY
    return PREC[n.value]


def render(n: Node, c: bool) -> str:
    text = _render(n, c)
    return f"({text})" if n.paren else text


def _render(n: Node, c: bool) -> str:
    if n.kind == "lit":
        if n.type == "real":
            return repr(float(n.value))
        if n.hex:
            text = f"0x{n.value:X}"
            return f"((int){text}u)" if c and n.value > INT_MAX else text
        return str(n.value)
    if n.kind == "var":
        return n.value
    if n.kind == "index":
        return f"{n.value}[({render(n.kids[0], c)}) & 7]"
    if n.kind == "un":
        (x,) = n.kids
        inner = render(x, c)
        if prec(x) < UNARY:
            inner = f"({inner})"
        sep = " " if inner[:1] in "+-" else ""
        return f"{n.value}{sep}{inner}"
    if n.kind == "cast":
        inner = render(n.kids[0], c)
        if c:
            return f"((int)({inner}))" if n.value == "int" else f"((double)({inner}))"
        return f"{n.value}({inner})"
    if n.kind == "call":
        return f"{n.value}({', '.join(render(k, c) for k in n.kids)})"
    if n.kind == "tern":
        cond, a, b = n.kids
        ct = render(cond, c)
        if prec(cond) <= TERNARY:
            ct = f"({ct})"
        bt = render(b, c)
        if prec(b) < TERNARY:
            bt = f"({bt})"
        return f"{ct} ? {render(a, c)} : {bt}"
    left, right = n.kids
    p = PREC[n.value]
    lt, rt = render(left, c), render(right, c)
    if prec(left) < p:
        lt = f"({lt})"
    if prec(right) <= p:
        rt = f"({rt})"
    return f"{lt} {n.value} {rt}"


# ------------------------------------------------------------------ running both
def _c_double(v: float) -> str:
    if math.isnan(v):
        return "NAN"
    if math.isinf(v):
        return "INFINITY" if v > 0 else "-INFINITY"
    return float(v).hex()


def _calc_real(v: float) -> str:
    if math.isnan(v):
        return "0.0 / 0.0"
    if math.isinf(v):
        return "1e999" if v > 0 else "-1e999"
    return repr(v)


def run_c(tmp_path, exprs: list[tuple[str, str, str]], ints: dict, reals: dict) -> list[tuple]:
    """Values of (type, calc text, C text) expressions, compiled as one C program."""
    gcc = shutil.which("gcc")
    if gcc is None:
        pytest.fail("gcc not found: install gcc (the project test script installs it); the "
                    "C-semantics property test needs it")
    lines = [
        "#include <math.h>", "#include <stdint.h>", "#include <stdio.h>", "#include <string.h>",
        "static void pr(double v) { uint64_t b; memcpy(&b, &v, 8);",
        '  printf("R %d %016llx\\n", isnan(v) ? 1 : 0, (unsigned long long)b); }',
        "int main(void) {",
    ]
    for name, v in ints.items():
        lines.append(f"  volatile int {name} = {'(-2147483647 - 1)' if v == INT_MIN else v};")
    for name, v in reals.items():
        lines.append(f"  volatile double {name} = {_c_double(v)};")
    for typ, _, c_text in exprs:
        if typ == "int":
            lines.append(f'  printf("I %d\\n", (int)({c_text}));')
        else:
            lines.append(f"  pr((double)({c_text}));")
    lines += ["  return 0;", "}"]
    src = tmp_path / "exprs.c"
    exe = tmp_path / "exprs"
    src.write_text("\n".join(lines) + "\n")
    build = subprocess.run(
        [gcc, "-O0", "-fwrapv", "-fno-builtin", "-ffp-contract=off", "-w", "-o", str(exe),
         str(src), "-lm"],
        capture_output=True, text=True, check=False,
    )
    assert build.returncode == 0, build.stderr
    out = subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout
    results = []
    for line in out.splitlines():
        parts = line.split()
        if parts[0] == "I":
            results.append(("int", int(parts[1])))
        else:
            results.append(("real", parts[1] == "1", int(parts[2], 16)))
    assert len(results) == len(exprs)
    return results


def run_calc(exprs: list[tuple[str, str, str]], ints: dict, reals: dict) -> list[tuple]:
    """The same values computed by one calculation script, run for one tick."""
    decls = [f"int {n} = {'-2147483647 - 1' if v == INT_MIN else v};" for n, v in ints.items()]
    decls += [f"real {n} = {_calc_real(v)};" for n, v in reals.items()]
    body = []
    for k, (typ, text, _) in enumerate(exprs):
        if typ == "int":
            body.append(f'int v{k};\nv{k} = {text};\n"o{k}" = real(v{k});')
        else:
            body.append(f'real w{k};\nw{k} = {text};\n"n{k}" = real(w{k} != w{k});\n'
                        f'"o{k}" = w{k} != w{k} ? 0.0 : w{k};')
    src = "\n".join(decls + body) + "\n"
    result = compile_source(src, "prop.calc")
    assert result.ok, result.bag.render() + "\n" + src
    assert not result.bag.warnings, result.bag.render()
    prog = CalcProgram(result.unit, 1024)
    rows = prog.run(1)
    assert prog.fault is None, f"{prog.fault}\n{src}"
    values = dict(zip(prog.outputs, rows[0][1:], strict=True))
    out = []
    for k, (typ, _, _) in enumerate(exprs):
        if typ == "int":
            out.append(("int", int(values[f"o{k}"])))
        else:
            bits = struct.unpack("<Q", struct.pack("<d", values[f"o{k}"]))[0]
            out.append(("real", values[f"n{k}"] == 1.0, bits))
    return out


def same(c_result: tuple, ours: tuple) -> bool:
    if c_result[0] == "int":
        return c_result == ours
    if c_result[1] or ours[1]:
        return c_result[1] == ours[1]  # NaN: sign and payload may differ
    return c_result[2] == ours[2]


special_reals = st.sampled_from([0.0, -0.0, 1.0, -1.0, 0.5, 3.75, -2.5, 1e308, -1e-310,
                                 math.inf, -math.inf, math.nan, 2147483648.0, -2147483649.0])
var_real = st.one_of(special_reals, st.floats(-1e6, 1e6), st.floats(allow_nan=False))
var_int = st.one_of(st.integers(-10, 10), st.integers(INT_MIN, INT_MAX),
                    st.sampled_from([INT_MIN, INT_MAX, -1, 0, 1, 46341, 65536]))


# VC_CALC_C_EXAMPLES raises the number of programs for a long soak run
@settings(max_examples=int(os.environ.get("VC_CALC_C_EXAMPLES", "30")), deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                 HealthCheck.function_scoped_fixture])
@given(
    exprs=st.lists(any_expr(5), min_size=25, max_size=25),
    ints=st.fixed_dictionaries({n: var_int for n in INT_VARS}),
    reals=st.fixed_dictionaries({n: var_real for n in REAL_VARS}),
)
def test_expressions_compute_what_c_computes(tmp_path, exprs, ints, reals):
    ev = Evaluator(ints, reals)
    texts = []
    for e in exprs:
        fixed = ev.fix(e)[0]
        texts.append((fixed.type, render(fixed, False), render(fixed, True)))
    c_results = run_c(tmp_path, texts, ints, reals)
    ours = run_calc(texts, ints, reals)
    for (_, text, c_text), cr, mine in zip(texts, c_results, ours, strict=True):
        assert same(cr, mine), (
            f"\n  expression: {text}\n  as C:       {c_text}\n"
            f"  C gives {cr}, vcontroller gives {mine}\n  ints {ints}\n  reals {reals}"
        )


# A few fixed expressions that once went wrong or are easy to get wrong, always checked.
FIXED = [
    ("int", "0xFFFFFFFF / 2"), ("int", "-7 % 3 + 7 % -3 * 10"), ("int", "ia << 31 >> 31"),
    ("int", "~ia + !ib * 3 - -ic"), ("int", "ia * ib + ic / (id | 1)"),
    ("real", "ceil(-0.5)"), ("real", "floor(-0.0)"), ("real", "ceil(ra - 0.75)"),
    ("real", "-(ra - ra)"), ("real", "pow(-0.0, -3.0)"), ("real", "fmod(-ra, 0.25)"),
    ("int", "1 < 2 == 3 > 4 & 5 | 6 ^ 7"), ("int", "ra ? ia : ib"), ("real", "ia ? ra : ib"),
]


def test_fixed_expressions_compute_what_c_computes(tmp_path):
    ints = {"ia": 5, "ib": -3, "ic": INT_MIN, "id": 2}
    reals = {"ra": 0.5, "rb": -0.0, "rc": math.inf, "rd": math.nan}
    texts = [(typ, text, text.replace("0xFFFFFFFF", "((int)0xFFFFFFFFu)"))
             for typ, text in FIXED]
    c_results = run_c(tmp_path, texts, ints, reals)
    ours = run_calc(texts, ints, reals)
    for (typ, text, _), cr, mine in zip(texts, c_results, ours, strict=True):
        assert same(cr, mine), f"{typ} {text}: C gives {cr}, vcontroller gives {mine}"


# ------------------------------------------------------------------ whole programs
# Statements too: random programs (assignments, compound assignments, array elements, if/else
# with and without braces, for and while loops with break and continue) run once in C and
# once as a calculation; every variable must end with the same value.  Expressions here are
# kept free of undefined behaviour by construction, since values change as loops run: an int
# divisor is (e & 15) + 2 (not + 1: gcc rewrites -(a / b) as a / -b, which traps for INT_MIN
# and b = 1) and there is no conversion of a real to int.
COUNTERS = ["i0", "i1", "i2"]


@st.composite
def safe_int(draw, depth: int) -> Node:
    if depth <= 0 or draw(st.integers(0, 9)) < 3:
        leaf = draw(st.sampled_from(["lit", "hex", "var", "var", "counter", "elem"]))
        if leaf == "lit":
            return draw(int_literal)
        if leaf == "hex":
            return draw(hex_literal)
        if leaf == "counter":
            return Node("var", "int", draw(st.sampled_from(COUNTERS)))
        if leaf == "elem":
            return Node("index", "int", "ha", (draw(safe_int(0)),))
        return Node("var", "int", draw(st.sampled_from(INT_VARS)))
    kind = draw(st.sampled_from(["op", "op", "op", "div", "shift", "cmp", "logic", "unary",
                                 "tern"]))
    d = depth - 1
    if kind == "op":
        op = draw(st.sampled_from(["+", "-", "*", "&", "|", "^"]))
        node = Node("bin", "int", op, (draw(safe_int(d)), draw(safe_int(d))))
    elif kind == "div":
        masked = Node("bin", "int", "&", (draw(safe_int(d)), lit_i(15)), paren=True)
        divisor = Node("bin", "int", "+", (masked, lit_i(2)), paren=True)
        node = Node("bin", "int", draw(st.sampled_from(["/", "%"])), (draw(safe_int(d)), divisor))
    elif kind == "shift":
        count = Node("bin", "int", "&", (draw(safe_int(d)), lit_i(31)), paren=True)
        node = Node("bin", "int", draw(st.sampled_from(["<<", ">>"])), (draw(safe_int(d)), count))
    elif kind == "cmp":
        node = Node("bin", "int", draw(st.sampled_from(CMP_OPS)),
                    (draw(safe_any(d)), draw(safe_any(d))))
    elif kind == "logic":
        node = Node("bin", "int", draw(st.sampled_from(LOGIC_OPS)),
                    (draw(safe_any(d)), draw(safe_any(d))))
    elif kind == "unary":
        node = unary(draw(st.sampled_from(["-", "~", "!"])), draw(safe_int(d)), "int")
    else:
        node = Node("tern", "int", None, (draw(safe_any(d)), draw(safe_int(d)), draw(safe_int(d))))
    return Node(node.kind, node.type, node.value, node.kids, paren=draw(st.integers(0, 7)) == 0)


@st.composite
def safe_real(draw, depth: int) -> Node:
    if depth <= 0 or draw(st.integers(0, 9)) < 3:
        leaf = draw(st.sampled_from(["lit", "var", "var", "elem"]))
        if leaf == "lit":
            return draw(real_literal)
        if leaf == "elem":
            return Node("index", "real", "hr", (draw(safe_int(0)),))
        return Node("var", "real", draw(st.sampled_from(REAL_VARS)))
    kind = draw(st.sampled_from(["op", "op", "op", "mixed", "unary", "tern", "cast", "call"]))
    d = depth - 1
    if kind == "op":
        node = Node("bin", "real", draw(st.sampled_from(REAL_OPS)),
                    (draw(safe_real(d)), draw(safe_real(d))))
    elif kind == "mixed":
        node = Node("bin", "real", draw(st.sampled_from(REAL_OPS)),
                    (draw(safe_int(d)), draw(safe_real(d))))
    elif kind == "unary":
        node = unary("-", draw(safe_real(d)), "real")
    elif kind == "tern":
        node = Node("tern", "real", None, (draw(safe_any(d)), draw(safe_real(d)),
                                           draw(safe_any(d))))
    elif kind == "cast":
        node = Node("cast", "real", "real", (draw(safe_int(d)),))
    else:
        node = Node("call", "real", draw(st.sampled_from(["sqrt", "sin", "floor", "fabs", "exp"])),
                    (draw(safe_any(d)),))
    return Node(node.kind, node.type, node.value, node.kids, paren=draw(st.integers(0, 7)) == 0)


def safe_any(depth: int):
    return st.one_of(safe_int(depth), safe_real(depth))


@st.composite
def statement(draw, depth: int, loop: int) -> tuple:
    """A statement tree; ``loop`` is the number of enclosing loops."""
    kinds = ["assign"] * 5 + ["elem", "compound", "compound"]
    if depth > 0:
        kinds += ["if", "if", "ifelse", "block"]
        if loop < len(COUNTERS):
            kinds += ["for", "while"]
    if loop:
        kinds += ["break", "continue"]
    kind = draw(st.sampled_from(kinds))
    d = depth - 1
    if kind == "assign":
        if draw(st.booleans()):
            return ("assign", Node("var", "int", draw(st.sampled_from(INT_VARS))), "=",
                    draw(safe_int(3)))
        return ("assign", Node("var", "real", draw(st.sampled_from(REAL_VARS))), "=",
                draw(safe_any(3)))
    if kind == "elem":
        if draw(st.booleans()):
            target = Node("index", "int", "ha", (draw(safe_int(2)),))
            return ("assign", target, draw(st.sampled_from(["=", "+=", "-="])), draw(safe_int(3)))
        target = Node("index", "real", "hr", (draw(safe_int(2)),))
        return ("assign", target, draw(st.sampled_from(["=", "+=", "*=", "/="])),
                draw(safe_any(3)))
    if kind == "compound":
        if draw(st.booleans()):
            target = Node("var", "int", draw(st.sampled_from(INT_VARS)))
            op = draw(st.sampled_from(["+=", "-=", "*=", "/="]))
            value = draw(safe_int(3))
            if op == "/=":
                masked = Node("bin", "int", "&", (value, lit_i(15)), paren=True)
                value = Node("bin", "int", "+", (masked, lit_i(2)), paren=True)
            return ("assign", target, op, value)
        return ("assign", Node("var", "real", draw(st.sampled_from(REAL_VARS))),
                draw(st.sampled_from(["+=", "-=", "*=", "/="])), draw(safe_any(3)))
    if kind in ("if", "ifelse"):
        other = draw(statement(d, loop)) if kind == "ifelse" else None
        return ("if", draw(safe_any(2)), draw(statement(d, loop)), other, draw(st.booleans()))
    if kind == "block":
        return ("block", draw(st.lists(statement(d, loop), max_size=3)))
    if kind in ("for", "while"):
        body = draw(st.lists(statement(d, loop + 1), min_size=1, max_size=3))
        return (kind, COUNTERS[loop], draw(st.integers(0, 4)), body)
    if draw(st.booleans()):
        return ("if", draw(safe_any(1)), (kind,), None, False)
    return (kind,)


def render_stmt(t: tuple, c: bool) -> str:
    kind = t[0]
    if kind == "assign":
        _, target, op, value = t
        return f"{render(target, c)} {op} {render(value, c)};"
    if kind == "if":
        _, cond, then, other, braces = t
        then_text = render_stmt(then, c)
        if braces:
            then_text = "{ " + then_text + " }"
        text = f"if ({render(cond, c)}) {then_text}"
        if other is not None:
            text += " else " + render_stmt(other, c)
        return text
    if kind == "block":
        return "{ " + " ".join(render_stmt(s, c) for s in t[1]) + " }"
    if kind == "for":
        _, k, n, body = t
        inner = " ".join(render_stmt(s, c) for s in body)
        return f"for ({k} = 0; {k} < {n}; {k} += 1) {{ {inner} }}"
    if kind == "while":  # the counter steps first, so a continue cannot skip it
        _, k, n, body = t
        inner = " ".join(render_stmt(s, c) for s in body)
        return f"{{ {k} = 0; while ({k} < {n}) {{ {k} += 1; {inner} }} }}"
    return f"{kind};"


def program_texts(stmts: list[tuple], ints: dict, reals: dict, harr: list[int],
                  rarr: list[float], tag: str) -> tuple[str, str]:
    """(calc script, C function) for one program; both end by reporting every variable."""
    ilits = {n: ("-2147483647 - 1" if v == INT_MIN else str(v)) for n, v in ints.items()}
    calc = [f"int {n} = {ilits[n]};" for n in ints]
    calc += [f"real {n} = {_calc_real(v)};" for n, v in reals.items()]
    calc += [f"int {k};" for k in COUNTERS]
    hlits = ["(-2147483647 - 1)" if v == INT_MIN else str(v) for v in harr]
    calc.append(f"int ha[8] = {{{', '.join(hlits)}}};")
    calc.append(f"real hr[8] = {{{', '.join(_calc_real(v) for v in rarr)}}};")
    calc += [render_stmt(s, False) for s in stmts]
    cfun = [f"static void {tag}(void) {{"]
    cfun += [f"  int {n} = {ilits[n]};" for n in ints]
    cfun += [f"  double {n} = {_c_double(v)};" for n, v in reals.items()]
    cfun += [f"  int {k} = 0;" for k in COUNTERS]
    cfun.append(f"  int ha[8] = {{{', '.join(hlits)}}};")
    cfun.append(f"  double hr[8] = {{{', '.join(_c_double(v) for v in rarr)}}};")
    cfun += ["  " + render_stmt(s, True) for s in stmts]
    ints_out = [*ints, *COUNTERS, *(f"ha[{i}]" for i in range(8))]
    reals_out = [*reals, *(f"hr[{i}]" for i in range(8))]
    for k, name in enumerate(ints_out):
        calc.append(f'"{tag}i{k}" = real({name});')
        cfun.append(f'  printf("I %d\\n", {name});')
    for k, name in enumerate(reals_out):
        calc.append(f'"{tag}n{k}" = real({name} != {name});')
        calc.append(f'"{tag}r{k}" = {name} != {name} ? 0.0 : {name};')
        cfun.append(f"  pr({name});")
    cfun.append("}")
    return "\n".join(calc) + "\n", "\n".join(cfun) + "\n"


programs = st.tuples(
    st.lists(statement(3, 0), min_size=1, max_size=6),
    st.fixed_dictionaries({n: var_int for n in INT_VARS}),
    st.fixed_dictionaries({n: var_real for n in REAL_VARS}),
    st.lists(var_int, min_size=8, max_size=8),
    st.lists(var_real, min_size=8, max_size=8),
)


@settings(max_examples=int(os.environ.get("VC_CALC_C_EXAMPLES", "30")) // 2, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                 HealthCheck.function_scoped_fixture])
@given(st.lists(programs, min_size=8, max_size=8))
def test_programs_compute_what_c_computes(tmp_path, progs):
    gcc = shutil.which("gcc")
    if gcc is None:
        pytest.fail("gcc not found: install gcc (the project test script installs it); the "
                    "C-semantics property test needs it")
    scripts, cfuns = [], []
    for k, (stmts, ints, reals, harr, rarr) in enumerate(progs):
        calc, cfun = program_texts(stmts, ints, reals, harr, rarr, f"p{k}")
        scripts.append(calc)
        cfuns.append(cfun)
    lines = [
        "#include <math.h>", "#include <stdint.h>", "#include <stdio.h>", "#include <string.h>",
        "static void pr(double v) { uint64_t b; memcpy(&b, &v, 8);",
        '  printf("R %d %016llx\\n", isnan(v) ? 1 : 0, (unsigned long long)b); }',
        *cfuns,
        "int main(void) {", *(f"  p{k}();" for k in range(len(progs))), "  return 0;", "}",
    ]
    src = tmp_path / "progs.c"
    exe = tmp_path / "progs"
    src.write_text("\n".join(lines) + "\n")
    build = subprocess.run(
        [gcc, "-O0", "-fwrapv", "-fno-builtin", "-ffp-contract=off", "-w", "-o", str(exe),
         str(src), "-lm"], capture_output=True, text=True, check=False)
    assert build.returncode == 0, build.stderr
    c_lines = subprocess.run([str(exe)], capture_output=True, text=True, check=True,
                             timeout=60).stdout.splitlines()
    pos = 0
    for k, calc in enumerate(scripts):
        result = compile_source(calc, f"p{k}.calc")
        assert result.ok, result.bag.render() + "\n" + calc
        prog = CalcProgram(result.unit, 1024)
        rows = prog.run(1)
        assert prog.fault is None, f"{prog.fault}\n{calc}"
        values = dict(zip(prog.outputs, rows[0][1:], strict=True))
        nints = len(INT_VARS) + len(COUNTERS) + 8
        for i in range(nints):
            want = int(c_lines[pos].split()[1])
            pos += 1
            assert int(values[f"p{k}i{i}"]) == want, f"int output {i}\n{calc}"
        for i in range(len(REAL_VARS) + 8):
            _, nan, bits = c_lines[pos].split()
            pos += 1
            mine = values[f"p{k}r{i}"]
            if nan == "1" or values[f"p{k}n{i}"]:
                assert (nan == "1") == (values[f"p{k}n{i}"] == 1.0), f"real {i}\n{calc}"
            else:
                c_value = struct.unpack("<d", struct.pack("<Q", int(bits, 16)))[0]
                assert struct.unpack("<Q", struct.pack("<d", mine))[0] == int(bits, 16), (
                    f"real output {i}: C gives {c_value!r}, vcontroller {mine!r}\n{calc}")
    assert pos == len(c_lines)
