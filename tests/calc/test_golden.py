"""Golden tests of the calculation language: every operator, statement and built-in.

Each expectation is written by hand (C semantics: 32-bit two's-complement ints, IEEE doubles)
or computed by an independent formula (Python's math module, a hand-written recurrence), never
by the code under test.  Operators and pure functions are checked twice: with literal operands,
which the compiler folds, and with variables or input signals, which the generated code
computes at run time.
"""

from __future__ import annotations

import math
import statistics

import pytest
from calc_helpers import INT_MAX, INT_MIN, compiled, last, program, run, same_float, series

NAN = math.nan
INF = math.inf


def ilit(v: int) -> str:
    """An int literal as the language (and C) can spell it."""
    if v == INT_MIN:
        return "(-2147483647 - 1)"
    return f"({v})" if v < 0 else str(v)


def rlit(v: float) -> str:
    if math.isnan(v):
        return "(0.0 / 0.0)"
    if math.isinf(v):
        return "1e999" if v > 0 else "(-1e999)"
    text = repr(float(v))
    return f"(-{text[1:]})" if text.startswith("-") else text


def value(expr: str, decls: str = "", **kw) -> float:
    """The value of a real (or int) expression, NaN included (a NaN output would fault)."""
    src = (
        f"{decls}\nreal v__;\nv__ = {expr};\n"
        '"isnan" = real(v__ != v__);\n"val" = v__ != v__ ? 0.0 : v__;\n'
    )
    out = last(src, **kw)
    return NAN if out["isnan"] else out["val"]


def int_value(expr: str, decls: str = "", **kw) -> int:
    """The value of an int expression; the expression must have type int (no conversion)."""
    src = f'{decls}\nint r__;\nr__ = {expr};\n"o" = real(r__);\n'
    result = compiled(src, rate=kw.get("rate", 1024))
    assert not result.bag.items, f"{expr!r} is not an int expression:\n{result.bag.render()}"
    out = last(src, **kw)["o"]
    assert out == int(out)
    return int(out)


def both_int(a: int, op: str, b: int) -> tuple[int, int]:
    """``a op b`` folded at compile time and computed at run time."""
    folded = int_value(f"{ilit(a)} {op} {ilit(b)}")
    runtime = int_value(f"x {op} y", f"int x = {ilit(a)}, y = {ilit(b)};")
    return folded, runtime


# ------------------------------------------------------------------ int operators
INT_CASES = [
    # C division truncates toward zero; the remainder has the sign of the dividend
    (7, "/", 2, 3), (-7, "/", 2, -3), (7, "/", -2, -3), (-7, "/", -2, 3),
    (1, "/", 2, 0), (-1, "/", 2, 0), (0, "/", -5, 0),
    (7, "%", 3, 1), (-7, "%", 3, -1), (7, "%", -3, 1), (-7, "%", -3, -1),
    (6, "%", 3, 0), (-6, "%", 4, -2), (INT_MIN, "%", 7, -2), (INT_MIN, "/", 2, -1073741824),
    # 32-bit wrap
    (INT_MAX, "+", 1, INT_MIN), (INT_MIN, "-", 1, INT_MAX), (INT_MAX, "-", -1, INT_MIN),
    (65536, "*", 65536, 0), (46341, "*", 46341, -2147479015), (INT_MIN, "*", -1, INT_MIN),
    (INT_MAX, "*", INT_MAX, 1), (INT_MAX, "+", INT_MAX, -2),
    # INT_MIN / -1 overflows; like every int operation it wraps (C would trap or is undefined)
    (INT_MIN, "/", -1, INT_MIN), (INT_MIN, "%", -1, 0),
    # shifts (arithmetic right shift, as gcc)
    (1, "<<", 31, INT_MIN), (3, "<<", 30, -1073741824), (-1, "<<", 4, -16),
    (0x40000000, "<<", 1, INT_MIN), (5, "<<", 0, 5), (-16, ">>", 2, -4), (-1, ">>", 31, -1),
    (INT_MIN, ">>", 31, -1), (INT_MAX, ">>", 30, 1), (5, ">>", 1, 2), (-5, ">>", 1, -3),
    # bitwise
    (0xF0, "&", 0x3C, 0x30), (0xF0, "|", 0x3C, 0xFC), (0xF0, "^", 0x3C, 0xCC),
    (-1, "&", 0x7F, 127), (INT_MIN, "|", 1, -2147483647), (-1, "^", INT_MAX, INT_MIN),
    (-8, "&", -3, -8), (-8, "|", 3, -5),
    # relational and equality give 0/1
    (3, "<", 5, 1), (5, "<", 3, 0), (3, "<=", 3, 1), (4, "<=", 3, 0), (3, ">", 3, 0),
    (4, ">", 3, 1), (3, ">=", 3, 1), (2, ">=", 3, 0), (INT_MIN, "<", INT_MAX, 1),
    (-1, "==", -1, 1), (-1, "!=", -1, 0), (2, "==", 3, 0), (2, "!=", 3, 1),
    # logical: any non-zero is true, the result is 0/1
    (2, "&&", 3, 1), (2, "&&", 0, 0), (0, "&&", 7, 0), (0, "||", -5, 1), (0, "||", 0, 0),
    (INT_MIN, "&&", 1, 1), (-3, "||", 0, 1),
]


@pytest.mark.parametrize(("a", "op", "b", "expected"), INT_CASES)
def test_int_binary_operator(a, op, b, expected):
    folded, runtime = both_int(a, op, b)
    assert folded == expected
    assert runtime == expected


@pytest.mark.parametrize(
    ("expr", "expected"),
    [
        ("-(-3)", 3), ("- -3", 3), ("+5", 5), ("-x", -7), ("+x", 7), ("!0", 1), ("!7", 0),
        ("!(-1)", 0), ("!x", 0), ("!!x", 1), ("~0", -1), ("~5", -6), ("~x", -8),
        ("~(-2147483647 - 1)", INT_MAX), ("-(-2147483647 - 1)", INT_MIN), ("-m", INT_MIN),
        ("~m", INT_MAX), ("-~0", 1), ("~~x", 7), ("!m", 0), ("!z", 1),
    ],
)
def test_int_unary_operators(expr, expected):
    assert int_value(expr, "int x = 7, z = 0, m = -2147483647 - 1;") == expected


@pytest.mark.parametrize(
    ("expr", "expected"),
    [
        # int results are wrapped before anything that is not modular uses them
        ("real(x + 1) > 0.0", 0), ("(x + 1) / 2", -1073741824), ("(x + 1) > 0", 0),
        ("!(x + x + 2)", 1), ("(x + x + 2) ? 5 : 7", 7), ("abs(x + 1)", INT_MIN),
        ("min(x + 1, 0)", INT_MIN), ("max(x + 1, -5)", -5), ("-(x + 1)", INT_MIN),
        ("~(x + 1)", INT_MAX), ("h[x + x + 3]", 20), ("int(x + 1)", INT_MIN),
        ("(x + 1) >> 1", -1073741824), ("(x * x) % 10", 1), ("x + 1 == -2147483647 - 1", 1),
        ("(x + 1) & -1", INT_MIN), ("x + 1 < 0 && 1", 1), ("(x + 1) % 3", -2),
        ("clamp(x + 1, -10, 10)", -10), ("sign(x + 1)", -1), ("(x + 1) * 2", 0),
        ("x + 1 - 1", INT_MAX), ("(x << 1) >> 1", -1),
    ],
)
def test_int_wrap_is_applied_before_non_modular_operations(expr, expected):
    assert int_value(expr, "int x = 2147483647; int h[3] = {10, 20, 30};") == expected


