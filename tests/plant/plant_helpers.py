"""Compile and run one calcs/plant script on its own (CalcProgram), outputs as numpy arrays."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vcontroller.calc import compile_file
from vcontroller.calc.program import CalcProgram

ROOT = Path(__file__).resolve().parents[2]
PLANT = ROOT / "calcs" / "plant"
RATES = (1024, 2048, 4096)


def compile_plant(name: str, rate: int, **params):
    """The compiled unit of calcs/plant/<name>.calc; fails the test on any diagnostic."""
    result = compile_file(PLANT / f"{name}.calc", rate=rate, params=params)
    assert result.ok, result.bag.render()
    assert not result.bag.warnings, result.bag.render()
    return result


def run(name: str, rate: int, ticks: int, inputs: dict, seed: int = 0, **params):
    """Run ``ticks`` ticks; returns {output name: array of the value after each tick}."""
    result = compile_plant(name, rate, **params)
    cols = {k: (float(v) if np.isscalar(v) else [float(x) for x in v]) for k, v in inputs.items()}
    prog = CalcProgram(result.unit, rate, inputs=cols, seed=seed)
    rows = prog.run(ticks)
    assert prog.fault is None, str(prog.fault)
    assert len(rows) == ticks
    data = np.array([r[1:] for r in rows], dtype=float).reshape(ticks, len(prog.outputs))
    return {name: data[:, i] for i, name in enumerate(prog.outputs)}


def sine_fit(y: np.ndarray, t: np.ndarray, f: float) -> complex:
    """Least-squares phasor of y = Re(P e^{j 2 pi f t}) + c, as a complex amplitude P."""
    w = 2.0 * np.pi * f
    basis = np.column_stack([np.cos(w * t), -np.sin(w * t), np.ones_like(t)])
    (a, b, _), *_ = np.linalg.lstsq(basis, y, rcond=None)
    return complex(a, b)
