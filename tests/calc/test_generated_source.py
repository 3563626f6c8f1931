"""The generated Python a maintainer debugs: `calc --dump-source`, linecache, the span table."""

from __future__ import annotations

import linecache
import traceback

from calc_helpers import program, vcontroller

from vcontroller.calc import compile_source
from vcontroller.calc.program import CalcProgram

SCRIPT = """// @param gain = 2.0 - a gain
real h[3];
int n;
shift(h, "Aux Input A");
n += 1;
"Axial Stress" = lowpass(avg(h, 3), 10.0) * gain + deriv("Aux Input A");
if (n > 2) "k" = 1.0 * (1 / (n - 3));
"""


def test_dump_source_compiles_and_names_every_slot_and_signal(tmp_path):
    path = tmp_path / "dump.calc"
    path.write_text(SCRIPT)
    proc = vcontroller("calc", "--dump-source", str(path))
    assert proc.returncode == 0, proc.stderr.decode()
    text = proc.stdout.decode()
    compile(text, "<dump>", "exec")  # the dump is valid Python as printed
    assert "def _run(" in text
    lines = text.splitlines()

    def comment_of(code: str) -> str:
        found = [ln for ln in lines if ln.strip().startswith(code)]
        assert found, code
        return found[0].split("  # ", 1)[1]

    assert comment_of("u0_S0 = _G[") == 'signal "Aux Input A"'
    assert comment_of("u0_S1 = _G[") == 'signal "Axial Stress"'
    assert comment_of("u0_v1 = _S[") == "real h[3]"
    assert comment_of("u0_v2 = _S[") == "int n"
    assert "state of lowpass() at 6:18" in text and "state of deriv() at 6:52" in text
    tick_lines = [ln for ln in lines if "# line 6;" in ln]
    assert any('u0_S1 = signal "Axial Stress"' in ln for ln in tick_lines)


def test_dump_source_takes_inputs_and_parameters_like_a_run(tmp_path):
    path = tmp_path / "p.calc"
    path.write_text('// @param g = 1.0\n"o" = "x" * g;\n')
    proc = vcontroller("calc", "--dump-source", str(path), "--param", "g=4.5", "--input", "x=2")
    assert proc.returncode == 0, proc.stderr.decode()
    text = proc.stdout.decode()
    assert "4.5" in text and "= 2.0" in text
    assert vcontroller("calc", str(path)).returncode == 2  # a run still needs --ticks


def test_a_fault_traceback_shows_the_generated_line_through_linecache():
    prog = program(SCRIPT, filename="fault.calc")
    prog.run(10)
    fault = prog.fault
    assert fault is not None and fault.tick == 2
    assert (fault.span.line, fault.span.col) == (7, 12)
    assert fault.message == "integer division by zero"
    shown = "".join(traceback.format_exception(fault.error))
    assert f'File "{prog.codename}"' in shown
    assert "_idiv(1, " in shown and '# line 7; u0_S2 = signal "k"' in shown
    frames = [f for f in traceback.extract_tb(fault.error.__traceback__)
              if f.filename == prog.codename]
    assert frames and prog.span_table[frames[-1].lineno] == fault.span


def test_each_program_has_its_own_linecache_entry_released_with_it():
    unit = compile_source('"o" = 1.0;\n', "same.calc").unit
    a, b = CalcProgram(unit, 1024), CalcProgram(unit, 1024)
    assert a.codename != b.codename
    assert linecache.getline(a.codename, 1).startswith("def _run(")
    name = a.codename
    del a
    import gc

    gc.collect()
    assert name not in linecache.cache and b.codename in linecache.cache


def test_span_table_of_a_unit_follows_its_placement():
    unit = compile_source('real x;\nx = x + 1.0;\n"o" = x;\n', "t.calc").unit
    table = unit.span_table(first_line=40)
    expected = {40 + k: span for k, (_i, _code, span) in enumerate(unit.lines) if span}
    assert table == expected and {s.line for s in table.values()} == {2, 3}
    assert unit.annotated_source().count("\n") == unit.source().count("\n")


def test_hostile_names_stay_inside_comments():
    evil = "x\r__import__('os').system('echo pwned')\u2028"
    src = f'"o{evil}" = "{evil}" * 2.0;\n'
    result = compile_source(src, "evil.calc")
    assert result.ok, result.bag.render()
    prog = CalcProgram(result.unit, 1024)
    assert "\r" not in prog.annotated_source and "\u2028" not in prog.annotated_source
    compile(prog.annotated_source, "<annotated>", "exec")
    for line in prog.annotated_source.splitlines():
        assert "__import__" not in line.split("#", 1)[0]