@pytest.mark.parametrize(
    ("expr", "expected"),
    [
        ("(x + 1) * 0.5", 1.0), ("0.5 * (x + 1)", 1.0), ("0.1 + (x + 1)", 2.1),
        ("(x + 1) / 4.0", 0.5), ("(x + 1) - 0.25", 1.75), ("(m + 1) * 0.5", -1073741824.0),
        ("(m + m) + 0.5", -1.5), ("real(m + 1) * 2.0", -4294967296.0),
        ("(x * 3) * 0.5 + (x - 3) * 0.25", 1.0), ("(x + 1) < 2.5", 1),
    ],
)
def test_lazily_wrapped_int_operands_of_real_operators(expr, expected):
    assert value(expr, "int x = 1, m = 2147483647;") == expected


def test_int_wrap_on_assignment_and_compound_assignment():
    src = """
    int a = 2147483647, b = -2147483647 - 1, c = 65536, d = -7, e = 7;
    a += 1; b -= 1; c *= c; d /= 2; e /= -2;
    "a" = real(a); "b" = real(b); "c" = real(c); "d" = real(d); "e" = real(e);
    """
    assert last(src) == {"a": INT_MIN, "b": INT_MAX, "c": 0.0, "d": -3.0, "e": -3.0}


def test_int_wrap_accumulates_over_ticks():
    src = 'int n = 2147483646; n += 1; "o" = real(n);'
    assert series(src, "o", 3) == [INT_MAX, INT_MIN, INT_MIN + 1]


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("0x10", 16), ("0X1f", 31), ("0xabcdef", 11259375), ("0xABCDEF", 11259375),
        ("0x0", 0), ("0x7FFFFFFF", INT_MAX), ("0x80000000", INT_MIN), ("0xFFFFFFFF", -1),
        ("0xFFFFFFFE", -2), ("0xFFFFFFFF + 1", 0), ("0x10 * 0x10", 256), ("2147483647", INT_MAX),
        ("0", 0), ("1234567890", 1234567890),
    ],
)
def test_int_literals_and_hex(text, expected):
    assert int_value(text) == expected


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("1.5e3", 1500.0), (".5", 0.5), ("5.", 5.0), ("2E-2", 0.02), ("1e2", 100.0),
        ("1e2 / 8", 12.5), ("1.0e+2", 100.0), ("3.25", 3.25), ("0.0", 0.0),
        ("1e-310", 1e-310), ("1.7976931348623157e308", 1.7976931348623157e308), ("1e999", INF),
    ],
)
def test_real_literals(text, expected):
    assert value(text) == expected


def test_exponent_literal_is_real_not_int():
    result = compiled('int i; i = 1e2;')
    assert [d.severity for d in result.bag.items] == ["warning"]  # real -> int
    assert int_value("int(1e2) / 8") == 12


# ------------------------------------------------------------------ precedence
PRECEDENCE = [
    ("2 + 3 * 4", 14), ("(2 + 3) * 4", 20), ("10 - 4 - 3", 3), ("100 / 10 / 5", 2),
    ("2 * 3 % 4", 2), ("7 % 4 * 3", 9), ("2 * 3 / 4", 1), ("2 * (3 / 4)", 0),
    ("1 << 2 + 1", 8), ("1 + 2 << 1", 6), ("256 >> 2 >> 1", 32), ("1 << 3 < 9", 1),
    ("3 < 2 == 0", 1), ("3 > 2 > 1", 0), ("2 == 2 < 3", 0), ("5 & 3 == 3", 1),
    ("2 + 2 & 1", 0), ("1 | 1 ^ 1", 1), ("6 & 3 ^ 1", 3), ("1 | 2 ^ 3 & 4", 3),
    ("2 | 1 && 0", 0), ("0 && 1 || 1", 1), ("1 || 1 && 0", 1), ("1 || 0 ? 5 : 7", 5),
    ("0 ? 1 : 0 ? 2 : 3", 3), ("1 ? 0 : 1 ? 2 : 3", 0), ("1 ? 2 : 3 + 10", 2),
    ("0 ? 2 : 3 + 10", 13), ("!1 + 1", 1), ("!0 * 5", 5), ("-2 * -3", 6), ("~1 + 1", -1),
    ("-7 / 2", -3), ("- 7 % 3", -1), ("1 - -1", 2), ("- - 1", 1), ("!!5", 1), ("-2 << 1", -4),
    ("1 + 2 * 3 - 4 / 2 % 3", 5), ("(1 + 2) * (3 - 4) / 2", -1), ("~0 & 5", 5),
    ("1 ? 2 ? 3 : 4 : 5", 3), ("0 || 2 & 1", 0), ("1 < 2 ? 10 : 20", 10),
]


@pytest.mark.parametrize(("expr", "expected"), PRECEDENCE)
def test_precedence_and_associativity(expr, expected):
    assert int_value(expr) == expected


@pytest.mark.parametrize(("expr", "expected"), PRECEDENCE)
def test_precedence_and_associativity_at_run_time(expr, expected):
    # the same expressions on variables, which are not folded
    names = "abcdefghijklmnopq"
    digits = iter(names)
    decls, out = [], []
    i = 0
    while i < len(expr):
        if expr[i].isdigit():
            j = i
            while j < len(expr) and expr[j].isdigit():
                j += 1
            name = next(digits)
            decls.append(f"{name} = {expr[i:j]}")
            out.append(name)
            i = j
        else:
            out.append(expr[i])
            i += 1
    assert int_value("".join(out), f"int {', '.join(decls)};") == expected


@pytest.mark.parametrize(
    ("expr", "expected"),
    [
        ("1.0 + 2.0 * 3.0", 7.0), ("7 / 2 * 2.0", 6.0), ("7 / 2.0 * 2", 7.0),
        ("2.0 * 7 / 2", 7.0), ("1.0 - 0.5 - 0.25", 0.25), ("8.0 / 4.0 / 2.0", 1.0),
        ("-2.0 * -0.5", 1.0), ("1 ? 2 : 3.5", 2.0), ("0 ? 2 : 3.5", 3.5),
    ],
)
def test_real_precedence(expr, expected):
    assert value(expr) == expected


# ------------------------------------------------------------------ mixed int / real
@pytest.mark.parametrize(
    ("expr", "runtime", "expected"),
    [
        ("7 / 2.0", "s / h", 3.5), ("7.0 / 2", "r / t", 3.5), ("1 + 0.5", "o + f", 1.5),
        ("real(7) / 2", "real(s) / t", 3.5), ("real(7 / 2)", "real(s / t)", 3.0),
        ("3 % 2 + 0.5", "(s - 4) % t + f", 1.5), ("2 * 0.25", "t * q", 0.5),
        ("1 - 1.5", "o - (o + f)", -0.5), ("real(-2147483647 - 1) - 1.0", "real(-m - 1) - 1.0",
                                          -2147483649.0),
        ("real(2147483647) + 1.0", "real(m) + 1.0", 2147483648.0), ("7 + 0.0", "s + z", 7.0),
    ],
)
def test_mixed_int_real_promotes_to_real(expr, runtime, expected):
    decls = "int s = 7, t = 2, o = 1, m = 2147483647; real h = 2.0, r = 7.0, f = 0.5, q = 0.25;"
    decls += " real z = 0.0;"
    assert value(expr) == expected
    assert value(runtime, decls) == expected


