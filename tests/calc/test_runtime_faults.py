"""Run-time faults (793 semantics): they stop the calculation with file, line, column and tick.

Out-of-bounds indexes, an exhausted operation budget, NaN reaching an output signal and int
division by zero are faults; inf and NaN elsewhere simply propagate.
"""

from __future__ import annotations

import math

import pytest
from calc_helpers import compiled, program, run, vcontroller

from vcontroller.calc.program import CalcProgram


def fault_of(src: str, ticks: int = 10, **kw):
    prog = program(src, filename="f.calc", **kw)
    rows = prog.run(ticks)
    assert prog.fault is not None, "expected a run-time fault"
    return prog, rows, prog.fault


def test_index_out_of_bounds_on_read():
    src = 'real a[4];\nint i;\ni = int("System Tick Count");\n"o" = a[i] + 1.0;\n'
    _, rows, fault = fault_of(src)
    assert [r[0] for r in rows] == [0, 1, 2, 3]  # the rows before the fault
    assert (fault.tick, fault.span.line, fault.span.col) == (4, 4, 9)
    assert str(fault) == (
        "f.calc:4:9: run-time fault at tick 4: array index out of bounds for 'a' (size 4)"
    )


def test_index_out_of_bounds_on_write_and_negative():
    src = 'real a[4];\nint i;\ni = 2 - int("System Tick Count");\n  a[i] = 1.0;\n"o" = a[0];\n'
    _, rows, fault = fault_of(src)
    assert len(rows) == 3
    assert (fault.tick, fault.span.line, fault.span.col) == (3, 4, 5)
    assert "array index out of bounds for 'a' (size 4)" in fault.message


def test_index_out_of_bounds_in_compound_assignment_and_shift_size():
    src = 'int h[2];\nint i = 5;\nh[i] += 1;\n"o" = real(h[0]);\n'
    _, rows, fault = fault_of(src)
    assert rows == [] and (fault.tick, fault.span.line, fault.span.col) == (0, 3, 3)


def test_index_in_an_untaken_branch_does_not_fault():
    src = 'real a[2];\nint i = 7;\n"o" = 0 ? a[i] : 1.0;\n"p" = (i < 2) && (a[i] > 0.0);\n'
    assert run(src, 3) == [{"o": 1.0, "p": 0.0}] * 3


def test_operation_budget_exhausted_by_an_infinite_loop():
    src = '"o" = 1.0;\nwhile (1) {\n    "o" += 1.0;\n}\n'
    _, rows, fault = fault_of(src)
    assert rows == []
    assert (fault.tick, fault.span.line, fault.span.col) == (0, 2, 1)
    assert "operation budget of 100000 per tick exhausted" in fault.message


@pytest.mark.parametrize("loop", ["for (;;) ;", "for (i = 0; i >= 0; i += 0) ;",
                                  "while (i < 10) { if (i > 5) continue; i += 1; }"])
def test_other_endless_loops_exhaust_the_budget(loop):
    _, rows, fault = fault_of(f"int i;\n{loop}\n\"o\" = 1.0;\n", budget=500)
    assert rows == [] and fault.span.line == 2
    assert "operation budget of 500 per tick exhausted" in fault.message


def test_budget_is_per_tick_and_a_finite_loop_within_it_runs():
    src = 'int i, n;\nfor (i = 0; i < 200; i += 1) n += 1;\n"n" = real(n);\n'
    assert [r["n"] for r in run(src, 5, budget=1000)] == [200.0, 400.0, 600.0, 800.0, 1000.0]
    _, rows, fault = fault_of(src, budget=300)  # 200 iterations cost more than 300
    assert rows == [] and fault.tick == 0


def test_nested_loops_count_against_the_budget():
    src = 'int i, j, n;\nfor (i = 0; i < 100; i += 1)\n  for (j = 0; j < 100; j += 1)\n'
    src += '    n += 1;\n"n" = real(n);\n'
    assert run(src, 1, budget=100_000)[0]["n"] == 10000.0
    _, _, fault = fault_of(src, budget=5000)
    assert fault.span.line in (2, 3)


def test_nan_assigned_to_an_output_is_a_fault():
    src = '"ok" = 1.0;\n"o" = sqrt("x");\n'
    _, rows, fault = fault_of(src, inputs={"x": [1.0, 4.0, -1.0, 9.0]})
    assert rows == [(0, 1.0, 1.0), (1, 1.0, 2.0)]
    assert (fault.tick, fault.span.line, fault.span.col) == (2, 2, 1)
    assert str(fault) == 'f.calc:2:1: run-time fault at tick 2: NaN assigned to output signal "o"'


def test_nan_from_zero_over_zero_and_inf_minus_inf():
    _, _, fault = fault_of('"o" = "x" / "x";\n', inputs={"x": 0.0})
    assert fault.tick == 0 and '"o"' in fault.message
    _, _, fault = fault_of('"a" = 1e999 * "x";\n"b" = "a" - "a";\n', inputs={"x": 1.0})
    assert fault.tick == 0 and '"b"' in fault.message


