"""`vcontroller calc`: every option, the CSV it prints, and its exit codes.

Most tests call the command line in process (fast); a few run the real executable.
"""

from __future__ import annotations

import csv
import io
import math

import pytest
from calc_helpers import vcontroller

from vcontroller.cli import main


def calc(capsys, *args: str) -> tuple[int, list[list[str]], str]:
    """Run `vcontroller calc ARGS` in process: (exit code, CSV rows, stderr)."""
    code = main(["calc", *args])
    out, err = capsys.readouterr()
    return code, list(csv.reader(io.StringIO(out))), err


@pytest.fixture
def script(tmp_path):
    def write(text: str, name: str = "s.calc") -> str:
        path = tmp_path / name
        path.write_text(text, "utf-8")
        return str(path)

    return write


def test_header_is_tick_time_then_writes_in_order_of_first_appearance(script, capsys):
    path = script('if (0) "c" = 1.0;\n"b" = 2.0;\n"a" = "c" + "b";\n"c" = 3.0;\n"b" = 4.0;\n')
    code, rows, err = calc(capsys, path, "--ticks", "2")
    assert code == 0 and err == ""
    assert rows == [["tick", "time", "c", "b", "a"], ["0", "0.0", "3.0", "4.0", "2.0"],
                    ["1", "0.0009765625", "3.0", "4.0", "5.0"]]


def test_time_column_and_rate(script, capsys):
    path = script('"n" = "System Tick Count";\n"t" = "Time";\n')
    code, rows, _ = calc(capsys, path, "--ticks", "4", "--rate", "3")
    assert code == 0
    for k, row in enumerate(rows[1:]):
        assert row == [str(k), repr(k / 3), repr(float(k)), repr(k / 3)]


def test_constant_inputs(script, capsys):
    path = script('"o" = "Aux Input A" * x;\n')
    code, rows, err = calc(capsys, path, "--ticks", "2", "--input", "Aux Input A=1.5",
                           "--input", '"x"=-2')
    assert code == 0 and err == ""
    assert [r[2] for r in rows[1:]] == ["-3.0", "-3.0"]


def test_inputs_csv_with_the_last_row_holding(script, capsys, tmp_path):
    path = script('"o" = "x" + 10.0 * "Aux Input A";\n')
    table = tmp_path / "in.csv"
    table.write_text("x,Aux Input A\n1,0\n2,0.5\n3.25,-1\n")
    code, rows, err = calc(capsys, path, "--ticks", "6", "--inputs", str(table))
    assert code == 0 and err == ""
    assert [float(r[2]) for r in rows[1:]] == [1.0, 7.0, -6.75, -6.75, -6.75, -6.75]


def test_constant_input_overrides_a_csv_column(script, capsys, tmp_path):
    path = script('"o" = "x" + "y";\n')
    table = tmp_path / "in.csv"
    table.write_text("x,y\n1,10\n2,20\n")
    code, rows, _ = calc(capsys, path, "--ticks", "3", "--inputs", str(table), "--input", "y=0.5")
    assert code == 0 and [r[2] for r in rows[1:]] == ["1.5", "2.5", "2.5"]


def test_unread_inputs_and_missing_inputs_are_warnings(script, capsys):
    path = script('"o" = "x" + "y";\n')
    code, rows, err = calc(capsys, path, "--ticks", "1", "--input", "x=1", "--input", "z=2")
    assert code == 0 and rows[1][2] == "1.0"
    assert 'input "z" is not read by the script' in err
    assert 'signal "y" has no input; it reads 0' in err


def test_param_scalars_and_arrays(script, capsys):
    path = script('// @param g = 1.0\n// @param b = [1]\n// @param a = [1]\n'
                  '"o" = g * filter("x", b, a);\n')
    code, rows, _ = calc(capsys, path, "--ticks", "4", "--input", "x=1")
    assert [r[2] for r in rows[1:]] == ["1.0"] * 4
    code, rows, err = calc(capsys, path, "--ticks", "4", "--input", "x=1", "--param", "g=2",
                           "--param", "b=[0.5, 0.5]", "--param", "a=[1, -0.5]")
    assert code == 0, err
    # y_k = 0.5 x_k + 0.5 x_{k-1} + 0.5 y_{k-1} for a unit step, doubled by g
    y, ys, prev = 0.0, [], 0.0
    for _ in range(4):
        y = 0.5 * 1.0 + 0.5 * prev + 0.5 * y
        prev = 1.0
        ys.append(2.0 * y)
    assert [float(r[2]) for r in rows[1:]] == ys


