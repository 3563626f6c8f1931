"""Compile-time diagnostics: GCC-style FILE:LINE:COL messages for every problem, never a crash."""

from __future__ import annotations

import re

import pytest
from calc_helpers import vcontroller

from vcontroller.calc import compile_file, compile_source
from vcontroller.cli import main


def diags(src: str, **kw) -> list[tuple[str, int, int, str]]:
    """(severity, line, col, message) of every diagnostic, in source order."""
    result = compile_source(src, "t.calc", **kw)
    if result.bag.has_errors():
        assert result.unit is None and not result.ok
    return [(d.severity, d.span.line, d.span.col, d.message) for d in result.bag.sorted()]


def errors(src: str, **kw) -> list[tuple[int, int, str]]:
    return [(line, col, msg) for sev, line, col, msg in diags(src, **kw) if sev == "error"]


def one_error(src: str, **kw) -> tuple[int, int, str]:
    found = errors(src, **kw)
    assert len(found) == 1, found
    return found[0]


# ------------------------------------------------------------------ semantic errors
@pytest.mark.parametrize(
    ("src", "line", "col", "words"),
    [
        ('"o" = 1.0;\n"p" = foo(1.0);', 2, 7, "unknown function 'foo'"),
        ('"o" = fabss(1.0);', 1, 7, "did you mean 'fabs'"),
        ('real x;\n  x = sqrt(1.0, 2.0);', 2, 7, "sqrt() takes 1 argument (2 given)"),
        ('"o" = pow(1.0);', 1, 7, "pow() takes 2 arguments (1 given)"),
        ('"o" = Pi(1);', 1, 7, "Pi() takes 0 arguments (1 given)"),
        ('"o" = clamp(1.0, 2.0);', 1, 7, "clamp() takes 3 arguments (2 given)"),
        ('"o" = lowpass("x");', 1, 7, "lowpass() takes 2 arguments"),
        ('"o" = avg(g, 2);', 1, 11, "undeclared array 'g'"),
        ('"o" = g[1];', 1, 7, "undeclared array 'g'"),
        ("g[0] = 1.0;", 1, 1, "undeclared array 'g'"),
        ('real x;\nshift(x, 1.0);', 2, 7, "'x' is not an array"),
        ("int n = 3;\nreal k[n];", 2, 8, "'n' is not a constant"),
        ('real k["x"];', 1, 8, "not a constant"),
        ("real k[2.5];", 1, 8, "array size must be a constant integer"),
        ("real k[0];", 1, 8, "array size must be between 1 and"),
        ("// @param gain = 2.0\ngain = 1.0;", 2, 1,
         "cannot assign to calculation parameter 'gain'"),
        ('// @param gain = 2.0\n "gain" += 1.0;', 2, 2,
         "cannot assign to calculation parameter 'gain'"),
        ("// @param b = [1, 2]\nb[0] = 1.0;", 2, 1, "cannot modify calculation parameter 'b'"),
        ('"Time" = 1.0;', 1, 1, 'cannot assign built-in signal "Time"'),
        ('"System Tick Count" = 1.0;', 1, 1, "cannot assign built-in signal"),
        ("real h[3];\nh = 1.0;", 2, 1, "cannot assign array 'h' as a whole"),
        ('real h[3];\n"o" = h;', 2, 7, "array 'h' needs an index"),
        ('real h[3];\n"o" = h[3];', 2, 9, "index 3 is out of bounds for 'h' (size 3)"),
        ('real h[3];\n"o" = h[-1];', 2, 9, "out of bounds"),
        ('real h[3];\n"o" = h[1.0];', 2, 9, "array index must be an int"),
        ('"o" = 5 % 2.0;', 1, 9, "operands of '%' must be ints"),
        ('"o" = 1.0 << 2;', 1, 11, "operands of '<<' must be ints"),
        ('"o" = 1 & 2.0;', 1, 9, "operands of '&' must be ints"),
        ('"o" = ~1.5;', 1, 8, "operand of '~' must be an int"),
        ("real a;\nreal a;", 2, 6, "'a' is already declared in this block (line 1)"),
        ("break;", 1, 1, "'break' outside a loop"),
        ("if (1) { continue; }", 1, 10, "'continue' outside a loop"),
        ("int e[3] = {1, 2, 3, 4};", 1, 22, "too many initializers for 'e[3]'"),
        ("int e = {1};", 1, 5, "is not an array"),
        ("int e[2] = 1;", 1, 12, "needs a {...} initializer"),
        ('int k = "x";', 1, 9, "an initializer must be a constant"),
        ('real k = deriv(1.0);', 1, 10, "an initializer must be a constant"),
        ('real h[2];\n"o" = shift(h, 1.0);', 2, 7, "shift() does not return a value"),
        ('"o" = delay("x", "n");', 1, 18, "must be a constant"),
        ('"o" = delay("x", -1);', 1, 18, "must be between 0 and"),
        ('"o" = delay("x", 1.5);', 1, 18, "must be a whole number"),
        ('real h[4];\n"o" = avg(h, 5);', 2, 14, "n = 5 is outside 1..4"),
        ('real h[4];\n"o" = avg(h, 0);', 2, 14, "n = 0 is outside 1..4"),
        ('real h[4];\n"o" = sum(h, 1.0);', 2, 14, "n must be an int"),
        ('// @param b = [1]\n// @param a = [0, 1]\n"o" = filter("x", b, a);', 3, 22,
         "a[0] must not be zero"),
        ('"o" = "";', 1, 7, "empty quoted name"),
        ('"o" = 2147483648;', 1, 7, "integer constant 2147483648 is too large for int"),
        ('"o" = real(0x100000000);', 1, 12, "hex constant 0x100000000 does not fit"),
        ("int for;", 1, 5, "'for' is a reserved word"),
        ("real x; x = while;", 1, 13, "'while' is a reserved word"),
        ("for (int i = 0; i < 3; i += 1) ;", 1, 6, "a declaration is not allowed in a for"),
        ("// @param 3x = 1\n", 1, 4, "malformed @param"),
        ("// @param g = 1\n// @param g = 2\n", 2, 4, "@param g is documented twice"),
    ],
)
def test_error_kind_and_position(src, line, col, words):
    found = errors(src)
    assert found, f"no error for {src!r}"
    assert (found[0][0], found[0][1]) == (line, col), found
    assert words in found[0][2], found


