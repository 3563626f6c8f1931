"""The reference response: the full structure (numerical + ``[reference]``) solved exactly.

For J4-J9 the hybrid run is compared with the structure it stands for.  The structure is
linear and the ground acceleration is linear between model steps (the motion is resampled by
linear interpolation), so the state-space solution with a first-order hold is exact at every
step: x_{k+1} = Phi x_k + G1 u_k + G2 (u_{k+1} - u_k), Phi = expm(A dt), from one matrix
exponential of an augmented matrix; the recurrence runs per mode through scipy's lfilter.
The external force is the model's (``HybridModel.external_force``), so an ideal station
reproduces the reference to the integrator's accuracy (docs/model-file.md, "Reference").
"""

from __future__ import annotations

import numpy as np

from vcontroller.hybrid.model import HybridModel

__all__ = ["reference_response", "state_space_response"]


def state_space_response(mass: np.ndarray, damping: np.ndarray, stiffness: np.ndarray,
                         dt: float, nsteps: int, load: np.ndarray | None,
                         d0: np.ndarray, v0: np.ndarray) -> dict[str, np.ndarray]:
    """Exact FOH response of M a + C v + K d = load_k * p at the steps (``load``: (N+1, n)).

    Returns time (N+1,), displacement, velocity and acceleration (N+1, n).
    """
    from scipy.linalg import expm
    from scipy.signal import lfilter

    n = mass.shape[0]
    minv = np.linalg.inv(mass)
    a_mat = np.zeros((2 * n, 2 * n))
    a_mat[:n, n:] = np.eye(n)
    a_mat[n:, :n] = -minv @ stiffness
    a_mat[n:, n:] = -minv @ damping
    b_mat = np.vstack([np.zeros((n, n)), minv])  # input: the force vector
    aug = np.zeros((4 * n, 4 * n))
    aug[: 2 * n, : 2 * n] = a_mat * dt
    aug[: 2 * n, 2 * n : 3 * n] = b_mat * dt
    aug[2 * n : 3 * n, 3 * n :] = np.eye(n)
    big = expm(aug)
    phi = big[: 2 * n, : 2 * n]
    g1 = big[: 2 * n, 2 * n : 3 * n]
    g2 = big[: 2 * n, 3 * n :]
    x0 = np.concatenate([d0, v0]).astype(float)
    steps = nsteps + 1
    if load is None:
        drive = np.zeros((nsteps, 2 * n))
        load = np.zeros((steps, n))
    else:
        load = np.asarray(load, dtype=float)[:steps]
        drive = load[:-1] @ (g1 - g2).T + load[1:] @ g2.T
    lam, vec = np.linalg.eig(phi)
    if np.linalg.cond(vec) < 1e8:
        inv = np.linalg.inv(vec)
        q_drive = drive @ inv.T  # (N, 2n) modal inputs
        q = np.empty((steps, 2 * n), dtype=complex)
        q0 = inv @ x0
        for i in range(2 * n):
            # q_{k+1} = lam q_k + h_k from q_0: the filter's state before h_0 is lam q_0
            q[0, i] = q0[i]
            q[1:, i] = lfilter([1.0], [1.0, -lam[i]], q_drive[:, i],
                               zi=[lam[i] * q0[i]])[0]
        x = (q @ vec.T).real
    else:  # a defective (e.g. critically damped) phi: step it directly
        x = np.empty((steps, 2 * n))
        x[0] = x0
        for k in range(nsteps):
            x[k + 1] = phi @ x[k] + drive[k]
    disp, vel = x[:, :n], x[:, n:]
    acc = (load - vel @ damping.T - disp @ stiffness.T) @ minv.T
    return {"time": np.arange(steps) * dt, "displacement": disp, "velocity": vel,
            "acceleration": acc}


def reference_response(model: HybridModel) -> dict[str, np.ndarray] | None:
    """The full structure's response under the model's excitation, or None without
    ``[reference]``; keys as ``state_space_response``."""
    full = model.full_structure()
    if full is None:
        return None
    mass, damping, stiffness = full
    load = model.external_forces() if model.excitation.accel is not None else None
    ex = model.excitation
    return state_space_response(mass, damping, stiffness, model.integrator.dt, model.nsteps,
                                load, ex.initial_displacement, ex.initial_velocity)