def test_param_not_documented_is_an_error(script, capsys):
    path = script('// @param g = 1.0\n"o" = g;\n')
    code, rows, err = calc(capsys, path, "--ticks", "1", "--param", "h=2")
    assert code == 1 and rows == []
    assert "no calculation parameter 'h'" in err


@pytest.mark.parametrize("bad", ["b=[]", "b=[1, x]", "b=[1,", "g=abc", "g", "=1"])
def test_malformed_params_are_usage_errors(script, capsys, bad):
    path = script('// @param g = 1.0\n// @param b = [1]\n"o" = g * b[0];\n')
    code, rows, err = calc(capsys, path, "--ticks", "1", "--param", bad)
    assert code == 2 and rows == []
    assert "vcontroller calc: error:" in err and "Traceback" not in err


def test_output_selects_and_orders_columns(script, capsys):
    path = script('"a" = 1.0;\n"b" = 2.0;\n"c" = "x";\n')
    code, rows, _ = calc(capsys, path, "--ticks", "1", "--input", "x=5", "--output", "c",
                         "--output", "a")
    assert code == 0 and rows == [["tick", "time", "c", "a"], ["0", "0.0", "5.0", "1.0"]]
    # a signal the script only reads may be printed too
    code, rows, _ = calc(capsys, path, "--ticks", "1", "--input", "x=5", "--output", "x")
    assert code == 0 and rows == [["tick", "time", "x"], ["0", "0.0", "5.0"]]


def test_unknown_output_is_an_error(script, capsys):
    path = script('"a" = 1.0;\n"b" = 2.0;\n')
    code, rows, err = calc(capsys, path, "--ticks", "1", "--output", "a", "--output", "nope")
    assert code == 2 and rows == []
    assert '--output "nope" is not a signal of the script (it writes: "a", "b")' in err


def test_every_prints_every_kth_tick(script, capsys):
    path = script('"n" = "System Tick Count";\n')
    code, rows, _ = calc(capsys, path, "--ticks", "10", "--every", "3")
    assert code == 0 and [r[0] for r in rows[1:]] == ["0", "3", "6", "9"]
    assert [r[2] for r in rows[1:]] == ["0.0", "3.0", "6.0", "9.0"]


def test_every_and_state_across_the_output_chunks(script, capsys):
    # more ticks than one internal chunk (65536): the tick count and state run on
    path = script('"n" = "System Tick Count";\n"s" += 1.0;\n')
    code, rows, _ = calc(capsys, path, "--ticks", "70001", "--every", "10000")
    assert code == 0
    assert [r[0] for r in rows[1:]] == [str(k) for k in range(0, 70001, 10000)]
    assert [float(r[3]) for r in rows[1:]] == [k + 1.0 for k in range(0, 70001, 10000)]


def test_zero_ticks_prints_the_header_only(script, capsys):
    code, rows, _ = calc(capsys, script('"a" = 1.0;\n'), "--ticks", "0")
    assert code == 0 and rows == [["tick", "time", "a"]]


def test_values_are_printed_at_full_double_precision(script, capsys):
    values = [1 / 3, 0.1 + 0.2, 1e-300, 5e-324, -0.0, 1.7976931348623157e308, math.pi * 1e20,
              -2.5e-8, 123456789.123456789]
    src = "".join(f'"v{k}" = "x{k}";\n' for k in range(len(values)))
    args = [a for k, v in enumerate(values) for a in ("--input", f"x{k}={v!r}")]
    code, rows, _ = calc(capsys, script(src), "--ticks", "1", *args)
    assert code == 0
    printed = [float(t) for t in rows[1][2:]]
    for got, want in zip(printed, values, strict=True):
        assert got == want and math.copysign(1.0, got) == math.copysign(1.0, want)
    code, rows, _ = calc(capsys, script('"i" = 1.0 / "x";\n"m" = -1.0 / "x";\n'), "--ticks", "1",
                         "--input", "x=0")
    assert [float(t) for t in rows[1][2:]] == [math.inf, -math.inf]