def test_array_parameter_used_as_scalar_and_scalar_as_array():
    assert one_error('// @param b = [1, 2]\n"o" = b;')[:2] == (2, 7)
    assert "is an array; index it" in one_error('// @param b = [1, 2]\n"o" = b;')[2]


def test_unknown_parameter_value_is_an_error_with_strict_params():
    found = errors("// @param g = 1\n\"o\" = g;", params={"h": 2.0})
    assert found == [(1, 1, "the script has no calculation parameter 'h' (it documents: g)")]
    assert errors("// @param g = 1\n\"o\" = g;", params={"h": 2.0}, strict_params=False) == []


def test_unknown_and_read_only_signals_with_a_known_signal_table():
    src = '"Out" = "Force" + "Forse";\n"In" = 1.0;'
    found = errors(src, signals={"Force", "Out", "In"}, writable={"Out"})
    assert found[0][:2] == (1, 19) and 'unknown signal "Forse"' in found[0][2]
    assert "did you mean 'Force'" in found[0][2]
    assert found[1][:2] == (2, 1) and 'cannot assign signal "In"' in found[1][2]


def test_several_errors_in_one_file_are_all_reported():
    src = "\n".join(
        [
            "real h[2];",                 # 1
            '"a" = foo(1.0);',            # 2 unknown function
            '"b" = sqrt(1.0, 2.0);',      # 3 argument count
            '"c" = g[0];',                # 4 undeclared array
            "int n = 2; real k[n];",      # 5 non-constant size
            "// @param p = 1.0",          # 6
            "p = 2.0;",                   # 7 parameter
            '"d" = 1.0 $ 2.0;',           # 8 stray character
            '"e" = 2.0',                  # 9 missing ';'
            '"f" = 3.0;',                 # 10
            '"g" = h[5];',                # 11 out of bounds
        ]
    )
    found = errors(src)
    assert [(line, col) for line, col, _ in found] == [
        (2, 7), (3, 7), (4, 7), (5, 19), (7, 1), (8, 11), (9, 10), (11, 9)
    ]


def test_errors_inside_loop_bodies_branches_and_ternaries_are_found():
    src = """int i;
for (i = 0; i < bar(2); i += 1) {
    if (i) "a" = nope(1.0); else "a" = 2.0 % 1;
}
while (zap()) ;
"b" = 1 ? qq(1) : rr(2);
"""
    found = [(line, col) for line, col, _ in errors(src)]
    assert found == [(2, 17), (3, 18), (3, 44), (5, 8), (6, 11), (6, 19)]


