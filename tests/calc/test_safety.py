"""Safety: no text from a script ever reaches Python's compile/exec.

The generated code must be built from the syntax tree only: identifiers and quoted names become
numbered internal names, numbers become literals re-printed from their values.  The strongest
check is that renaming a script's names leaves the generated source byte-for-byte unchanged;
the tests also try injection through quoted names and identifiers and look for side effects.
"""

from __future__ import annotations

import keyword
import re

import pytest
from calc_helpers import compiled, last, run, vcontroller

from vcontroller.calc import compile_source
from vcontroller.calc.program import CalcProgram

HOSTILE_IDENTIFIERS = [
    "__import__", "exec", "eval", "os", "sys", "open", "compile", "globals", "locals",
    "__builtins__", "getattr", "_fabs", "_sqrt", "_S", "_G", "_k", "_k0", "_n", "_OUT", "_IN",
    "_every", "_fault", "_f", "_x", "_run", "_H__exp", "_CalcFault", "u0_v1", "u0_v2", "u0_S0",
    "u0_S1", "u0_t1", "u0_ops", "u0_z3", "u0_g0", "_Fault", "_flt", "_nan", "_inf", "True",
    "False", "None", "lambda", "def", "import", "class", "return", "pass", "yield", "await",
    "async", "del", "not", "and", "or", "is", "in", "from", "try", "except", "raise", "with",
    "global", "nonlocal", "assert", "print", "self", "match", "case", "type", "_", "__",
    "x" * 5000,
]
assert {"def", "import", "class", "return", "lambda"} <= set(keyword.kwlist)

PAYLOADS = [
    "'); __import__('os').system('touch {pwned}'); ('",
    "x); __import__('os').system('touch {pwned}'); (x",
    "\\'; import os; os.system('touch {pwned}') #",
    "a\\nimport os\\nos.system('touch {pwned}')",
    "{{__import__('os').system('touch {pwned}')}}",
    "u0_S0 = __import__('os').system('touch {pwned}')",
    "]; exec(\\x27import os\\x27) ; [",
    "\u2028__import__('os')\u2029",
    "Aux Input A",
]


def sources(src: str, inputs: dict | None = None, **kw) -> tuple[str, str]:
    result = compiled(src, **kw)
    prog = CalcProgram(result.unit, 1024, inputs={"in": 2.0} if inputs is None else inputs)
    return result.unit.source(), prog.source


def template(name: str) -> str:
    """A script using ``name`` as a declared variable, an array and in a loop."""
    return f"""
    // @param gain = 3.0
    real {name} = 1.5;
    real arr[4];
    int i;
    {name} = {name} * gain + "in";
    for (i = 0; i < 4; i += 1) arr[i] = {name} + real(i);
    shift(arr, {name});
    "out" = {name} + avg(arr, 4) + deriv({name});
    """


@pytest.mark.parametrize("name", HOSTILE_IDENTIFIERS, ids=lambda n: n[:20])
def test_identifiers_never_reach_the_generated_code(name):
    if name in ("real", "int", "if", "else", "while", "for", "break", "continue"):
        pytest.skip("a reserved word of the language")
    ours = sources(template(name))
    plain = sources(template("harmless"))
    assert ours == plain  # the name left no trace in the generated code
    # and the variable behaves as an ordinary variable
    value = last(template(name), inputs={"in": 2.0})["out"]
    x = 1.5 * 3.0 + 2.0
    assert value == x + (x + (x + 0.0 + x + 1.0 + x + 2.0)) / 4 + 0.0


@pytest.mark.parametrize("name", HOSTILE_IDENTIFIERS, ids=lambda n: n[:20])
def test_identifiers_as_unquoted_signals_and_parameters(name):
    signal = f'"out" = {name} * 2.0;'
    assert sources(signal.replace(name, "plain_sig", 1), {"plain_sig": 4.0}) == (
        sources(signal, {name: 4.0})
    )
    assert last(signal, inputs={name: 4.0})["out"] == 8.0
    param = f"// @param {name} = 5.0\n\"out\" = {name} + 1.0;"
    result = compiled(param)
    assert result.unit.reads == []
    assert last(param)["out"] == 6.0
    assert last(param, params={name: -1.0})["out"] == 0.0


@pytest.mark.parametrize("payload", PAYLOADS)
def test_quoted_name_injection(tmp_path, payload):
    pwned = tmp_path / "pwned"
    name = payload.format(pwned=pwned)
    assert '"' not in name and "\n" not in name
    src = f'"{name}" = "in {name}" * 2.0 + "{name}";\n"plain" = "{name}";'
    unit_src, prog_src = sources(src)
    for text in (unit_src, prog_src):
        assert name not in text
        assert "import" not in text and "system" not in text and "pwned" not in text
    # the same code as with ordinary names
    assert (unit_src, prog_src) == sources('"a" = "in a" * 2.0 + "a";\n"plain" = "a";')
    rows = run(src, 3, inputs={f"in {name}": 1.0})
    assert [r[name] for r in rows] == [2.0, 4.0, 6.0]
    assert [r["plain"] for r in rows] == [2.0, 4.0, 6.0]
    assert not pwned.exists()