@pytest.mark.parametrize(
    ("expr", "expected"),
    [
        ("int(3.9)", 3), ("int(-3.9)", -3), ("int(0.5) + int(-0.5)", 0), ("int(-0.0)", 0),
        ("int(2147483647.9)", INT_MAX), ("int(-2147483648.9)", INT_MIN), ("int(7.0) / 2", 3),
        ("int(1e2)", 100), ("1 < 1.5", 1), ("2 == 2.0", 1), ("2 != 2.0", 0), ("-1 < -0.5", 1),
        ("0.1 + 0.2 == 0.3", 0), ("1.5 > 1", 1),
    ],
)
def test_int_conversion_and_mixed_comparisons(expr, expected):
    assert int_value(expr) == expected


def test_int_conversion_at_run_time():
    decls = "real a = 3.9, b = -3.9, c = 2147483647.9, d = -2147483648.9, e = -0.5;"
    assert int_value("int(a)", decls) == 3
    assert int_value("int(b)", decls) == -3
    assert int_value("int(c)", decls) == INT_MAX
    assert int_value("int(d)", decls) == INT_MIN
    assert int_value("int(e)", decls) == 0
    assert value("real(i) / 2", "int i = 7;") == 3.5


# ------------------------------------------------------------------ real operators and IEEE
REAL_CASES = [
    (1.5, "+", 2.25, 3.75), (1.5, "-", 2.25, -0.75), (1.5, "*", -2.0, -3.0),
    (1.0, "/", 4.0, 0.25), (0.1, "+", 0.2, 0.30000000000000004),
    (1.0, "/", 0.0, INF), (-1.0, "/", 0.0, -INF), (1.0, "/", -0.0, -INF),
    (-1.0, "/", -0.0, INF), (0.0, "/", 0.0, NAN), (INF, "/", 0.0, INF), (NAN, "/", 0.0, NAN),
    (INF, "-", INF, NAN), (INF, "+", INF, INF), (0.0, "*", INF, NAN), (1e308, "*", 10.0, INF),
    (1e308, "/", 1e-10, INF), (-1e308, "*", 10.0, -INF), (5e-324, "/", 2.0, 0.0),
    (NAN, "+", 1.0, NAN), (1.0, "-", NAN, NAN), (NAN, "*", 0.0, NAN),
    (INF, "<", NAN, 0.0), (NAN, "==", NAN, 0.0), (NAN, "!=", NAN, 1.0), (NAN, "<", 1.0, 0.0),
    (NAN, ">=", 1.0, 0.0), (-0.0, "==", 0.0, 1.0), (-INF, "<", INF, 1.0),
    (NAN, "&&", 1.0, 1.0), (0.0, "||", NAN, 1.0), (-0.0, "||", 0.0, 0.0), (0.5, "&&", 0.25, 1.0),
]


@pytest.mark.parametrize(("a", "op", "b", "expected"), REAL_CASES)
def test_real_binary_operator(a, op, b, expected):
    folded = value(f"{rlit(a)} {op} {rlit(b)}")
    runtime = value(f'"a" {op} "b"', inputs={"a": a, "b": b})
    assert same_float(folded, expected), folded
    assert same_float(runtime, expected), runtime


@pytest.mark.parametrize(
    ("expr", "expected"),
    [
        ("-x", -1.5), ("+x", 1.5), ("-z", -0.0), ("-(-z)", 0.0), ("!z", 1), ("!nz", 1),
        ("!x", 0), ("!n", 0), ("!!n", 1), ("-n", NAN), ("-(0.0)", -0.0), ("!i", 0),
        ("x ? 1 : 2", 1.0), ("z ? 1 : 2", 2.0), ("nz ? 1 : 2", 2.0), ("n ? 1 : 2", 1.0),
    ],
)
def test_real_unary_operators_and_truth(expr, expected):
    decls = "real x = 1.5, z = 0.0, nz = -0.0, n = 0.0 / 0.0, i = 1e999;"
    assert same_float(value(expr, decls), expected)


def test_relational_and_logical_give_int():
    # assigning them to an int needs no conversion, so no warning
    src = """
    real a = 0.5, b = 2.5; int r, s, t, u, v;
    r = a < b; s = a == b; t = a && b; u = a || 0.0; v = !a;
    "o" = real(r * 10000 + s * 1000 + t * 100 + u * 10 + v);
    """
    result = compiled(src)
    assert not result.bag.items
    assert last(src)["o"] == 10110.0


# ------------------------------------------------------------------ statements
def test_assignment_operators_on_reals_and_ints():
    src = """
    real a = 10.0; int i = 10;
    a += 2.5; a -= 0.5; a *= 3.0; a /= 4.0;
    i += 5; i -= 3; i *= -4; i /= 5;
    "a" = a; "i" = real(i);
    """
    assert last(src) == {"a": 9.0, "i": -9.0}


def test_compound_assignment_on_signals_and_elements():
    src = """
    real h[3] = {1.0, 2.0, 3.0}; int k[2] = {7, -7}; int j = 1;
    h[0] += 10.0; h[j] *= 4.0; h[2] /= 2.0; h[j + 1] -= 0.25;
    k[0] /= 2; k[j] /= 2;
    "s" += 1.0; "s" *= 3.0;
    "h0" = h[0]; "h1" = h[1]; "h2" = h[2]; "k0" = real(k[0]); "k1" = real(k[1]);
    """
    rows = run(src, 2)
    assert rows[0] == {"h0": 11.0, "h1": 8.0, "h2": 1.25, "k0": 3.0, "k1": -3.0, "s": 3.0}
    assert rows[1] == {"h0": 21.0, "h1": 32.0, "h2": 0.375, "k0": 1.0, "k1": -1.0, "s": 12.0}


def test_if_else_with_and_without_braces():
    src = """
    real x; x = "x";
    if (x > 0.0) "a" = 1.0; else "a" = -1.0;
    if (x > 0.0) { "b" = 1.0; "c" = 2.0; } else { "b" = -1.0; "c" = -2.0; }
    if (x > 10.0) "d" = 1.0;
    else if (x > 0.0) "d" = 2.0;
    else "d" = 3.0;
    """
    assert last(src, inputs={"x": 5.0}) == {"a": 1.0, "b": 1.0, "c": 2.0, "d": 2.0}
    assert last(src, inputs={"x": -5.0}) == {"a": -1.0, "b": -1.0, "c": -2.0, "d": 3.0}
    assert last(src, inputs={"x": 50.0}) == {"a": 1.0, "b": 1.0, "c": 2.0, "d": 1.0}


@pytest.mark.parametrize(
    ("outer", "inner", "expected"), [(0, 0, 5.0), (0, 1, 5.0), (1, 0, 2.0), (1, 1, 1.0)]
)
def test_dangling_else_binds_to_the_nearest_if(outer, inner, expected):
    src = f"""
    "o" = 5.0;
    if ({outer}) if ({inner}) "o" = 1.0; else "o" = 2.0;
    """
    assert last(src)["o"] == expected
    runtime = f"""
    int p = {outer}, q = {inner};
    "o" = 5.0;
    if (p) if (q) "o" = 1.0; else "o" = 2.0;
    """
    assert last(runtime)["o"] == expected