# ------------------------------------------------------------------ warnings
def test_implicit_int_to_real_is_a_warning_with_exit_0(tmp_path):
    src = 'int n = 2;\nreal r;\nr = n;\n"o" = n + 1;\n"p" = real(n);\n'
    found = diags(src)
    assert found == [
        ("warning", 3, 5, "implicit conversion from int to real in assignment to 'r'"),
        ("warning", 4, 7, 'implicit conversion from int to real in assignment to "o"'),
    ]
    assert compile_source(src).ok
    path = tmp_path / "w.calc"
    path.write_text(src)
    proc = vcontroller("check", str(path))
    assert proc.returncode == 0
    out = proc.stdout.decode()
    assert f"{path}:3:5: warning: implicit conversion from int to real" in out
    assert "1 file checked: 0 errors, 2 warnings" in out


def test_other_implicit_conversions_warn():
    assert [d[:3] for d in diags("int i;\ni = 2.5;")] == [("warning", 2, 5)]
    assert [d[:3] for d in diags("real h[2] = {1, 2.0};")] == [("warning", 1, 14)]
    assert [d[:3] for d in diags("int c[2];\nshift(c, 1.5);")] == [("warning", 2, 10)]


def test_clean_script_has_no_diagnostics():
    assert diags('real x = 1.0;\n"o" = x * 2.0;') == []


# ------------------------------------------------------------------ syntax errors
@pytest.mark.parametrize(
    ("src", "expected"),
    [
        ('"a" = 1.0\n"b" = 2.0;', [(1, 10, "expected ';' before '\"b\"'")]),
        ("real a\nreal b;", [(1, 7, "expected ';' before 'real'")]),
        ("int x; x = 1", [(1, 13, "expected ';' at end of file")]),
        ("if (1) {\n  \"a\" = 1.0;\n", [(1, 8, "this '{' is not closed by '}'")]),
        ('"a" = 1.0;\n}', [(2, 1, "unexpected '}' without a matching '{'")]),
        ('"a" = 1.0;\nelse "b" = 2.0;', [(2, 1, "'else' without a matching 'if'")]),
        ('"a" = 1.0 $ 2.0;', [(1, 11, "unexpected character '$'")]),
        ('"a" = 1.0;\n  #x', [(2, 3, "unexpected character '#'")]),
        ('"a" = 1.0;\n"b" = 2.0 \u00b5;', [(2, 11, "unexpected character")]),
        ('"a" = 1.0; /* never\n closed\n', [(1, 12, "unterminated comment")]),
        ('"a = 1.0;\n"b" = 2.0;', [(1, 1, "unterminated quoted name")]),
        ('"a" = (1.0;', [(1, 11, "expected ')'")]),
        ('"a" = 1.0);', [(1, 10, "unexpected ')'")]),
        ('"a" = sin(1.0;', [(1, 14, "expected ')' or ','")]),
        ('"a" = 1.0 +* 3.0;', [(1, 12, "unexpected '*'; expected an expression")]),
        ('"a" = 1.0 e;', [(1, 11, "unexpected 'e'; expected an operator or ';'")]),
        ("if (a > 1.0 { }", [(1, 13, "expected an operator or ')'")]),
        ("real a b;", [(1, 8, "unexpected 'b'")]),
        ("if (1) else ;", [(1, 8, "'else' without a matching 'if'")]),
    ],
)
def test_syntax_error_positions(src, expected):
    found = errors(src)
    assert [(line, col) for line, col, _ in found] == [(e[0], e[1]) for e in expected], found
    for (_, _, msg), (_, _, words) in zip(found, expected, strict=True):
        assert words in msg


def test_syntax_errors_do_not_hide_later_errors():
    src = '"a" = 1.0 $;\n"b" = (2.0;\n"c" = 3.0\n"d" = foo(1);\n"e" = 1.0;'
    found = errors(src)
    assert [(line, col) for line, col, _ in found] == [(1, 11), (2, 11), (3, 10), (4, 7)]


def test_stray_characters_each_cost_one_diagnostic():
    found = errors('"a" = 1.0 @ 2;\n"b" = 2.0;\n"c" = 3 ` 4;\n"d" = \\;')
    assert [(line, col) for line, col, _ in found] == [(1, 11), (3, 9), (4, 7)]