def test_names_with_commas_and_quotes_are_quoted_in_the_header(script, capsys):
    code, rows, _ = calc(capsys, script('"Force, kN" = 1.0;\n"it\'s" = 2.0;\n'), "--ticks", "1")
    assert code == 0 and rows[0] == ["tick", "time", "Force, kN", "it's"]


def test_seed_determinism(script, tmp_path):
    path = script('"a" = noise(1.0);\n"b" = noise(2.0);\n', "noise.calc")
    one = vcontroller("calc", path, "--ticks", "200", "--seed", "5")
    two = vcontroller("calc", path, "--ticks", "200", "--seed", "5")
    other = vcontroller("calc", path, "--ticks", "200", "--seed", "6")
    default = vcontroller("calc", path, "--ticks", "200")
    assert one.returncode == two.returncode == other.returncode == 0
    assert one.stdout == two.stdout
    assert one.stdout != other.stdout
    assert default.stdout != one.stdout
    a = [line.split(",")[2] for line in one.stdout.decode().splitlines()[1:]]
    b = [line.split(",")[2] for line in other.stdout.decode().splitlines()[1:]]
    assert len(set(a)) == 200 and not set(a) & set(b)


def test_compile_errors_are_reported_like_check_and_exit_1(script):
    path = script('"a" = foo(1.0);\n"b" = 2.0\n"c" = 3.0;\n')
    proc = vcontroller("calc", path, "--ticks", "3")
    assert proc.returncode == 1
    assert proc.stdout == b""
    err = proc.stderr.decode()
    assert f"{path}:1:7: error: unknown function 'foo'" in err
    assert f"{path}:2:10: error: expected ';' before" in err
    assert '    1 | "a" = foo(1.0);\n      |       ^~~' in err
    assert "Traceback" not in err


def test_warnings_are_printed_and_the_run_goes_on(script, capsys):
    code, rows, err = calc(capsys, script('"a" = 1;\n'), "--ticks", "1")
    assert code == 0 and rows[1] == ["0", "0.0", "1.0"]
    assert ":1:7: warning: implicit conversion from int to real" in err


@pytest.mark.parametrize(
    "args",
    [
        ["--ticks", "1", "--rate", "0"], ["--ticks", "-1"], ["--ticks", "1", "--every", "0"],
        ["--ticks", "1", "--input", "x"], ["--ticks", "1", "--input", "x=abc"],
        ["--ticks", "1", "--inputs", "/nonexistent/in.csv"],
    ],
)
def test_usage_errors_exit_2(script, capsys, args):
    code, rows, err = calc(capsys, script('"o" = "x";\n'), *args)
    assert code == 2 and rows == []
    assert err.startswith("vcontroller calc: error:")


@pytest.mark.parametrize(
    "table",
    ["", "x\n", "x,y\n1\n", "x,x\n1,2\n", "x\nabc\n"],
)
def test_bad_inputs_csv_is_a_usage_error(script, capsys, tmp_path, table):
    path = tmp_path / "in.csv"
    path.write_text(table)
    code, rows, err = calc(capsys, script('"o" = "x";\n'), "--ticks", "1", "--inputs", str(path))
    assert code == 2 and rows == [] and "error" in err


def test_input_that_the_script_writes_is_refused(script, capsys):
    code, _, err = calc(capsys, script('"o" = 1.0;\n'), "--ticks", "1", "--input", "o=2")
    assert code == 2 and 'input "o" is a signal the script writes' in err


def test_missing_and_binary_script_files(tmp_path, capsys):
    code, rows, err = calc(capsys, str(tmp_path / "missing.calc"), "--ticks", "1")
    assert code == 1 and rows == [] and "cannot read file" in err
    path = tmp_path / "bin.calc"
    path.write_bytes(b"\x00\x01")
    code, rows, err = calc(capsys, str(path), "--ticks", "1")
    assert code == 1 and rows == [] and "binary" in err


def test_calc_executable_exit_codes(script):
    ok = vcontroller("calc", script('"o" = 1.0;\n'), "--ticks", "2")
    assert ok.returncode == 0 and ok.stdout.decode() == (
        "tick,time,o\n0,0.0,1.0\n1,0.0009765625,1.0\n")
    usage = vcontroller("calc", script('"o" = 1.0;\n'), "--ticks", "2", "--output", "zz")
    assert usage.returncode == 2
    for proc in (ok, usage):
        assert b"Traceback" not in proc.stderr