def test_while_loop():
    src = 'int i, s; i = 1; s = 0; while (i <= 10) { s += i; i += 1; } "o" = real(s);'
    assert last(src)["o"] == 55.0


def test_while_with_zero_iterations_and_constant_false():
    src = 'int s; s = 3; while (s > 10) s += 1; while (0) s = 99; "o" = real(s);'
    assert last(src)["o"] == 3.0


def test_for_loop_and_empty_parts():
    src = """
    int i, s, t;
    s = 0; for (i = 0; i < 5; i += 1) s += i * i;
    t = 0; i = 0;
    for (;;) { i += 1; if (i > 7) break; t += 1; }
    "s" = real(s); "t" = real(t); "i" = real(i);
    """
    assert last(src) == {"s": 30.0, "t": 7.0, "i": 8.0}


def test_continue_in_for_runs_the_step():
    src = """
    int i, s; s = 0;
    for (i = 0; i < 10; i += 1) { if (i % 2) continue; s += i; }
    "s" = real(s); "i" = real(i);
    """
    assert last(src) == {"s": 20.0, "i": 10.0}


def test_continue_in_while_rechecks_the_condition():
    src = """
    int i, s; i = 0; s = 0;
    while (i < 10) { i += 1; if (i % 3 == 0) continue; s += i; }
    "o" = real(s);
    """
    assert last(src)["o"] == 1 + 2 + 4 + 5 + 7 + 8 + 10


def test_nested_loops_with_break_and_continue():
    src = """
    int i, j, pairs, skipped, outer;
    pairs = 0; skipped = 0; outer = 0;
    for (i = 0; i < 6; i += 1) {
        if (i == 4) continue;          // skips i = 4, the step still runs
        if (i == 5) break;
        outer += 1;
        for (j = 0; j < 10; j += 1) {
            if (j == i) { skipped += 1; continue; }
            if (j > i + 2) break;      // leaves the inner loop only
            pairs += 1;
        }
    }
    "pairs" = real(pairs); "skipped" = real(skipped); "outer" = real(outer); "i" = real(i);
    """
    # i = 0..3: j runs 0..i+2 except j == i -> i + 2 pairs each
    assert last(src) == {"pairs": 2 + 3 + 4 + 5, "skipped": 4.0, "outer": 4.0, "i": 5.0}


def test_while_inside_for_continue_uses_the_inner_loop():
    src = """
    int i, j, n; n = 0;
    for (i = 0; i < 3; i += 1) {
        j = 0;
        while (j < 4) { j += 1; if (j == 2) continue; n += 1; }
    }
    "n" = real(n);
    """
    assert last(src)["n"] == 9.0


def test_blocks_scopes_and_shadowing():
    src = """
    int x; x = 1;
    { int x; x = 2; { int x; x = 3; "c" = real(x); } "b" = real(x); }
    "a" = real(x);
    """
    assert last(src) == {"c": 3.0, "b": 2.0, "a": 1.0}


def test_variables_declared_in_blocks_persist_between_ticks():
    src = """
    if ("Time" >= 0.0) { int c; c += 1; "c" = real(c); }
    { real acc; acc += 0.5; "acc" = acc; }
    int i;
    for (i = 0; i < 3; i += 1) { int k; k += 1; "k" = real(k); }
    """
    rows = run(src, 3)
    assert [r["c"] for r in rows] == [1.0, 2.0, 3.0]
    assert [r["acc"] for r in rows] == [0.5, 1.0, 1.5]
    assert [r["k"] for r in rows] == [3.0, 6.0, 9.0]


def test_variable_in_a_branch_keeps_its_value_while_the_branch_is_skipped():
    src = """
    if ("g" > 0.5) { int n; n += 1; "n" = real(n); }
    """
    rows = run(src, 6, inputs={"g": [1, 0, 0, 1, 0, 1]})
    assert [r["n"] for r in rows] == [1.0, 1.0, 1.0, 2.0, 2.0, 3.0]


def test_initializers_apply_once_at_load():
    src = """
    int n = 5; real r = 0.25, q; real a[3] = {1.0, 2.0}; int b[2] = {4};
    n += 1; r *= 2.0; q += 1.0; a[2] += 1.0; b[1] -= 1;
    { int inner = 100; inner += 1; "inner" = real(inner); }
    "n" = real(n); "r" = r; "q" = q; "a0" = a[0]; "a1" = a[1]; "a2" = a[2];
    "b0" = real(b[0]); "b1" = real(b[1]);
    """
    rows = run(src, 3)
    assert [r["n"] for r in rows] == [6.0, 7.0, 8.0]
    assert [r["r"] for r in rows] == [0.5, 1.0, 2.0]
    assert [r["q"] for r in rows] == [1.0, 2.0, 3.0]
    assert [r["a2"] for r in rows] == [1.0, 2.0, 3.0]
    assert [r["b1"] for r in rows] == [-1.0, -2.0, -3.0]
    assert [r["inner"] for r in rows] == [101.0, 102.0, 103.0]
    assert rows[-1]["a0"] == 1.0 and rows[-1]["a1"] == 2.0 and rows[-1]["b0"] == 4.0


def test_initializers_from_parameters_and_constant_expressions():
    src = """
    // @param g = 2.5
    real a = g * 2.0, b = sqrt(16.0) + Pi() - Pi(); int c = 7 / 2, d = 0x10 | 1;
    "a" = a; "b" = b; "c" = real(c); "d" = real(d);
    """
    assert last(src) == {"a": 5.0, "b": 4.0, "c": 3.0, "d": 17.0}
    assert last(src, params={"g": 1.0})["a"] == 2.0


def test_variables_start_at_zero():
    src = 'real z; int i; real h[2]; "z" = z; "i" = real(i); "h" = h[1]; z = 4.0; i = 3;'
    rows = run(src, 2)
    assert rows[0] == {"z": 0.0, "i": 0.0, "h": 0.0}
    assert rows[1] == {"z": 4.0, "i": 3.0, "h": 0.0}


def test_several_declarators_and_arrays():
    src = """
    int a = 1, b, c[2] = {3, 4}; real d[5], e = 1.5;
    d[4] = e; b = a + c[0] + c[1];
    "b" = real(b); "d" = d[4] + d[0];
    """
    assert last(src) == {"b": 8.0, "d": 1.5}


def test_empty_statement_and_call_statements():
    src = """
    real h[2];
    ;;
    shift(h, "x");
    fabs(-1.0);
    deriv("x");
    "o" = h[0] + h[1];
    """
    assert series(src, "o", 3, inputs={"x": [1.0, 2.0, 4.0]}) == [1.0, 3.0, 6.0]


def test_names_are_case_sensitive():
    src = 'real a, A; a = 1.0; A = 2.0; "o" = a * 10.0 + A; "O" = 3.0;'
    assert last(src) == {"o": 12.0, "O": 3.0}


def test_name_resolution_local_then_parameter_then_signal():
    src = """
    // @param g = 3.0
    // @param "Gain Two" = 5.0
    real g, x;
    g = 1.0; x = 2.0;
    "local" = g;          // unquoted: the local variable
    "param" = "g";        // quoted: skips locals, finds the parameter
    "spaced" = "Gain Two";
    "localx" = x;
    "signal" = "x";       // quoted: skips the local, reads the signal
    "y1" = y;             // unquoted, not local, not a parameter: the signal y
    """
    out = last(src, inputs={"x": 7.0, "y": 9.0})
    assert out == {"local": 1.0, "param": 3.0, "spaced": 5.0, "localx": 2.0, "signal": 7.0,
                   "y1": 9.0}


