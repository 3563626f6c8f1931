"""The direct parser (calc/fast_parser.py) gives exactly what lark gives.

Large ordinary scripts are read by the direct parser instead of lark (tools/bench_calc.py
measures the gain); these tests hold it to the reference: the same syntax tree, spans
included, and the same diagnostics as lark's parse of every piece (``parse(fast=False)``) and
as a parse of each statement on its own.  No timing here.
"""

from __future__ import annotations

import itertools
from dataclasses import fields

import pytest
from calc_helpers import CALCS

from vcontroller.calc import _default_ident, fast_parser
from vcontroller.calc.compiler import CalcContext, compile_program
from vcontroller.calc.diagnostics import DiagnosticBag, LineIndex, Span
from vcontroller.calc.parser import _prescan, _segments, parse


def dump(node):
    """Every field of a syntax tree as plain data (the nodes compare by identity)."""
    if isinstance(node, list):
        return [dump(n) for n in node]
    if isinstance(node, Span):
        return (node.line, node.col, node.end_line, node.end_col)
    if hasattr(node, "__slots__") and hasattr(node, "span"):
        return (type(node).__name__, *((f.name, dump(getattr(node, f.name)))
                                       for f in fields(node)))
    return node


def both(text: str):
    """(tree, parse diagnostics, generated code, all diagnostics) with the direct parser and
    with lark alone."""
    out = []
    for fast in (True, False):
        bag = DiagnosticBag("t.calc", text)
        tree = parse(text, bag, fast=fast)
        parsed = [(d.severity, d.message, d.span) for d in bag.items]
        lines = None
        if tree is not None:
            ctx = CalcContext(rate=1024, params={}, signals=None, writable=None, prefix="u0_")
            unit = compile_program(tree, bag, ctx, _default_ident("u0_"))
            lines = unit.lines if unit else None
        out.append((dump(tree), parsed, lines, bag.items))
    return out


def big_ordinary(n: int = 1800) -> str:
    """The shape of the benchmark's large script: declarations, then arithmetic."""
    decl = "".join(f"real v{k};\n" for k in range(n))
    body = "".join(f"v{k} = sin(0.5 * {k}.0) + cos(t) * 3.25 - v{(k * 7 + 3) % n} / 3.0;\n"
                   for k in range(n))
    return "real t;\n" + decl + body


# Every construct of grammar.lark, with the spans that are easy to get wrong: parentheses
# (an inlined child lends its parent the outer extent), the ';' of an assignment statement
# at the end of an if or loop, trailing commas, dangling else, casts, quoted names.
DECLARATIONS = """\
real a, b = 2.5, c[4] = {1.0, 2.0, 3.0, 4.0,}, d = (1.0 + 2.0);
int i = 0x7FFFFFFF, j = 0xFFFFFFFF, k = -(3), m[2] = {1, 2};
real e = .5e-3, f = 1.e5, g = 2E-3;
"""
STATEMENTS = """\
a = (b) * (((c[1]))) + -d - +1.0e3 * (i % 7) / 2.0;
a += b; a -= 1.0; a *= (2.0); a /= 3.0;
"Quoted name" = a > b ? a : b < c[0] ? -1.0 : (0.0);
i = (i << 2) >> 1 | j & k ^ ~m[0] || !i && i != 2 == (i <= 3) >= (i < 4) > 5;
b = real(i) + int(a) * abs(-a) + max(a, b) + min((a), b);
if (a > b) a = b; else if (a < c[0]) { b = a; } else ;
if (i) if (j) a = 1.0; else b = 2.0;
while (i < 10) { i += 1; if (i == 5) break; else continue; }
for (;;) break;
for (i = 0; i < 3; i = i + 1) { c[i] = c[i] * 2.0; }
for (i = 0; ; ) { break; }
{ ; ; { } }
"""


def test_big_ordinary_script_is_the_same_tree_and_diagnostics():
    fast, lark_only = both(big_ordinary())
    assert fast == lark_only
    assert len(fast[0][-1][1]) == 3601  # the Program's body: every item is there
    assert fast[2] is not None and not fast[3]


def _constructs() -> str:
    return DECLARATIONS + STATEMENTS * 20


