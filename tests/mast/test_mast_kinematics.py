"""The MAST DOF-control scripts (calcs/mast) on their own, against an independent numpy model
of the swivel geometry (mast_helpers.strokes): the exact inverse kinematics, the least-squares
pose back from the strokes, the Jacobian at the present pose, and the plant's load cells."""

from __future__ import annotations

import numpy as np
import pytest
from mast_helpers import DOFS, geometry, run_script, strokes

# Poses across the station's quasi-static range (mm, rad): translations of tens of mm,
# rotations of up to 20 mrad, each DOF alone and all at once.
POSES = [
    np.array([25.0, 0, 0, 0, 0, 0]),
    np.array([0, 0, 0, 0.02, 0, 0]),
    np.array([0, 0, 0, 0, -0.02, 0]),
    np.array([0, 0, 0, 0, 0, 0.02]),
    np.array([10.0, -5.0, 3.0, 0.01, -0.008, 0.005]),
    np.array([-30.0, 20.0, -8.0, -0.015, 0.012, -0.018]),
]
# float64 on 3-4 m lengths: a few 1e-12 mm of rounding per length, amplified a little by the
# least-squares solve; 1e-8 mm and 1e-11 rad are far above that and far below any physics.
TOL_MM, TOL_RAD = 1e-8, 1e-11


def stroke_inputs(s: np.ndarray) -> dict[str, float]:
    return {f"Stroke {i + 1}": float(s[i]) for i in range(8)}


@pytest.mark.parametrize("q", POSES, ids=lambda q: np.array2string(q, precision=3))
def test_inverse_kinematics_is_exact(q: np.ndarray) -> None:
    """dof_to_strokes.calc gives the strokes of the numpy model (same formula, own code)."""
    out = run_script("dof_to_strokes", 1, {d: float(x) for d, x in zip(DOFS, q, strict=True)})
    got = np.array([out[f"Stroke {i + 1}"][-1] for i in range(8)])
    np.testing.assert_allclose(got, strokes(q), rtol=0, atol=TOL_MM)


@pytest.mark.parametrize("q", POSES, ids=lambda q: np.array2string(q, precision=3))
def test_round_trip_pose_strokes_pose(q: np.ndarray) -> None:
    """pose -> strokes (the command script) -> pose (the feedback script), held: the chord
    iteration converges to the pose itself (its contraction is of the order of the rotation,
    so a held pose is exact after a few ticks from the reference pose)."""
    cmd = run_script("dof_to_strokes", 1, {d: float(x) for d, x in zip(DOFS, q, strict=True)})
    s = {f"Stroke {i + 1}": float(cmd[f"Stroke {i + 1}"][-1]) for i in range(8)}
    out = run_script("strokes_to_dof", 40, s | {f"Force {i + 1}": 0.0 for i in range(8)})
    got = np.array([out[d][-1] for d in DOFS])
    np.testing.assert_allclose(got[:3], q[:3], rtol=0, atol=TOL_MM)
    np.testing.assert_allclose(got[3:], q[3:], rtol=0, atol=TOL_RAD)
    first = np.array([out[d][0] for d in DOFS])  # one iteration from q = 0 is not there yet
    assert np.max(np.abs(first - q)) > 1e3 * TOL_MM or not q.any()


def test_one_iteration_a_tick_follows_a_moving_pose() -> None:
    """In a test the pose moves a little each tick: one iteration a tick from the predicted
    pose then stays on the exact least-squares pose (a 20 mrad, 30 mm ramp over 1 s: the
    error is the contraction times the pose's second difference, 0 on a ramp after its start;
    without the predictor it was 2.6 um, half the LVDT's noise)."""
    from mast_helpers import MAST

    from vcontroller.calc import compile_file
    from vcontroller.calc.program import CalcProgram

    target = np.array([30.0, -20.0, 5.0, 0.02, -0.015, 0.01])
    ticks = 1024
    cols = {f"Stroke {i + 1}": [] for i in range(8)}
    poses = [target * (k + 1) / ticks for k in range(ticks)]
    for q in poses:
        for i, v in enumerate(strokes(q)):
            cols[f"Stroke {i + 1}"].append(float(v))
    result = compile_file(MAST / "strokes_to_dof.calc", rate=1024)
    assert result.ok, result.bag.render()
    prog = CalcProgram(result.unit, 1024, inputs=cols | {f"Force {i + 1}": 0.0 for i in range(8)})
    rows = prog.run(ticks)
    assert prog.fault is None
    names = list(prog.outputs)
    got = np.array([[r[1 + names.index(d)] for d in DOFS] for r in rows])
    err = got - np.array(poses)
    assert np.max(np.abs(err[8:, :3])) < TOL_MM
    assert np.max(np.abs(err[8:, 3:])) < TOL_RAD