def test_quoted_name_containing_comment_and_brace_characters_is_fine():
    assert diags('"a // b" = 1.0;\n"c /* d" = "{ e }";') == []
    assert diags('"for (int x" = 1.0;\n"y" = "while (real";') == []
    assert errors('"n" = 1.0; for (int i = 0; i < 3; i += 1) ;')[0][:2] == (1, 17)


# ------------------------------------------------------------------ files
def test_binary_file_with_nul(tmp_path):
    path = tmp_path / "bin.calc"
    path.write_bytes(b'"a" = 1.0;\n"b" = \x002.0;\n')
    result = compile_file(path)
    assert not result.ok
    [d] = result.bag.items
    assert (d.severity, d.span.line, d.span.col) == ("error", 2, 7)
    assert "binary" in d.message


def test_non_utf8_file(tmp_path):
    path = tmp_path / "latin1.calc"
    path.write_bytes('"a" = 1.0;\n"\u00b5" = 2.0;\n'.encode("latin-1"))
    result = compile_file(path)
    [d] = result.bag.items
    assert (d.span.line, d.span.col) == (2, 2)
    assert "not valid UTF-8" in d.message and "0xb5" in d.message


def test_utf8_in_quoted_names_and_comments_is_fine(tmp_path):
    path = tmp_path / "u.calc"
    path.write_text('// Kraft in kN \u2014 \u00b5m\n"Stra\u00dfe \u00b5" = 1.0;\n', "utf-8")
    result = compile_file(path)
    assert result.ok and not result.bag.items
    assert result.unit.writes == ["Stra\u00dfe \u00b5"]


def test_byte_order_mark_and_crlf_line_ends(tmp_path):
    path = tmp_path / "bom.calc"
    path.write_bytes(b'\xef\xbb\xbf"a" = 1.0;\r\n"b" = foo(2.0);\r\n')
    result = compile_file(path)
    [d] = result.bag.items
    assert (d.span.line, d.span.col) == (2, 7) and "unknown function 'foo'" in d.message
    assert result.bag.render().splitlines()[1] == '    2 | "b" = foo(2.0);'
    path.write_bytes(b'\xef\xbb\xbf"a" = 1.0;\r\n')
    assert compile_file(path).ok


def test_empty_and_comment_only_files_compile(tmp_path):
    for text in ("", "\n\n", "// nothing\n/* at all */\n"):
        result = compile_source(text)
        assert result.ok and not result.bag.items
        assert result.unit.writes == []


def test_missing_file_is_a_diagnostic(tmp_path):
    result = compile_file(tmp_path / "missing.calc")
    [d] = result.bag.items
    assert d.severity == "error" and "cannot read file" in d.message


# ------------------------------------------------------------------ the rendered format
def test_caret_line_format():
    result = compile_source('real x;\n\tx = foo(1.0) + 2.0;\n', "f.calc")
    text = result.bag.render()
    assert text.splitlines() == [
        "f.calc:2:6: error: unknown function 'foo'; did you mean 'floor'?",
        "    2 | \tx = foo(1.0) + 2.0;",
        "      | \t    ^~~",
    ]


def test_caret_spans_the_token():
    text = compile_source('"o" = unknownfn(1);', "f.calc").bag.render()
    lines = text.splitlines()
    assert lines[1] == '    1 | "o" = unknownfn(1);'
    assert lines[2] == "      |       ^~~~~~~~~"
    assert re.match(r"^f\.calc:1:7: error: ", lines[0])


def test_check_prints_every_problem_in_every_file_and_exits_1(tmp_path):
    good = tmp_path / "good.calc"
    good.write_text('"o" = 1.0;\n')
    bad1 = tmp_path / "bad1.calc"
    bad1.write_text('"a" = foo(1);\n"b" = 2.0\n"c" = 3.0;\n')
    bad2 = tmp_path / "bad2.calc"
    bad2.write_bytes(b"\xff\xfe")
    warn = tmp_path / "warn.calc"
    warn.write_text('"o" = 1;\n')
    proc = vcontroller("check", str(good), str(bad1), str(bad2), str(warn), cwd=tmp_path)
    assert proc.returncode == 1
    out = proc.stdout.decode()
    assert "Traceback" not in out + proc.stderr.decode()
    assert f"{bad1}:1:7: error: unknown function 'foo'" in out
    assert f"{bad1}:2:10: error: expected ';' before '\"c\"'" in out
    assert f"{bad2}:1:1: error: file is not valid UTF-8" in out
    assert f"{warn}:1:7: warning: implicit conversion" in out
    assert f"{good}: ok" in out
    assert f"{warn}: ok (1 warning)" in out
    assert "4 files checked: 3 errors, 1 warning" in out
    # the source line and caret follow each located diagnostic
    assert '    1 | "a" = foo(1);\n      |       ^~~' in out