def test_quote_breaking_attempt_is_a_syntax_error_and_runs_nothing(tmp_path):
    pwned = tmp_path / "pwned"
    src = f'"x\\"); __import__(\'os\').system(\'touch {pwned}\'); (\\"" = 1.0;\n'
    result = compile_source(src, "evil.calc")
    assert not result.ok and result.bag.errors
    assert not pwned.exists()
    path = tmp_path / "evil.calc"
    path.write_text(src)
    for args in (("check", str(path)), ("calc", str(path), "--ticks", "2")):
        proc = vcontroller(*args, cwd=tmp_path)
        assert proc.returncode == 1
        assert b"Traceback" not in proc.stdout + proc.stderr
    assert not pwned.exists()


def test_quoted_names_cannot_contain_quotes_or_newlines():
    # a quoted name ends at the next quote; a newline inside one is an error
    result = compile_source('"a\nb" = 1.0;')
    assert not result.ok
    assert any("unterminated quoted name" in d.message for d in result.bag.errors)
    result = compiled('"a" = 2.0; "b" = 1.0;')
    assert result.unit.writes == ["a", "b"]
    assert not compile_source('"a""b" = 1.0;').ok  # two names in a row


def test_comments_and_parameter_descriptions_do_not_reach_the_code(tmp_path):
    pwned = tmp_path / "pwned"
    evil = f"__import__('os').system('touch {pwned}')"
    src = f"""
    // {evil}
    /* {evil} */
    // @param g = 2.0 V {evil}
    // @input "in" V {evil}
    // @output "out" V {evil}
    "out" = g * "in";
    """
    unit_src, prog_src = sources(src)
    assert "import" not in unit_src + prog_src and "pwned" not in unit_src + prog_src
    assert last(src, inputs={"in": 1.5})["out"] == 3.0
    assert not pwned.exists()


def test_names_of_inputs_outputs_and_the_file_do_not_reach_the_code(tmp_path):
    pwned = tmp_path / "pwned"
    evil = f"__import__('os').system('touch {pwned}')"
    result = compile_source(f'"{evil}" = "{evil}x" + 1.0;', f"{evil}.calc")
    prog = CalcProgram(result.unit, 1024, inputs={f"{evil}x": 1.0}, outputs=[evil],
                       script_name=evil)
    assert "import" not in prog.source and "pwned" not in prog.source
    assert prog.run(2) == [(0, 2.0), (1, 2.0)]
    assert not pwned.exists()


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("1e999", float("inf")), ("1e308", 1e308), ("1e-400", 0.0), ("0x7fffffff", 2147483647),
        ("0X7FFFFFFF", 2147483647), ("0xffffffff", -1), ("0.1000000000000000055511151231257827",
                                                          0.1),
        ("123456789012345678901234567890.0", 1.2345678901234568e29), ("00012", 12),
        ("4.9e-324", 5e-324),
    ],
)
def test_numbers_reach_the_code_only_as_values(text, expected):
    src = f'real r; r = {text}; "o" = r;'
    unit_src, _ = sources(src)
    assert last(src)["o"] == expected
    if text not in (repr(float(expected)), str(expected)):
        assert text not in unit_src


@pytest.mark.parametrize("text", ["0x", "0xg", "0x1g", "1_000", "1e", "1e+", "0b101", "1.2.3",
                                  "0x1p3", "1e5e5", "09abc", "__import__('os')"])
def test_malformed_numbers_are_syntax_errors(text):
    result = compile_source(f'"o" = {text};')
    assert not result.ok
    assert result.bag.errors[0].span.line == 1


def test_very_long_names_and_many_names():
    long_signal = "S" * 20000
    names = [f"v{k}" for k in range(300)]
    src = "real " + ", ".join(names) + ";\n"
    src += "".join(f"{n} = {k}.0;\n" for k, n in enumerate(names))
    src += f'"{long_signal}" = ' + " + ".join(names) + ";\n"
    out = last(src)
    assert out[long_signal] == sum(range(300))
    unit_src, prog_src = sources(src)
    assert long_signal not in prog_src
    assert not re.search(r"\bv(0|42|299)\b", unit_src + prog_src)


def test_calc_command_with_hostile_names_runs_nothing(tmp_path):
    pwned = tmp_path / "pwned"
    evil = f"'); __import__('os').system('touch {pwned}'); ('"
    script = tmp_path / "s.calc"
    script.write_text(f'// @param {{p}} = 1.0\n"{evil}" = "in{evil}" * p;\n'.replace("{p}", "p"))
    proc = vcontroller("calc", str(script), "--ticks", "2", "--input", f"in{evil}=3",
                       "--param", "p=2", "--output", evil, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.decode().splitlines()
    assert lines[1:] == ["0,0.0,6.0", "1,0.0009765625,6.0"]
    assert not pwned.exists()