def numeric_jacobian(q: np.ndarray) -> np.ndarray:
    """ds/dq by central differences of the numpy model (8 x 6)."""
    cols = []
    for j in range(6):
        h = 1e-3 if j < 3 else 1e-6  # mm, rad: truncation O(h^2 |s'''|) ~ 1e-10 relative
        e = np.zeros(6)
        e[j] = h
        cols.append((strokes(q + e) - strokes(q - e)) / (2 * h))
    return np.array(cols).T


@pytest.mark.parametrize("q", POSES[3:], ids=lambda q: np.array2string(q, precision=3))
def test_jacobian_against_finite_differences(q: np.ndarray) -> None:
    """The DOF forces are A(q)^T f: a unit force on actuator i alone gives row i of the
    Jacobian at the present pose, which must be the finite-difference ds/dq there (the
    moments are conjugate to the rotations RX, RY, RZ of R = Rz Ry Rx)."""
    s = strokes(q)
    jac = numeric_jacobian(q)
    for i in range(8):
        forces = {f"Force {k + 1}": (1.0 if k == i else 0.0) for k in range(8)}
        out = run_script("strokes_to_dof", 40, stroke_inputs(s) | forces)
        row = np.array([out[n][-1] for n in ("FX", "FY", "FZ", "MX", "MY", "MZ")])
        # differences of 3-4 m lengths over h: rounding ~ 1e-12 mm / h, 1e-6 relative at most
        np.testing.assert_allclose(row[:3], jac[i, :3], rtol=0, atol=1e-7)
        np.testing.assert_allclose(row[3:], jac[i, 3:], rtol=1e-6, atol=1e-3)


def test_jacobian_differs_from_the_reference_pose() -> None:
    """At a rotated pose the moment arms are not the reference ones (the test above would
    pass with A0 otherwise): RZ = 20 mrad changes the X actuators' arm about Z by ~ 2 %."""
    q = POSES[3]
    jac, jac0 = numeric_jacobian(q), numeric_jacobian(np.zeros(6))
    assert np.max(np.abs(jac - jac0)) > 10.0  # mm of moment arm


def test_load_cells_balance_and_do_not_warp() -> None:
    """actuator_loads.calc: the shares f balance the DOF force (A0^T f = F at the reference
    pose, Q = A0^T f fed back) and have no warp (f in the range of A0: the part in the null
    space of A0^T, which no DOF sees, is zero)."""
    b, p = geometry()
    del b, p
    jac0 = numeric_jacobian(np.zeros(6))
    force = np.array([300.0, -150.0, 1200.0, 2.0e5, -1.5e5, 8.0e4])
    inputs = {n: float(v) for n, v in zip(("FX", "FY", "FZ", "MX", "MY", "MZ"), force, strict=True)}
    inputs |= {n: 0.0 for n in ("QX", "QY", "QZ", "QMX", "QMY", "QMZ")}
    inputs |= {f"Friction {i + 1}": 0.0 for i in range(8)}
    out = run_script("actuator_loads", 1, inputs)
    f = np.array([out[f"Share {i + 1}"][-1] for i in range(8)])
    np.testing.assert_allclose(jac0.T @ f, force, rtol=1e-7)  # the FD Jacobian's own 1e-8
    null = np.linalg.svd(jac0.T)[2][6:]  # the two warp patterns
    assert np.max(np.abs(null @ f)) < 1e-6 * np.max(np.abs(f))


@pytest.mark.parametrize("level", [0.0, 0.5, 1.0, 2.0])
def test_friction_level_scales_the_friction_in_the_load_cells(level: float) -> None:
    """"Load i" = share + level x friction: 0 removes the friction exactly."""
    friction = [3.0, -2.0, 1.5, -4.0, 0.5, 2.5, -1.0, 6.0]
    inputs = {n: 0.0 for n in ("FX", "FY", "FZ", "MX", "MY", "MZ", "QX", "QY", "QZ", "QMX",
                                "QMY", "QMZ")}
    inputs |= {f"Friction {i + 1}": friction[i] for i in range(8)}
    out = run_script("actuator_loads", 1, inputs, level=level)
    for i in range(8):
        assert out[f"Load {i + 1}"][-1] == level * friction[i]
