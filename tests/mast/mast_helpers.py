"""Shared parts of the MAST tests: the station's geometry as the scripts read it, an
independent numpy model of its kinematics, and running one calcs/mast script on its own."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vcontroller.calc import compile_file
from vcontroller.calc.program import CalcProgram

ROOT = Path(__file__).resolve().parents[2]
MAST = ROOT / "calcs" / "mast"
STATION = ROOT / "stations" / "mast-6dof.toml"
DOFS = ("X", "Y", "Z", "RX", "RY", "RZ")


def geometry() -> tuple[np.ndarray, np.ndarray]:
    """(b, p), 8 x 3 each in mm: the defaults of calcs/mast/dof_to_strokes.calc."""
    b = _param(MAST / "dof_to_strokes.calc", "b")
    p = _param(MAST / "dof_to_strokes.calc", "p")
    return np.array(b).reshape(8, 3), np.array(p).reshape(8, 3)


def _param(path: Path, name: str) -> list[float]:
    """An array parameter's default from its ``// @param NAME = [...]`` line."""
    for line in path.read_text().splitlines():
        head = f"// @param  {name} = ["
        if line.startswith(head):
            return [float(x) for x in line[len(head):line.index("]")].split(",")]
    raise KeyError(name)


def rotation(rx: float, ry: float, rz: float) -> np.ndarray:
    """R = Rz Ry Rx (docs/mast.md)."""
    c, s = np.cos, np.sin
    rx_ = np.array([[1, 0, 0], [0, c(rx), -s(rx)], [0, s(rx), c(rx)]])
    ry_ = np.array([[c(ry), 0, s(ry)], [0, 1, 0], [-s(ry), 0, c(ry)]])
    rz_ = np.array([[c(rz), -s(rz), 0], [s(rz), c(rz), 0], [0, 0, 1]])
    return rz_ @ ry_ @ rx_


def strokes(q: np.ndarray) -> np.ndarray:
    """The 8 strokes of pose q, in numpy (independent of the scripts)."""
    b, p = geometry()
    length = np.linalg.norm(q[:3] + p @ rotation(*q[3:]).T - b, axis=1)
    return length - np.linalg.norm(p - b, axis=1)


def run_script(name: str, ticks: int, inputs: dict[str, float], **params) -> dict[str, np.ndarray]:
    """Run calcs/mast/<name>.calc alone for ``ticks`` ticks at 1024 Hz: {output: values}."""
    result = compile_file(MAST / f"{name}.calc", rate=1024, params=params)
    assert result.ok, result.bag.render()
    assert not result.bag.warnings, result.bag.render()
    prog = CalcProgram(result.unit, 1024, inputs={k: float(v) for k, v in inputs.items()})
    rows = prog.run(ticks)
    assert prog.fault is None, str(prog.fault)
    data = np.array([r[1:] for r in rows], dtype=float).reshape(ticks, len(prog.outputs))
    return {out: data[:, i] for i, out in enumerate(prog.outputs)}
