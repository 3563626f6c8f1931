"""Fuzzing: whatever the input, the compiler gives diagnostics, never an exception.

Random bytes, random token soups and mutated copies of the shipped scripts go through
compile_source / compile_file and through `vcontroller check`.  Scripts that happen to compile
are also run for a few ticks; run-time faults are fine, exceptions are not.
"""

from __future__ import annotations

import os
import random
import re

from calc_helpers import CALCS, vcontroller
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vcontroller.calc import compile_file, compile_source
from vcontroller.calc.diagnostics import Diagnostic
from vcontroller.calc.program import CalcProgram

SCRIPTS = {p.name: p.read_text("utf-8") for p in sorted(CALCS.rglob("*.calc"))}
TOKEN = re.compile(r'"[^"\n]*"|//[^\n]*|/\*|\*/|[A-Za-z_][A-Za-z0-9_]*|0[xX][0-9a-fA-F]+|'
                   r"[0-9]*\.?[0-9]+(?:[eE][-+]?[0-9]+)?|<<|>>|<=|>=|==|!=|&&|\|\||[-+*/]=|\S|\s+")
TOKENS = [
    "real", "int", "if", "else", "while", "for", "break", "continue", "{", "}", "(", ")", "[",
    "]", ";", ",", "=", "+=", "-=", "*=", "/=", "+", "-", "*", "/", "%", "<<", ">>", "<", ">",
    "<=", ">=", "==", "!=", "&", "^", "|", "&&", "||", "!", "~", "?", ":", "x", "y", "h", "i",
    "n", '"Aux Input A"', '"Out"', '"Time"', '"x"', "0", "1", "2", "3", "-1", "0x10",
    "0xFFFFFFFF", "2147483647", "2147483648", "1.5", "1e999", ".5", "5.", "1e-3", "sqrt", "pow",
    "deriv", "integ", "lowpass", "highpass", "delay", "ratelimit", "deadband", "filter",
    "noise", "quantize", "shift", "avg", "sum", "fabs", "clamp", "min", "max", "abs", "sign",
    "SystemRate", "dt", "Pi", "e", "floor", "ceil", "fmod", "atan2", "exp", "log", "sin",
    "\n", " ", "//", "/*", "*/", '"', "$", "@", "#", "\\", "'", "\t", "\u00b5", "\x00",
    "// @param g = 2.0\n", "// @param b = [1, 0.5]\n", "// @param\n", "@param", "real h[3];",
    "int k[2] = {1, 2};", "x = 1;", '"Out" = x;', "while (1) ;", "for (;;) ;", "i += 1;",
]
# VC_CALC_FUZZ_EXAMPLES raises the number of inputs per fuzz test for a long soak run
FUZZ_SETTINGS = settings(
    max_examples=int(os.environ.get("VC_CALC_FUZZ_EXAMPLES", "150")), deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)


def check_text(text: str, filename: str = "fuzz.calc") -> None:
    """Compile ``text``; insist on well-formed diagnostics; run it briefly if it compiles."""
    result = compile_source(text, filename, budget=5000, strict_params=False)
    nlines = text.count("\n") + 1
    for d in result.bag.items:
        assert isinstance(d, Diagnostic) and d.severity in ("error", "warning")
        assert d.message and "Traceback" not in d.message
        assert 1 <= d.span.line <= nlines + 1 and d.span.col >= 1, d
    rendered = result.bag.render()
    assert isinstance(rendered, str)
    if result.bag.has_errors():
        assert result.unit is None
        assert f"{filename}:" in rendered and ": error: " in rendered
        return
    unit = result.unit
    inputs = {name: [0.5, -1.0, 0.0, 3.0, 1e300] for name in unit.reads
              if name not in ("Time", "System Tick Count")}
    prog = CalcProgram(unit, 1024, inputs=inputs, seed=1)
    rows = prog.run(12)
    assert len(rows) <= 12
    if prog.fault is not None:
        message = str(prog.fault)
        assert message.startswith(f"{filename}") and "run-time fault at tick" in message
        assert prog.run(5) == []  # stays stopped


