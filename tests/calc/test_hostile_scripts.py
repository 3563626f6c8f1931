"""Hostile scripts: long pathological text still gets every diagnostic, and state is capped.

Speed is measured by tools/bench_calc.py (``hostile_*`` keys); these tests check only what
the compiler reports for such scripts, built here at full size (about 100 KB).
"""

from __future__ import annotations

import pytest
from calc_helpers import vcontroller

from vcontroller.calc import compile_source
from vcontroller.calc.compiler import MAX_ARRAY, MAX_STATE


def errors(src: str) -> list[tuple[int, int, str]]:
    result = compile_source(src, "h.calc")
    assert not result.ok
    return [(d.span.line, d.span.col, d.message) for d in result.bag.sorted()
            if d.severity == "error"]


def test_many_empty_statements_and_ten_syntax_errors_report_all_ten():
    lines = [";" * 100_000] + ['"o" = = 1.0;'] * 10
    found = errors("\n".join(lines) + "\n")
    assert [(line, col) for line, col, _ in found] == [(k, 7) for k in range(2, 12)]
    assert all(msg == "unexpected '='; expected an expression" for _, _, msg in found)


def test_a_stray_character_on_each_of_thousands_of_lines_costs_one_diagnostic_each():
    src = "".join(f'"o{k}" = {k}.0 $;\n' for k in range(5200))
    assert len(src) > 100_000
    found = errors(src)
    assert len(found) == 5200
    assert found[0] == (1, 12, "unexpected character '$'")
    assert found[-1][:2] == (5200, 18)


def test_mixed_pathologies_inside_a_block_keep_positions_and_later_statements():
    parts = ["{\n", ";" * 50_000, "\n"]
    parts += ['"o" = 1.0 $;\n'] * 2000
    parts += ['"p" = = 2.0;\n'] * 5
    parts += ['"q" = 3.0 +;\n', "}\n", '"r" = fabss(1.0);\n']
    src = "".join(parts)
    found = errors(src)
    stray = [f for f in found if f[2] == "unexpected character '$'"]
    assert len(stray) == 2000 and stray[0][:2] == (3, 11)
    syntax = [f for f in found if f[2].startswith("unexpected '")]
    assert [f[:2] for f in syntax] == [(2003 + k, 7) for k in range(5)] + [(2008, 12)]
    assert syntax[-1][2] == "unexpected ';'; expected an expression"
    # a semantic error after them is still found: the parse went on past the block
    assert found[-1] == (2010, 7, "unknown function 'fabss'; did you mean 'fabs'?")


def test_empty_statements_still_count_where_they_matter():
    # an empty statement as a loop or if body, and a run of them before a stray else
    ok = compile_source('if ("x" > 0.0) ;;;; else "o" = 1.0;\nwhile (0) ;;;\n"p" = 2.0;;;\n',
                        "e.calc")
    assert not ok.ok  # `if (...) ; ;` then `else`: the else has no if
    assert [d.message for d in ok.bag.errors] == ["'else' without a matching 'if'"]
    good = compile_source('if ("x" > 0.0) ; else "o" = 1.0;\nfor (;;) break;;;\n', "g.calc")
    assert good.ok, good.bag.render()


def test_state_within_the_cap_compiles():
    n = MAX_STATE // MAX_ARRAY
    src = "".join(f"real a{k}[{MAX_ARRAY}];\n" for k in range(n - 1))
    src += f"real b[{MAX_ARRAY - 1}];\nreal c;\n"
    result = compile_source(src, "s.calc")
    assert result.ok, result.bag.render()


def test_excess_state_is_one_diagnostic_at_the_declaration_that_crosses_the_cap():
    src = "".join(f"real a{k}[1048576];\n" for k in range(400))
    assert len(src) < 8000
    found = errors(src)
    assert len(found) == 1
    line, col, msg = found[0]
    assert (line, col) == (MAX_STATE // MAX_ARRAY + 1, 6)
    assert f"exceed the limit of {MAX_STATE} per script" in msg


def test_excess_state_from_delay_buffers_and_filters_is_a_diagnostic():
    src = (f'real b[{MAX_ARRAY - 2}];\nreal a[2] = {{1.0, 0.5}};\n'
           + "".join(f'"o{k}" = delay("x", {MAX_ARRAY});\n' for k in range(3)))
    assert [(f[0], f[1]) for f in errors(src)] == [(4, 8)]  # reported once
    head = f"real b1[{MAX_ARRAY}];\nreal b2[{MAX_ARRAY - 2}];\n"
    src = head + 'real h[3] = {1.0, 0.5, 0.25};\n"o" = filter("x", h, h);\n'
    assert [(f[0], f[1]) for f in errors(src)] == [(3, 6)]  # one element too many
    head = f"real b1[{MAX_ARRAY}];\nreal b2[{MAX_ARRAY - 3}];\n"
    src = head + 'real h[3] = {1.0, 0.5, 0.25};\n"o" = filter("x", h, h);\n'
    assert [(f[0], f[1]) for f in errors(src)] == [(4, 7)]  # the filter's two states


@pytest.fixture
def state_hog(tmp_path):
    path = tmp_path / "hog.calc"
    path.write_text("".join(f"real a{k}[1048576];\n" for k in range(400)) + '"o" = 1.0;\n')
    return path


def test_vcontroller_calc_reports_excess_state_with_position_and_exit_1(state_hog):
    proc = vcontroller("calc", str(state_hog), "--ticks", "1")
    err = proc.stderr.decode()
    assert proc.returncode == 1, err
    assert "Traceback" not in err and "MemoryError" not in err
    line = MAX_STATE // MAX_ARRAY + 1
    assert f"{state_hog}:{line}:6: error: the script holds too much state" in err
    assert f"{line:5d} | real a{line - 1}[1048576];\n" in err
    assert "      |      ^" in err
    assert proc.stdout == b""


def test_vcontroller_check_reports_excess_state_with_exit_1(state_hog):
    proc = vcontroller("check", str(state_hog))
    out = proc.stdout.decode()
    assert proc.returncode == 1, out + proc.stderr.decode()
    assert "Traceback" not in out + proc.stderr.decode()
    assert f"{state_hog}:{MAX_STATE // MAX_ARRAY + 1}:6: error: the script holds too much" in out
    assert "1 file checked: 1 error, 0 warnings" in out
