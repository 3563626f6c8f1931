#!/usr/bin/env python3
"""Calculation-language benchmark; prints JSON.

- µs per tick of calcs/reference.calc as compiled, side by side (interleaved rounds, one
  process) with hand-written Python doing the same work, and their ratio;
- parse and compile time of the reference script (ms);
- wall time of `vcontroller check` on every script in calcs/ (a fresh process each time);
- check time (compile with every diagnostic) of hostile scripts of about 100 KB: runs of empty
  statements with syntax errors, a stray character per line, both inside a block, and a
  script declaring more state than the cap (``hostile_*`` keys, s);
- a 120 KB ordinary script (1,800 declarations, 1,800 lines of arithmetic with calls):
  CPU time of `vcontroller check` on it, and its compile in this process with the direct
  parser and with lark alone (``parse(fast=False)``, the path before the direct parser), and
  their ratio (``ordinary_*`` keys).

Targets: ≤ 0.5 µs/tick and within 2x of hand-written; compile ≤ 50 ms;
`vcontroller check` ≤ 0.3 s wall; a 100 KB hostile or ordinary script checks in about 1 s.
The machine is shared: compare the ratios.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from vcontroller.calc import compile_source  # noqa: E402
from vcontroller.calc.program import CalcProgram  # noqa: E402

RATE = 1024
P = {
    "amp": 10.0, "freq": 1.0, "kp": 2.0, "ki": 20.0, "ilim": 5.0, "tv": 0.005, "kv": 50.0,
    "fc": 0.2, "vs": 1.0, "k": 2.0, "fcut": 200.0,
}


def hand_written(n: int, out: list) -> None:
    """The reference script written directly in Python, as fast as plain code gets."""
    sin, tanh, fabs = math.sin, math.tanh, math.fabs
    amp, freq, kp, ki, ilim = P["amp"], P["freq"], P["kp"], P["ki"], P["ilim"]
    tv, kv, fc, vs, k = P["tv"], P["kv"], P["fc"], P["vs"], P["k"]
    dt = 1.0 / RATE
    w = 2.0 * math.pi * freq
    alpha = 1.0 - math.exp(-2.0 * math.pi * P["fcut"] / RATE)
    integ = spool = pos = fb = prev = pk = 0.0
    first = False
    reversals = lastdir = 0
    for tick in range(n):
        t = tick / RATE
        cmd = amp * sin(w * t)
        err = cmd - fb
        integ = integ + ki * err * dt
        if integ > ilim:
            integ = ilim
        elif integ < -ilim:
            integ = -ilim
        u = kp * err + integ
        u = -10.0 if u < -10.0 else (10.0 if u > 10.0 else u)
        spool = spool + (u - spool) * dt / tv
        vel = kv * spool
        pos = pos + vel * dt
        ffric = fc * tanh(vel / vs)
        force = k * pos + ffric
        fb += alpha * (pos - fb)
        frate = (force - prev) * RATE if first else 0.0
        prev, first = force, True
        direction = 1 if vel >= 0.0 else -1
        if direction != lastdir:
            reversals += 1
            lastdir = direction
        if fabs(force) > pk:
            pk = fabs(force)
        if tick % n == 0:
            out.append((tick, cmd, u, pos, force, frate, err))


def bench_tick(rounds: int, n: int) -> dict:
    text = (ROOT / "calcs" / "reference.calc").read_text()
    unit = compile_source(text, "calcs/reference.calc", rate=RATE).unit
    gen, hand = [], []
    for _ in range(rounds):  # interleave so both see the same machine load
        prog = CalcProgram(unit, RATE)
        t0 = time.perf_counter()
        prog.run(n, every=n)
        gen.append((time.perf_counter() - t0) / n * 1e6)
        out: list = []
        t0 = time.perf_counter()
        hand_written(n, out)
        hand.append((time.perf_counter() - t0) / n * 1e6)
    # same results?
    prog = CalcProgram(unit, RATE)
    rows = prog.run(5000, every=1)
    ref: list = []
    hand_written_rows(5000, ref)
    agree = max(abs(a - b) for r1, r2 in zip(rows, ref, strict=True)
                for a, b in zip(r1[1:], r2[1:], strict=True))
    g, h = min(gen), min(hand)
    return {
        "us_per_tick_generated": round(g, 4),
        "us_per_tick_hand_written": round(h, 4),
        "ratio_generated_to_hand": round(g / h, 3),
        "us_per_tick_generated_median": round(statistics.median(gen), 4),
        "us_per_tick_hand_written_median": round(statistics.median(hand), 4),
        "ticks_per_round": n,
        "rounds": rounds,
        "max_abs_difference_over_5000_ticks": agree,
        "statements": 25,
    }


def hand_written_rows(n: int, out: list) -> None:
    """Same as hand_written but records every tick (to check both compute the same)."""
    sin, tanh = math.sin, math.tanh
    dt = 1.0 / RATE
    w = 2.0 * math.pi * P["freq"]
    alpha = 1.0 - math.exp(-2.0 * math.pi * P["fcut"] / RATE)
    integ = spool = pos = fb = prev = 0.0
    first = False
    for tick in range(n):
        cmd = P["amp"] * sin(w * (tick / RATE))
        err = cmd - fb
        integ = min(max(integ + P["ki"] * err * dt, -P["ilim"]), P["ilim"])
        u = min(max(P["kp"] * err + integ, -10.0), 10.0)
        spool = spool + (u - spool) * dt / P["tv"]
        vel = P["kv"] * spool
        pos = pos + vel * dt
        force = P["k"] * pos + P["fc"] * tanh(vel / P["vs"])
        fb += alpha * (pos - fb)
        frate = (force - prev) * RATE if first else 0.0
        prev, first = force, True
        out.append((tick, cmd, u, pos, force, frate, err))


def bench_compile(rounds: int) -> dict:
    """Grammar load (cold, from lark's cache), parse alone, and the whole compile."""
    from vcontroller.calc.diagnostics import DiagnosticBag
    from vcontroller.calc.parser import _lark, parse

    text = (ROOT / "calcs" / "reference.calc").read_text()
    t0 = time.perf_counter()
    _lark()
    build = (time.perf_counter() - t0) * 1e3
    parse_ms, total_ms = [], []
    for _ in range(rounds):
        t0 = time.perf_counter()
        parse(text, DiagnosticBag("reference.calc", text))
        t1 = time.perf_counter()
        result = compile_source(text, "reference.calc", rate=RATE)
        CalcProgram(result.unit, RATE)  # includes Python's compile() of the generated code
        t2 = time.perf_counter()
        parse_ms.append((t1 - t0) * 1e3)
        total_ms.append((t2 - t1) * 1e3)
    return {
        "grammar_load_ms": round(build, 2),
        "parse_ms": round(min(parse_ms), 3),
        "compile_ms": round(min(total_ms), 3),
        "compile_ms_median": round(statistics.median(total_ms), 3),
    }


def bench_check(rounds: int) -> dict:
    exe = Path(sys.executable).with_name("vcontroller")
    files = sorted(str(p) for p in (ROOT / "calcs").rglob("*.calc"))
    subprocess.run([sys.executable, "-m", "compileall", "-q", str(ROOT / "vcontroller")],
                   check=False)
    walls = []
    for _ in range(rounds):
        t0 = time.perf_counter()
        proc = subprocess.run([str(exe), "check", "-q", *files], capture_output=True,
                              env={**os.environ}, check=False)
        walls.append(time.perf_counter() - t0)
        if proc.returncode != 0:
            raise SystemExit(proc.stdout.decode() + proc.stderr.decode())
    return {"check_wall_s": round(min(walls), 3),
            "check_wall_s_median": round(statistics.median(walls), 3),
            "check_files": len(files)}


def hostile_scripts() -> dict[str, str]:
    """The pathological scripts of the hostile-input review, at full size."""
    block = ["{\n", ";" * 50_000, "\n", '"o" = 1.0 $;\n' * 2000, '"p" = = 2.0;\n' * 5, "}\n"]
    return {
        "semicolons_100k_10_errors": ";" * 100_000 + "\n" + '"o" = = 1.0;\n' * 10,
        "stray_char_2000_lines": '"o" = 1.0 $;\n' * 2000,
        "stray_char_100kb": "".join(f'"o{k}" = {k}.0 $;\n' for k in range(5200)),
        "mixed_in_a_block": "".join(block),
        "state_400_arrays_of_2e20": "".join(f"real a{k}[1048576];\n" for k in range(400)),
    }


def bench_hostile(rounds: int) -> dict:
    out: dict[str, float | int] = {}
    compile_source("x = 1;", "warm.calc")  # grammar load is measured above
    for name, text in hostile_scripts().items():
        walls = []
        for _ in range(rounds):
            t0 = time.perf_counter()
            result = compile_source(text, f"{name}.calc")
            walls.append(time.perf_counter() - t0)
        out[f"hostile_{name}_s"] = round(min(walls), 3)
        out[f"hostile_{name}_kb"] = round(len(text) / 1000, 1)
        out[f"hostile_{name}_errors"] = len(result.bag.errors)
    return out


def ordinary_script(n: int = 1800) -> str:
    """About 120 KB of plain valid code: declarations, then arithmetic with calls."""
    decl = "".join(f"real v{k};\n" for k in range(n))
    body = "".join(f"v{k} = sin(0.5 * {k}.0) + cos(t) * 3.25 - v{(k * 7 + 3) % n} / 3.0;\n"
                   for k in range(n))
    return "real t;\n" + decl + body


def _compile_lark_only(text: str) -> None:
    """compile_source's work with every piece parsed by lark (the reference path)."""
    from vcontroller.calc import _default_ident
    from vcontroller.calc.compiler import CalcContext, compile_program
    from vcontroller.calc.diagnostics import DiagnosticBag
    from vcontroller.calc.parser import parse

    bag = DiagnosticBag("ordinary.calc", text)
    tree = parse(text, bag, fast=False)
    ctx = CalcContext(rate=RATE, params={}, signals=None, writable=None, prefix="u0_")
    compile_program(tree, bag, ctx, _default_ident("u0_"))
    if bag.has_errors():
        raise SystemExit(bag.render())


def bench_ordinary(rounds: int) -> dict:
    text = ordinary_script()
    compile_source("x = 1;", "warm.calc")
    fast, lark = [], []
    for _ in range(rounds):  # CPU time: the machine is shared
        t0 = time.process_time()
        result = compile_source(text, "ordinary.calc")
        fast.append(time.process_time() - t0)
        if not result.ok:
            raise SystemExit(result.bag.render())
        t0 = time.process_time()
        _compile_lark_only(text)
        lark.append(time.process_time() - t0)
    exe = Path(sys.executable).with_name("vcontroller")
    cpu = []
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "ordinary.calc"
        path.write_text(text)
        for _ in range(rounds):
            before = resource.getrusage(resource.RUSAGE_CHILDREN)
            proc = subprocess.run([str(exe), "check", "-q", str(path)], capture_output=True,
                                  check=False, timeout=120)
            after = resource.getrusage(resource.RUSAGE_CHILDREN)
            if proc.returncode != 0:
                raise SystemExit(proc.stdout.decode() + proc.stderr.decode())
            cpu.append(after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime)
    return {
        "ordinary_kb": round(len(text) / 1000, 1),
        "ordinary_check_cpu_s": round(min(cpu), 3),
        "ordinary_compile_s": round(min(fast), 3),
        "ordinary_compile_lark_only_s": round(min(lark), 3),
        "ordinary_lark_only_to_direct_ratio": round(min(lark) / min(fast), 2),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--ticks", type=int, default=200_000)
    args = ap.parse_args()
    result = {"benchmark": "calc", "python": sys.version.split()[0]}
    result.update(bench_tick(args.rounds, args.ticks))
    result.update(bench_compile(args.rounds * 3))
    result.update(bench_check(args.rounds))
    result.update(bench_hostile(max(1, args.rounds // 3)))
    result.update(bench_ordinary(max(1, args.rounds // 3)))
    result["targets"] = {"us_per_tick": 0.5, "ratio_to_hand": 2.0, "compile_ms": 50,
                         "check_wall_s": 0.3, "hostile_100kb_s": 1.0,
                         "ordinary_check_cpu_s": 1.0}
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