def mutate(text: str, rng: random.Random, n: int) -> str:
    for _ in range(n):
        if not text:
            text = rng.choice(TOKENS)
            continue
        choice = rng.randrange(7)
        i = rng.randrange(len(text))
        j = min(len(text), i + rng.randint(1, 12))
        if choice == 0:  # delete characters
            text = text[:i] + text[j:]
        elif choice == 1:  # duplicate characters
            text = text[:j] + text[i:j] + text[j:]
        elif choice == 2:  # replace a character
            text = text[:i] + rng.choice('(){}[];,."=+-*/%<>!~&|^?:\n 0123456789xe_$\\') + (
                text[i + 1 :])
        else:  # token-level: delete, duplicate, swap or replace a token
            toks = TOKEN.findall(text)
            k = rng.randrange(len(toks))
            if choice == 3:
                del toks[k]
            elif choice == 4:
                toks.insert(k, toks[k])
            elif choice == 5:
                m = rng.randrange(len(toks))
                toks[k], toks[m] = toks[m], toks[k]
            else:
                toks[k] = rng.choice(TOKENS)
            text = "".join(toks)
    return text


# ------------------------------------------------------------------ in process
@FUZZ_SETTINGS
@given(st.binary(max_size=300))
def test_random_bytes(tmp_path_factory, data):
    path = tmp_path_factory.mktemp("fuzz") / "bytes.calc"
    path.write_bytes(data)
    result = compile_file(path, budget=5000, strict_params=False)
    for d in result.bag.items:
        assert d.severity in ("error", "warning") and d.span.line >= 1
    result.bag.render()
    check_text(data.decode("utf-8", "replace"))
    check_text(data.decode("latin-1"))


@FUZZ_SETTINGS
@given(st.text(max_size=200))
def test_random_text(text):
    check_text(text)


@FUZZ_SETTINGS
@given(st.lists(st.sampled_from(TOKENS), max_size=60), st.sampled_from(["", " ", "\n"]))
def test_random_token_soup(tokens, sep):
    check_text(sep.join(tokens))


@FUZZ_SETTINGS
@given(st.sampled_from(sorted(SCRIPTS)), st.randoms(use_true_random=False),
       st.integers(1, 6))
def test_mutated_scripts(name, rng, n):
    check_text(mutate(SCRIPTS[name], rng, n), name)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.sampled_from(["(", "{", "-", "!", "fabs(", "if (1) ", "x && (", "1 ? 2 : ("]),
                min_size=1, max_size=3),
       st.integers(50, 2000))
def test_deep_nesting(openers, depth):
    opener = "".join(openers)
    closer = "".join({"(": ")", "{": "}", "-": "", "!": "", "fabs(": ")", "if (1) ": "",
                      "x && (": ")", "1 ? 2 : (": ")"}[o] for o in reversed(openers))
    body = '"o" = 1.0;' if "{" in openers or "if (1) " in openers else '"x"'
    if body == '"x"':
        check_text('"o" = ' + opener * depth + body + closer * depth + ";")
    else:
        check_text(opener * depth + body + closer * depth)


def test_every_shipped_script_compiles_and_runs():
    for name, text in SCRIPTS.items():
        result = compile_source(text, name)
        assert result.ok and not result.bag.items, result.bag.render()
        check_text(text, name)


# ------------------------------------------------------------------ through the command
def test_check_command_never_prints_a_traceback(tmp_path):
    rng = random.Random(2024)
    files = []
    for _ in range(60):
        name = rng.choice(sorted(SCRIPTS))
        files.append(mutate(SCRIPTS[name], rng, rng.randint(1, 8)).encode("utf-8", "replace"))
    for _ in range(20):
        files.append(bytes(rng.randrange(256) for _ in range(rng.randint(0, 200))))
    for _ in range(20):
        files.append(" ".join(rng.choice(TOKENS) for _ in range(rng.randint(0, 50))).encode(
            "utf-8", "replace"))
    files.append(b"")
    files.append(b"\xef\xbb\xbf" + SCRIPTS["stress.calc"].encode())  # UTF-8 byte-order mark
    files.append(b'"o" = ' + b"(" * 3000 + b"1.0" + b")" * 3000 + b";")
    files.append(b'"o" = ' + b"-" * 3000 + b"1.0;")
    paths = []
    for k, data in enumerate(files):
        path = tmp_path / f"f{k:03d}.calc"
        path.write_bytes(data)
        paths.append(str(path))
    proc = vcontroller("check", *paths, cwd=tmp_path)
    out = proc.stdout.decode("utf-8", "replace")
    err = proc.stderr.decode("utf-8", "replace")
    assert "Traceback" not in out + err
    assert "internal error" not in out
    assert err == ""
    assert proc.returncode in (0, 1)
    assert f"{len(files)} files checked:" in out
    for path in paths:  # every file is accounted for: an "ok" line or a diagnostic
        assert f"{path}:" in out