def test_check_exit_codes(tmp_path):
    good = tmp_path / "good.calc"
    good.write_text('"o" = 1.0;\n')
    bad = tmp_path / "bad.calc"
    bad.write_text('"o" = ;\n')
    assert vcontroller("check", str(good)).returncode == 0
    assert vcontroller("check", "-q", str(good)).stdout == b""
    proc = vcontroller("check", str(bad))
    assert proc.returncode == 1
    assert proc.stdout.decode().startswith(f"{bad}:1:7: error: ")
    assert vcontroller("check", str(tmp_path / "nope.calc")).returncode == 1


def test_check_of_the_shipped_scripts_is_clean(capsys):
    from calc_helpers import CALCS

    files = sorted(str(p) for p in CALCS.rglob("*.calc"))
    assert len(files) >= 6
    assert main(["check", *files]) == 0
    out = capsys.readouterr().out
    assert f"{len(files)} files checked: 0 errors, 0 warnings" in out


def test_check_binary_and_empty_files_in_process(tmp_path, capsys):
    empty = tmp_path / "empty.calc"
    empty.write_bytes(b"")
    nul = tmp_path / "nul.calc"
    nul.write_bytes(b"\x00\x01\x02")
    assert main(["check", str(empty)]) == 0
    assert main(["check", str(nul)]) == 1
    out = capsys.readouterr().out
    assert f"{empty}: ok" in out
    assert f"{nul}:1:1: error: file looks binary" in out


# ------------------------------------------------------------------ nesting limits
@pytest.mark.parametrize(
    ("src", "words"),
    [
        ('"o" = ' + "-" * 150 + '"x";', "expression nested too deeply"),
        ('"o" = ' + "fabs(" * 150 + '"x"' + ")" * 150 + ";", "expression nested too deeply"),
        ('"o" = ' + '"x" - (' * 5000 + '"x"' + ")" * 5000 + ";", "nested too deeply"),
        ('if ("x") ' * 100 + '"o" = 1.0;', "statements nested too deeply"),
        ("{" * 3000 + "}" * 3000, "nested too deeply"),
        ("int i; " + "while (i < 1) " * 20 + "i += 1;", "loops nested too deeply"),
    ],
)
def test_too_deep_nesting_is_a_diagnostic(src, words):
    found = errors(src)
    assert found and words in found[0][2]


def test_deep_but_allowed_nesting_compiles_and_runs():
    from calc_helpers import last

    # long operator chains and nested calls stay within Python's limits when generated
    assert last('"o" = ' + " + ".join(['"x"'] * 99) + ";", inputs={"x": 1.0})["o"] == 99.0
    assert last('"o" = ' + "fabs(" * 90 + '"x"' + ")" * 90 + ";", inputs={"x": -2.0})["o"] == 2.0
    src = '"o" = real(' + '"x" > 0.0 && (' * 60 + 'deriv("x") >= 0.0' + ")" * 60 + ");"
    assert last(src, inputs={"x": 1.0})["o"] == 1.0
    assert last('if ("x") ' * 60 + '"o" = 1.0;', inputs={"x": 1.0})["o"] == 1.0
    src = "int i; " + "while (i < 1) " * 12 + 'i += 1; "o" = real(i);'
    assert last(src)["o"] == 1.0


def test_a_writable_signal_not_listed_among_the_signals_is_still_one() -> None:
    """``writable`` names are signals too: a misspelt read beside one is a diagnostic, never a
    KeyError from the code generator."""
    from vcontroller.calc import compile_source

    result = compile_source("Out = Forse;", signals={"Force"}, writable={"Out"})
    assert result.unit is None
    assert any("Forse" in d.message for d in result.bag.items)
    ok = compile_source("Out = Force;", signals={"Force"}, writable={"Out"})
    assert ok.unit is not None