def test_parameter_used_unquoted_when_no_local():
    src = '// @param k = 4.0\n"o" = k * "x";'
    assert last(src, inputs={"x": 0.5})["o"] == 2.0
    assert last(src, inputs={"x": 0.5}, params={"k": 10.0})["o"] == 5.0


def test_quoted_names_with_spaces_are_signals():
    src = '"Aux Input B" = "Aux Input A" * 2.0;'
    assert last(src, inputs={"Aux Input A": 1.25}) == {"Aux Input B": 2.5}


# ------------------------------------------------------------------ signals
def test_signal_read_before_write_gives_last_ticks_value():
    src = """
    "p" = "q";          // q not yet written this tick: last tick's value (0 at first)
    "q" = "q" + 5.0;    // reading q before writing it: last tick's value
    "r" = "q";          // after the write: the value just assigned
    "o" = "o" + 1.0;
    """
    rows = run(src, 3)
    assert [r["p"] for r in rows] == [0.0, 5.0, 10.0]
    assert [r["q"] for r in rows] == [5.0, 10.0, 15.0]
    assert [r["r"] for r in rows] == [5.0, 10.0, 15.0]
    assert [r["o"] for r in rows] == [1.0, 2.0, 3.0]


def test_signal_written_only_sometimes_holds_its_value():
    src = 'if ("g" > 0.5) "o" = "x"; "p" = "o";'
    rows = run(src, 4, inputs={"g": [1, 0, 0, 1], "x": [1.0, 2.0, 3.0, 4.0]})
    assert [r["o"] for r in rows] == [1.0, 1.0, 1.0, 4.0]
    assert [r["p"] for r in rows] == [1.0, 1.0, 1.0, 4.0]


def test_builtin_time_and_tick_count():
    src = '"t" = "Time"; "n" = "System Tick Count"; "t2" = Time;'
    rows = run(src, 4, rate=100)
    assert [r["t"] for r in rows] == [0.0, 1 / 100, 2 / 100, 3 / 100]
    assert [r["t2"] for r in rows] == [0.0, 1 / 100, 2 / 100, 3 / 100]
    assert [r["n"] for r in rows] == [0.0, 1.0, 2.0, 3.0]


def test_output_header_order_is_first_appearance():
    prog = program('if (0) "c" = 1.0; "b" = 1.0; "a" = "c"; "c" = 2.0; "b" = 3.0;')
    assert prog.outputs == ["c", "b", "a"]


# ------------------------------------------------------------------ pure built-ins
MATH = [
    ("fabs", (-2.5,), 2.5), ("fabs", (-INF,), INF), ("fabs", (-0.0,), 0.0), ("fabs", (NAN,), NAN),
    ("sqrt", (2.0,), math.sqrt(2.0)), ("sqrt", (-1.0,), NAN), ("sqrt", (-0.0,), -0.0),
    ("sqrt", (INF,), INF), ("sqrt", (NAN,), NAN), ("sqrt", (-INF,), NAN),
    ("pow", (2.0, 10.0), 1024.0), ("pow", (2.0, 0.5), math.sqrt(2.0)), ("pow", (0.0, -1.0), INF),
    ("pow", (-0.0, -1.0), -INF), ("pow", (-0.0, -2.0), INF), ("pow", (-2.0, 0.5), NAN),
    ("pow", (10.0, 400.0), INF), ("pow", (-10.0, 401.0), -INF), ("pow", (-10.0, 400.0), INF),
    ("pow", (NAN, 0.0), 1.0), ("pow", (1.0, NAN), 1.0), ("pow", (2.0, -INF), 0.0),
    ("pow", (0.5, -INF), INF), ("pow", (-8.0, 1.0 / 3.0), NAN), ("pow", (-2.0, 3.0), -8.0),
    ("pow", (0.0, 0.0), 1.0), ("pow", (INF, -1.0), 0.0), ("pow", (-INF, 3.0), -INF),
    ("exp", (1.0,), math.e), ("exp", (0.0,), 1.0), ("exp", (1000.0,), INF),
    ("exp", (-1000.0,), 0.0), ("exp", (INF,), INF), ("exp", (-INF,), 0.0), ("exp", (NAN,), NAN),
    ("exp", (709.5,), math.exp(709.5)),
    ("log", (math.e,), 1.0), ("log", (0.0,), -INF), ("log", (-0.0,), -INF), ("log", (-1.0,), NAN),
    ("log", (INF,), INF), ("log", (NAN,), NAN), ("log10", (1000.0,), 3.0),
    ("log10", (0.0,), -INF), ("log10", (-5.0,), NAN), ("log10", (INF,), INF),
    ("sin", (math.pi / 2,), 1.0), ("sin", (0.5,), math.sin(0.5)), ("sin", (INF,), NAN),
    ("sin", (-0.0,), -0.0), ("cos", (0.0,), 1.0), ("cos", (-INF,), NAN), ("cos", (NAN,), NAN),
    ("tan", (0.25,), math.tan(0.25)), ("tan", (INF,), NAN),
    ("asin", (1.0,), math.pi / 2), ("asin", (2.0,), NAN), ("asin", (-1.0000001,), NAN),
    ("acos", (-1.0,), math.pi), ("acos", (-2.0,), NAN), ("acos", (NAN,), NAN),
    ("atan", (1.0,), math.pi / 4), ("atan", (INF,), math.pi / 2), ("atan", (-INF,), -math.pi / 2),
    ("atan2", (1.0, -1.0), 3 * math.pi / 4), ("atan2", (0.0, -0.0), math.pi),
    ("atan2", (-0.0, -1.0), -math.pi), ("atan2", (INF, INF), math.pi / 4),
    ("atan2", (1.0, 0.0), math.pi / 2), ("atan2", (NAN, 1.0), NAN),
    ("sinh", (1.0,), math.sinh(1.0)), ("sinh", (1000.0,), INF), ("sinh", (-1000.0,), -INF),
    ("cosh", (1.0,), math.cosh(1.0)), ("cosh", (-1000.0,), INF), ("cosh", (NAN,), NAN),
    ("tanh", (1.0,), math.tanh(1.0)), ("tanh", (INF,), 1.0), ("tanh", (-INF,), -1.0),
    ("floor", (-2.5,), -3.0), ("floor", (2.5,), 2.0), ("floor", (-0.0,), -0.0),
    ("floor", (0.5,), 0.0), ("floor", (INF,), INF), ("floor", (NAN,), NAN),
    ("floor", (1e300,), 1e300), ("ceil", (-2.5,), -2.0), ("ceil", (2.5,), 3.0),
    ("ceil", (-0.5,), -0.0), ("ceil", (-0.0,), -0.0), ("ceil", (-INF,), -INF),
    ("ceil", (NAN,), NAN), ("fmod", (-7.5, 2.0), -1.5), ("fmod", (7.5, -2.0), 1.5),
    ("fmod", (5.0, 0.0), NAN), ("fmod", (INF, 2.0), NAN), ("fmod", (2.0, INF), 2.0),
    ("fmod", (-0.0, 1.0), -0.0), ("fmod", (NAN, 1.0), NAN),
]