def _tabs_and_crlf() -> str:
    return (DECLARATIONS + STATEMENTS * 20).replace("\n", "\r\n").replace("  ", "\t ")


SHAPES = {"ordinary": lambda: big_ordinary(400), "constructs": _constructs,
          "tabs_and_crlf": _tabs_and_crlf}


@pytest.mark.parametrize("shape", SHAPES)
def test_valid_scripts_are_read_by_the_direct_parser(shape):
    """Every piece of a valid script takes the direct path (no lark parse at all), so the
    comparisons here test it rather than lark against itself."""
    text = SHAPES[shape]()
    bag = DiagnosticBag("t.calc", text)
    where = LineIndex(text)
    clean, _bad = _prescan(text, bag, where)
    clean, cuts = _segments(clean)
    assert len(cuts) > 10
    for lo, hi in itertools.pairwise(cuts):
        fast_parser.parse_piece(clean, lo, hi, *where.line_col(lo))  # no Fallback
    fast, lark_only = both(text)
    assert fast == lark_only
    assert fast[2] is not None


def test_each_statement_parsed_alone_gives_the_same_node():
    text = big_ordinary(300)
    bag = DiagnosticBag("t.calc", text)
    whole = parse(text, bag)
    assert whole is not None and not bag.items
    lines = text.splitlines(keepends=True)
    assert len(whole.body) == len(lines)
    for n in range(0, len(lines), 7):
        alone_text = "\n" * n + lines[n]  # the statement where it is in the file
        alone_bag = DiagnosticBag("t.calc", alone_text)
        alone = parse(alone_text, alone_bag, fast=False)
        assert dump(alone.body) == [dump(whole.body[n])]


def test_every_construct_in_a_large_script():
    text = DECLARATIONS + STATEMENTS * 60
    fast, lark_only = both(text)
    assert fast == lark_only
    assert not [d for d in fast[3] if d.severity == "error"]


def test_the_same_code_is_generated():
    fast, lark_only = both(DECLARATIONS + STATEMENTS * 5 + big_ordinary(200))
    assert fast[2] is not None
    assert fast == lark_only


BROKEN = [
    "a = = 1.0;\n",  # a syntax error
    "real if;\n",  # a reserved word as a name
    "x = while(1);\n",  # a reserved word as a function name
    'real "" = 1.0;\n"" = 2.0;\n',  # an empty quoted name
    "int big = 2147483648;\n",  # an int constant too large
    "int h = 0x1FFFFFFFF;\n",  # a hex constant too large
    "x = 1.0\ny = 2.0;\n",  # a missing ';'
    "if (x) real y;\n",  # a declaration where a statement must be
    "else x = 1;\n",
    "x = 1 $;\n",  # a stray character
    "}\n",
    "for (int i = 0; i < 2; i = i + 1) ;\n",
    "x = (1.0 + ;\n",
    "x = a[1][2];\n",
    "x = f(1)[2];\n",
    "x = 1.5.3;\n",
    "x = a +=b;\n",
    '"q"(1);\n',
    "x = " + "-" * 150 + "1;\n",  # deeper than the direct parser goes
    "x = " + "(" * 120 + "1" + ")" * 120 + ";\n",
    "x = " + " + ".join(["1"] * 150) + ";\n",
    "{" * 120 + "}" * 120 + "\n",
    "x = 1; /* unterminated\n",
]


@pytest.mark.parametrize("bad", BROKEN, ids=range(len(BROKEN)))
def test_large_script_with_a_problem_keeps_its_diagnostics(bad):
    text = big_ordinary(60) + bad + big_ordinary(60).replace("real t;\n", "")
    fast, lark_only = both(text)
    assert fast == lark_only
    assert fast[3]  # the problem is reported (by the parser or the checker)


def test_unterminated_block_at_end_of_a_large_script():
    text = big_ordinary(100) + "while (t < 1.0) {\n  t = t + 1.0;\n"
    fast, lark_only = both(text)
    assert fast == lark_only
    assert any("not closed" in d[1] for d in fast[1])


@pytest.mark.parametrize("path", sorted(CALCS.rglob("*.calc")), ids=lambda p: p.name)
def test_shipped_scripts(path):
    text = path.read_text("utf-8")
    fast, lark_only = both(text * 3)
    assert fast == lark_only