def test_nan_check_runs_once_after_the_script():
    # NaN held briefly, then replaced: no fault (the check is on the outputs at the end)
    src = 'real v;\n"o" = sqrt(-"x");\nv = "o";\n"o" = 2.0;\n"p" = real(v != v);\n'
    assert run(src, 2, inputs={"x": 1.0}) == [{"o": 2.0, "p": 1.0}] * 2
    # ...but a NaN copied into another output is
    _, _, fault = fault_of('real v;\nv = sqrt(-"x");\n"o" = 1.0;\n"p" = v;\n', inputs={"x": 1.0})
    assert '"p"' in fault.message and fault.span.line == 4


def test_nan_and_inf_elsewhere_propagate_without_a_fault():
    src = """
    real v, w;
    v = sqrt(-1.0 * "x");        // NaN in a variable is fine
    w = 1.0 / ("x" - 1.0);       // +inf
    "isnan" = real(v != v);
    "inf" = w;
    "neginf" = -w;
    "log0" = log("x" - 1.0);
    """
    row = run(src, 1, inputs={"x": 1.0})[0]
    assert row == {"isnan": 1.0, "inf": math.inf, "neginf": -math.inf, "log0": -math.inf}


@pytest.mark.parametrize(("op", "words"), [("/", "integer division by zero"),
                                           ("%", "integer remainder by zero")])
def test_int_division_by_zero(op, words):
    src = f'int d;\nd = int("x");\n  "o" = real(100 {op} d);\n'
    _, rows, fault = fault_of(src, inputs={"x": [3.0, 2.0, 0.0, 1.0]})
    assert [r[1] for r in rows] == ([33.0, 50.0] if op == "/" else [1.0, 0.0])
    assert (fault.tick, fault.span.line, fault.span.col) == (2, 3, 3)
    assert fault.message == words
    assert str(fault).startswith("f.calc:3:3: run-time fault at tick 2: ")


def test_constant_int_division_by_zero_faults_at_run_time():
    _, rows, fault = fault_of('"o" = real(1 / 0);\n')
    assert rows == [] and fault.tick == 0 and "division by zero" in fault.message
    _, _, fault = fault_of('int i;\ni /= 0;\n"o" = 1.0;\n')
    assert fault.span.line == 2


def test_real_division_by_zero_is_not_a_fault():
    assert run('"o" = 1.0 / "x";\n', 1, inputs={"x": 0.0}) == [{"o": math.inf}]
    assert run('"o" = real(7) / 0;\n', 1) == [{"o": math.inf}]


def test_avg_with_a_run_time_n_out_of_range():
    src = 'real h[3];\nint n;\nn = int("x");\n"o" = avg(h, n);\n'
    _, rows, fault = fault_of(src, inputs={"x": [1.0, 3.0, 4.0]})
    assert len(rows) == 2 and fault.tick == 2 and fault.span.line == 4
    assert "avg()" in fault.message


def test_a_faulted_calculation_stays_stopped():
    prog, rows, fault = fault_of('"o" = real(10 / int("x"));\n', inputs={"x": [1.0, 0.0, 1.0]})
    assert len(rows) == 1
    assert prog.run(5) == []
    assert prog.fault is fault
    assert prog.tick == 1


def test_fault_in_a_later_chunk_reports_the_global_tick():
    src = '"o" = sqrt(10.0 - "System Tick Count");\n'
    prog = program(src, filename="f.calc")
    assert len(prog.run(6)) == 6 and prog.fault is None
    rows = prog.run(10)
    assert [r[0] for r in rows] == [6, 7, 8, 9, 10]
    assert prog.fault.tick == 11


def test_fault_message_names_the_file_given_to_the_compiler():
    result = compiled('"o" = real(1 / int("x"));', filename="calcs/my script.calc")
    prog = CalcProgram(result.unit, 1024)
    prog.run(1)
    assert str(prog.fault).startswith("calcs/my script.calc:1:1: run-time fault at tick 0: ")


def test_calc_command_prints_rows_before_the_fault_and_exits_3(tmp_path):
    path = tmp_path / "f.calc"
    path.write_text('real a[3];\nint i;\ni = int("System Tick Count");\n"o" = a[i] + 1.0;\n')
    proc = vcontroller("calc", str(path), "--ticks", "10", "--rate", "4")
    assert proc.returncode == 3
    assert proc.stdout.decode().splitlines() == [
        "tick,time,o", "0,0.0,1.0", "1,0.25,1.0", "2,0.5,1.0",
    ]
    err = proc.stderr.decode()
    assert f"{path}:4:9: run-time fault at tick 3: array index out of bounds" in err
    assert "Traceback" not in err


def test_calc_command_budget_option(tmp_path):
    path = tmp_path / "loop.calc"
    path.write_text('int i, n;\nn = 0;\nfor (i = 0; i < 100; i += 1) n += 1;\n"n" = real(n);\n')
    ok = vcontroller("calc", str(path), "--ticks", "2")
    assert ok.returncode == 0 and ok.stdout.decode().splitlines()[1:] == [
        "0,0.0,100.0", "1,0.0009765625,100.0"]
    proc = vcontroller("calc", str(path), "--ticks", "2", "--budget", "50")
    assert proc.returncode == 3
    assert proc.stdout.decode().splitlines() == ["tick,time,n"]
    assert "operation budget of 50 per tick exhausted" in proc.stderr.decode()
