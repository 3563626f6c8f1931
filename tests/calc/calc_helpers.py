"""Small helpers shared by the calculation-language tests.

They compile a script, run it with vcontroller.calc.program.CalcProgram and hand back the
output signals per tick.  Expectations in the tests are always written by hand or computed by
an independent formula; these helpers only drive the code under test.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path

from vcontroller.calc import CalcResult, compile_source
from vcontroller.calc.program import CalcProgram

ROOT = Path(__file__).resolve().parents[2]
CALCS = ROOT / "calcs"
INT_MIN = -(1 << 31)
INT_MAX = (1 << 31) - 1


def compiled(src: str, *, filename: str = "t.calc", **kw) -> CalcResult:
    """Compile and insist on success (warnings allowed)."""
    result = compile_source(src, filename, **kw)
    assert result.ok, f"unexpected compile errors:\n{result.bag.render()}"
    return result


def program(
    src: str,
    *,
    rate: int = 1024,
    inputs: Mapping[str, float | Sequence[float]] | None = None,
    params: Mapping[str, float | Sequence[float]] | None = None,
    outputs: Sequence[str] | None = None,
    seed: int = 0,
    budget: int | None = None,
    filename: str = "t.calc",
) -> CalcProgram:
    result = compiled(src, filename=filename, rate=rate, params=params, budget=budget,
                      strict_params=False)
    return CalcProgram(result.unit, rate, inputs=inputs, outputs=outputs, seed=seed)


def run(src: str, ticks: int = 1, **kw) -> list[dict[str, float]]:
    """Run ``ticks`` ticks; one {output: value} dict per tick. A run-time fault fails."""
    prog = program(src, **kw)
    rows = prog.run(ticks)
    assert prog.fault is None, f"unexpected run-time fault: {prog.fault}"
    assert [r[0] for r in rows] == list(range(ticks))
    return [dict(zip(prog.outputs, r[1:], strict=True)) for r in rows]


def last(src: str, ticks: int = 1, **kw) -> dict[str, float]:
    return run(src, ticks, **kw)[-1]


def series(src: str, name: str, ticks: int, **kw) -> list[float]:
    return [row[name] for row in run(src, ticks, **kw)]


def same_float(a: float, b: float) -> bool:
    """Equal as C doubles, NaN equal to NaN and 0.0 distinct from -0.0."""
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return a == b and math.copysign(1.0, a) == math.copysign(1.0, b)


def vcontroller(*args: str, cwd: str | Path | None = None,
                stdin: bytes | None = None) -> subprocess.CompletedProcess:
    """Run the real `vcontroller` command in a fresh process."""
    exe = Path(sys.executable).with_name("vcontroller")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "vcontroller"]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([*cmd, *args], capture_output=True, cwd=cwd, env=env, input=stdin,
                          timeout=120, check=False)