@pytest.mark.parametrize(("name", "args", "expected"), MATH)
def test_math_function(name, args, expected):
    literal = value(f"{name}({', '.join(rlit(a) for a in args)})")
    signals = "abc"[: len(args)]
    runtime = value(
        f"{name}({', '.join(f'{s!r}'.replace(chr(39), chr(34)) for s in signals)})",
        inputs=dict(zip(signals, args, strict=True)),
    )
    assert same_float(literal, expected), literal
    assert same_float(runtime, expected), runtime


def test_math_functions_take_ints():
    assert value("sqrt(16)") == 4.0
    assert value("pow(i, 2)", "int i = 3;") == 9.0
    assert value("fmod(i, 4)", "int i = -7;") == -3.0


def test_nan_and_inf_propagate_through_expressions():
    decls = "real n = 0.0 / 0.0, big = 1e999;"
    assert math.isnan(value("sqrt(-1.0) * 0.0 + 1.0"))
    assert math.isnan(value("n * 0.0 + 1.0", decls))
    assert math.isnan(value("sin(big) + cos(n)", decls))
    assert value("exp(big) - log(0.0)", decls) == INF
    assert value("1.0 / big", decls) == 0.0
    assert value("atan(big) * 2.0", decls) == math.pi


@pytest.mark.parametrize(
    ("expr", "expected", "is_int"),
    [
        ("abs(-3)", 3, True), ("abs(3)", 3, True), ("abs(-2.5)", 2.5, False),
        ("abs(-0.0)", 0.0, False), ("abs(-2147483647 - 1)", INT_MIN, True),
        ("min(3, -2)", -2, True), ("max(3, -2)", 3, True), ("min(1.5, 2)", 1.5, False),
        ("max(1.5, 2)", 2.0, False), ("min(-1e999, 0.0)", -INF, False),
        ("sign(-2.5)", -1.0, False), ("sign(0.0)", 0.0, False), ("sign(1e-300)", 1.0, False),
        ("sign(7)", 1, True), ("sign(-7)", -1, True), ("sign(0)", 0, True),
        ("clamp(5, 0, 3)", 3, True), ("clamp(-5, 0, 3)", 0, True), ("clamp(2, 0, 3)", 2, True),
        ("clamp(-1.5, -1.0, 1.0)", -1.0, False), ("clamp(0.25, -1, 1)", 0.25, False),
        ("clamp(2, 0.5, 1.5)", 1.5, False),
    ],
)
def test_abs_min_max_sign_clamp(expr, expected, is_int):
    if is_int:
        assert int_value(expr) == expected
    else:
        assert same_float(value(expr), expected)


@pytest.mark.parametrize(
    ("expr", "decls", "expected", "is_int"),
    [
        ("abs(x)", "int x = -3;", 3, True), ("abs(r)", "real r = -2.5;", 2.5, False),
        ("abs(m)", "int m = -2147483647 - 1;", INT_MIN, True),
        ("min(x, y)", "int x = 3, y = -2;", -2, True), ("max(x, y)", "int x = 3, y = -2;", 3, True),
        ("min(r, x)", "real r = 1.5; int x = 2;", 1.5, False),
        ("max(r, x)", "real r = 1.5; int x = 2;", 2.0, False),
        ("sign(r)", "real r = -2.5;", -1.0, False), ("sign(r)", "real r = 0.0;", 0.0, False),
        ("sign(x)", "int x = 7;", 1, True), ("sign(x)", "int x = -7;", -1, True),
        ("sign(x)", "int x = 0;", 0, True),
        ("clamp(x, lo, hi)", "int x = 5, lo = 0, hi = 3;", 3, True),
        ("clamp(x, lo, hi)", "int x = -5, lo = 0, hi = 3;", 0, True),
        ("clamp(x, lo, hi)", "int x = 2, lo = 0, hi = 3;", 2, True),
        ("clamp(r, -1.0, 1.0)", "real r = -1.5;", -1.0, False),
        ("clamp(r, lo, hi)", "real r = 0.25; int lo = -1, hi = 1;", 0.25, False),
        ("clamp(x, r, 1.5)", "int x = 2; real r = 0.5;", 1.5, False),
    ],
)
def test_abs_min_max_sign_clamp_at_run_time(expr, decls, expected, is_int):
    if is_int:
        assert int_value(expr, decls) == expected
    else:
        assert same_float(value(expr, decls), expected)


def test_system_rate_dt_pi_e():
    src = 'int r; r = SystemRate(); "r" = real(r); "dt" = dt(); "pi" = Pi(); "e" = e();'
    result = compiled(src, rate=500)
    assert not result.bag.items  # SystemRate() is an int
    assert last(src, rate=500) == {"r": 500.0, "dt": 0.002, "pi": math.pi, "e": math.e}
    assert last(src, rate=2048)["dt"] == 1 / 2048


# ------------------------------------------------------------------ array built-ins
@pytest.mark.parametrize("size", [1, 4, 12])
def test_shift_enters_at_zero_and_drops_the_oldest(size):
    outs = " ".join(f'"h{i}" = h[{i}];' for i in range(size))
    src = f'real h[{size}]; shift(h, "x"); {outs}'
    xs = [float(k + 1) for k in range(size + 3)]
    rows = run(src, len(xs), inputs={"x": xs})
    for k, row in enumerate(rows):
        expected = [xs[k - i] if k - i >= 0 else 0.0 for i in range(size)]
        assert [row[f"h{i}"] for i in range(size)] == expected


@pytest.mark.parametrize("size", [3, 12])
def test_shift_evaluates_its_argument_before_shifting(size):
    # shift(h, h[1]) enters the old h[1], as a C call evaluates its argument first
    init = ", ".join(f"{i + 1}.0" for i in range(size))
    outs = " ".join(f'"h{i}" = h[{i}];' for i in range(size))
    src = f"real h[{size}] = {{{init}}}; shift(h, h[1]); {outs}"
    row = last(src)
    assert [row[f"h{i}"] for i in range(size)] == [2.0, *[float(i + 1) for i in range(size - 1)]]


def test_shift_of_an_int_array():
    src = 'int c[3]; shift(c, 5); shift(c, c[0] + 1); "a" = real(c[0]); "b" = real(c[1]);'
    assert run(src, 2) == [{"a": 6.0, "b": 5.0}, {"a": 6.0, "b": 5.0}]


@pytest.mark.parametrize("size", [5, 20, 40])
def test_avg_and_sum(size):
    src = f"""
    real h[{size}]; int n = 3, m = {size};
    shift(h, "x");
    "avg3" = avg(h, 3); "avgall" = avg(h, {size}); "sum2" = sum(h, 2); "sum0" = sum(h, 0);
    "avgn" = avg(h, n); "sumn" = sum(h, m); "sumall" = sum(h, {size});
    """
    xs = [float(k) for k in range(1, size + 3)]
    rows = run(src, len(xs), inputs={"x": xs})
    for k, row in enumerate(rows):
        h = [xs[k - i] if k - i >= 0 else 0.0 for i in range(size)]
        assert row["avg3"] == sum(h[:3]) / 3
        assert row["avgn"] == sum(h[:3]) / 3
        assert row["avgall"] == sum(h) / size
        assert row["sum2"] == h[0] + h[1]
        assert row["sum0"] == 0.0
        assert row["sumn"] == sum(h)
        assert row["sumall"] == sum(h)


def test_avg_and_sum_of_int_arrays():
    src = 'int c[4] = {1, 2, 4, 8}; int n = 3; "a" = avg(c, 2); "s" = sum(c, n);'
    assert last(src) == {"a": 1.5, "s": 7.0}


def test_avg_and_sum_of_a_parameter_array():
    src = """
    // @param b = [1, 2, 4, 8]
    int n = 3;
    "a" = avg(b, 2); "s" = sum(b, 4); "an" = avg(b, n); "sn" = sum(b, n); "b2" = b[2];
    "bi" = b[n];
    """
    assert last(src) == {"a": 1.5, "s": 15.0, "an": 7 / 3, "sn": 7.0, "b2": 4.0, "bi": 8.0}
    assert last(src, params={"b": [2, 2, 2, 2]})["sn"] == 6.0


# ------------------------------------------------------------------ stateful built-ins
def test_deriv_of_a_ramp():
    rate = 1024
    src = '"d" = deriv(2.0 * "Time" + 3.0); "e" = deriv("x");'
    rows = run(src, 6, rate=rate, inputs={"x": [0.0, 1.0, 3.0, 6.0, 6.0, 5.0]})
    assert [r["d"] for r in rows] == [0.0] + [2.0] * 5
    assert [r["e"] for r in rows] == [0.0, 1024.0, 2048.0, 3072.0, 0.0, -1024.0]


def test_deriv_has_one_state_per_call_site():
    # the second site is evaluated on even ticks only, so it differences x over two ticks
    src = """
    "a" = deriv("x");
    if ("System Tick Count" - 2.0 * floor("System Tick Count" / 2.0) == 0.0) "b" = deriv("x");
    "c" = deriv("x");
    """
    rows = run(src, 6, rate=1000, inputs={"x": [0.0, 1.0, 2.0, 3.0, 4.0, 5.0]})
    assert [r["a"] for r in rows] == [0.0, 1000.0, 1000.0, 1000.0, 1000.0, 1000.0]
    assert [r["c"] for r in rows] == [0.0, 1000.0, 1000.0, 1000.0, 1000.0, 1000.0]
    assert [r["b"] for r in rows] == [0.0, 0.0, 2000.0, 2000.0, 2000.0, 2000.0]


def test_stateful_call_on_the_right_of_and_or_is_short_circuited():
    gate = [1, 1, 1, 0, 0, 0, 1, 1]
    src = """
    int g; g = "g" > 0.5;
    "and" = real(g && (deriv("x") > 2000.0));
    "or" = real(!g || (deriv("x") > 2000.0));
    """
    rows = run(src, 8, rate=1024, inputs={"g": gate, "x": [float(k) for k in range(8)]})
    # the site only sees ticks 0-2 and 6-7: at tick 6 it differences x over four ticks
    assert [r["and"] for r in rows] == [0, 0, 0, 0, 0, 0, 1, 0]
    assert [r["or"] for r in rows] == [0, 0, 0, 1, 1, 1, 1, 0]


def test_stateful_call_in_a_ternary_branch_runs_only_when_taken():
    src = '"o" = "g" > 0.5 ? deriv("x") : -1.0; "p" = "g" > 0.5 ? -1.0 : integ(1.0);'
    rows = run(src, 8, rate=1024, inputs={"g": [1, 1, 1, 0, 0, 0, 1, 1],
                                          "x": [float(k) for k in range(8)]})
    assert [r["o"] for r in rows] == [0.0, 1024.0, 1024.0, -1.0, -1.0, -1.0, 4096.0, 1024.0]
    assert [r["p"] for r in rows] == [-1.0, -1.0, -1.0, 0.0, 1 / 1024, 2 / 1024, -1.0, -1.0]


def test_stateful_call_in_a_loop_condition_runs_every_iteration():
    src = 'int n; n = 0; while (delay(1.0, 3) < 0.5 && n < 10) n += 1; "n" = real(n);'
    # the delay site sees 1.0 once per iteration: it gives 0, 0, 0, then 1
    assert series(src, "n", 2) == [3.0, 0.0]


def test_integ_of_a_constant_and_of_a_ramp():
    rate = 1024
    src = '"c" = integ(3.0); "r" = integ("System Tick Count");'
    rows = run(src, 10, rate=rate)
    assert [r["c"] for r in rows] == [3.0 * k / rate for k in range(10)]
    # trapezoids of x_k = k: sum over j = 1..k of (2j - 1) / 2 = k^2 / 2
    assert [r["r"] for r in rows] == [k * k / 2 / rate for k in range(10)]


def test_lowpass_step_response():
    rate, fc = 1000, 20.0
    beta = math.exp(-2.0 * math.pi * fc / rate)
    src = '"y" = lowpass(1.0, 20.0); "z" = lowpass("x", "f"); "w" = lowpass("x", fcut);'
    src = "// @param fcut = 20.0\n" + src
    rows = run(src, 50, rate=rate, inputs={"x": 1.0, "f": fc})
    for k, row in enumerate(rows):
        expected = 1.0 - beta ** (k + 1)
        assert row["y"] == pytest.approx(expected, rel=1e-12, abs=1e-15)
        assert row["z"] == pytest.approx(expected, rel=1e-12, abs=1e-15)
        assert row["w"] == pytest.approx(expected, rel=1e-12, abs=1e-15)


def test_highpass_step_response():
    rate, fc = 1000, 20.0
    beta = math.exp(-2.0 * math.pi * fc / rate)
    src = '"y" = highpass(1.0, 20.0); "z" = highpass("x", "f");'
    rows = run(src, 50, rate=rate, inputs={"x": 1.0, "f": fc})
    for k, row in enumerate(rows):
        assert row["y"] == pytest.approx(beta ** (k + 1), rel=1e-12)
        assert row["z"] == pytest.approx(beta ** (k + 1), rel=1e-12)


def test_highpass_is_input_minus_lowpass():
    xs = [math.sin(0.3 * k) + 0.1 * k for k in range(40)]
    src = '"h" = highpass("x", 35.0); "d" = "x" - lowpass("x", 35.0);'
    for row in run(src, 40, rate=500, inputs={"x": xs}):
        assert row["h"] == pytest.approx(row["d"], abs=1e-12)


def test_delay():
    src = '"d" = delay("x", 3); "z" = delay("x", 0); "one" = delay("x", 1);'
    xs = [float(k + 1) for k in range(8)]
    rows = run(src, 8, inputs={"x": xs})
    assert [r["d"] for r in rows] == [0.0, 0.0, 0.0, 1.0, 2.0, 3.0, 4.0, 5.0]
    assert [r["one"] for r in rows] == [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]
    assert [r["z"] for r in rows] == xs


def test_delay_length_from_a_parameter():
    src = '// @param n = 2\n"d" = delay("x", n);'
    rows = run(src, 5, inputs={"x": [1.0, 2.0, 3.0, 4.0, 5.0]})
    assert [r["d"] for r in rows] == [0.0, 0.0, 1.0, 2.0, 3.0]


def test_ratelimit_ramp():
    rate = 1024
    # 256 units/s at 1024 Hz: at most 0.25 per tick, starting from 0
    src = '"y" = ratelimit("x", 256.0); "z" = ratelimit("x", "r");'
    xs = [2.0] * 10 + [-1.0] * 16 + [0.1]
    rows = run(src, len(xs), rate=rate, inputs={"x": xs, "r": -256.0})
    expected, y = [], 0.0
    for x in xs:
        y = min(y + 0.25, x) if x > y else max(y - 0.25, x)
        expected.append(y)
    assert [r["y"] for r in rows] == expected
    assert [r["z"] for r in rows] == expected
    assert expected[:9] == [0.25 * (k + 1) for k in range(8)] + [2.0]


def test_deadband_is_backlash():
    src = '"y" = deadband("x", 1.0); "z" = deadband("x", "w");'
    xs = [0.0, 0.25, 0.75, 1.0, 0.75, 0.25, 0.0, -0.25, -1.0, 0.0]
    rows = run(src, len(xs), inputs={"x": xs, "w": 1.0})
    expected = [0.0, 0.0, 0.25, 0.5, 0.5, 0.5, 0.5, 0.25, -0.5, -0.5]
    assert [r["y"] for r in rows] == expected
    assert [r["z"] for r in rows] == expected


def iir(b: list[float], a: list[float], xs: list[float]) -> list[float]:
    """Direct form I, written out: a0 y[k] = sum b[i] x[k-i] - sum a[j] y[k-j]."""
    ys: list[float] = []
    for k in range(len(xs)):
        acc = sum(b[i] * xs[k - i] for i in range(len(b)) if k - i >= 0)
        acc -= sum(a[j] * ys[k - j] for j in range(1, len(a)) if k - j >= 0)
        ys.append(acc / a[0])
    return ys


def test_filter_impulse_response_first_order():
    src = '// @param b = [0.5, 0.25]\n// @param a = [1, -0.5]\n"y" = filter("x", b, a);'
    xs = [1.0] + [0.0] * 7
    ys = series(src, "y", 8, inputs={"x": xs})
    assert ys == [0.5, 0.5, 0.25, 0.125, 0.0625, 0.03125, 0.015625, 0.0078125]


@pytest.mark.parametrize(
    ("b", "a"),
    [
        ([0.2, 0.3, 0.1], [1.0, -0.6, 0.25]),
        ([1.0, 0.5], [2.0, -1.0]),                  # a[0] normalises
        ([0.25, 0.25, 0.25, 0.25], [1.0]),           # FIR
        ([0.1], [1.0, -0.5, 0.1, -0.02]),            # all-pole, more a than b
        ([0.5, 0.0, -0.5], [4.0, 0.0, 1.0]),
    ],
)
def test_filter_against_a_hand_written_iir(b, a):
    xs = [1.0] + [0.0] * 9 + [1.0] * 10 + [math.sin(k) for k in range(10)]
    expected = iir(b, a, xs)
    blit = ", ".join(repr(v) for v in b)
    alit = ", ".join(repr(v) for v in a)
    params = f"// @param b = [{blit}]\n// @param a = [{alit}]\n"
    locals_ = f"real lb[{len(b)}] = {{{blit}}}; real la[{len(a)}] = {{{alit}}};\n"
    src = params + locals_ + '"p" = filter("x", b, a); "l" = filter("x", lb, la);'
    src += ' "m" = filter("x", lb, a);'
    rows = run(src, len(xs), inputs={"x": xs})
    for k, row in enumerate(rows):
        for name in ("p", "l", "m"):
            assert row[name] == pytest.approx(expected[k], rel=1e-12, abs=1e-14), (name, k)


def test_filter_coefficients_from_the_command_line_params():
    src = '// @param b = [1]\n// @param a = [1]\n"y" = filter("x", b, a);'
    xs = [1.0, 0.0, 0.0, 0.0]
    assert series(src, "y", 4, inputs={"x": xs}, params={"b": [0.5], "a": [1.0, -0.5]}) == (
        [0.5, 0.25, 0.125, 0.0625]
    )


def test_noise_statistics():
    n = 100_000
    src = '"n" = noise(2.0);'
    xs = series(src, "n", n, seed=7)
    mean = statistics.fmean(xs)
    std = statistics.pstdev(xs)
    assert abs(mean) < 4 * 2.0 / math.sqrt(n)
    assert abs(std - 2.0) < 0.02 * 2.0
    # roughly Gaussian: about 68.3 % within one sigma, 95.4 % within two
    within1 = sum(abs(x) < 2.0 for x in xs) / n
    within2 = sum(abs(x) < 4.0 for x in xs) / n
    assert abs(within1 - 0.6827) < 0.01
    assert abs(within2 - 0.9545) < 0.005


def test_noise_is_deterministic_for_a_seed_and_differs_between_seeds():
    src = '"n" = noise(1.0); "m" = noise("s");'
    a = series(src, "n", 5000, seed=3, inputs={"s": 1.0})
    b = series(src, "n", 5000, seed=3, inputs={"s": 1.0})
    c = series(src, "n", 5000, seed=4, inputs={"s": 1.0})
    assert a == b
    assert a != c
    assert sum(x == y for x, y in zip(a, c, strict=True)) == 0


def test_noise_sites_are_independent():
    n = 100_000
    rows = run('"a" = noise(1.0); "b" = noise(1.0); "c" = noise(0.0);', n, seed=11)
    a = [r["a"] for r in rows]
    b = [r["b"] for r in rows]
    assert a != b
    ma, mb = statistics.fmean(a), statistics.fmean(b)
    cov = sum((x - ma) * (y - mb) for x, y in zip(a, b, strict=True)) / n
    corr = cov / (statistics.pstdev(a) * statistics.pstdev(b))
    assert abs(corr) < 0.02
    assert all(r["c"] == 0.0 for r in rows)


def test_noise_sigma_scales():
    xs = series('"n" = noise(0.5);', "n", 20_000, seed=1)
    ys = series('"n" = noise(1.0);', "n", 20_000, seed=1)
    assert [2.0 * x for x in xs] == ys  # same stream, scaled


@pytest.mark.parametrize(
    ("x", "lsb", "expected"),
    [
        (2.5, 1.0, 2.0), (3.5, 1.0, 4.0), (-2.5, 1.0, -2.0), (-3.5, 1.0, -4.0),
        (0.75, 0.5, 1.0), (0.25, 0.5, 0.0), (1.25, 0.5, 1.0), (2.6, 1.0, 3.0),
        (-0.4, 1.0, 0.0), (7.0, 2.0, 8.0), (5.0, 2.0, 4.0), (1.26, 0.25, 1.25),
        (10.0, 4.0, 8.0), (14.0, 4.0, 16.0), (3.0, 0.0, 3.0), (INF, 1.0, INF),
    ],
)
def test_quantize_nearest_ties_to_even(x, lsb, expected):
    folded = value(f"quantize({rlit(x)}, {rlit(lsb)})")
    const_lsb = value(f'quantize("x", {rlit(lsb)})', inputs={"x": x})
    runtime = value('quantize("x", "q")', inputs={"x": x, "q": lsb})
    assert folded == expected
    assert const_lsb == expected
    assert runtime == expected


def test_stateful_builtins_reset_at_load():
    result = compiled('"d" = delay("x", 1); "i" = integ(1.0); "l" = lowpass(1.0, 10.0);')
    from vcontroller.calc.program import CalcProgram

    first = CalcProgram(result.unit, 1024, inputs={"x": 5.0}).run(3)
    again = CalcProgram(result.unit, 1024, inputs={"x": 5.0}).run(3)
    assert first == again
    assert first[0][1:] == (0.0, 0.0, 1.0 - math.exp(-2.0 * math.pi * 10.0 / 1024))
