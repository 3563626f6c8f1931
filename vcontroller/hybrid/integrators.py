"""Hybrid-simulation integrators: one model step per call, the experimental force by callback.

Equation of motion of the numerical substructure (docs/model-file.md, "Integrators"):
``M a + C v + K d + r(d) = f(t)``, where ``r`` is the experimental substructure's restoring
force, known only by imposing a displacement and measuring (``measure``).  Each scheme is
written once, plainly, as a linear map of its state; ``make_integrator`` turns that map into
precomputed matrices (found by applying the plain step to unit vectors) acting on one buffer
[state, trial, measured force, ground acceleration now and next]: an explicit step is one
trial, two small copies and one matrix-vector product giving the next state and the next
trial at once (a 164k-step run must take about a second).

Schemes (plant-models.md §5.1): central difference (explicit Newmark, beta = 0, gamma = 1/2),
Chen-Ricles (CR), alpha-OS as OpenSees's ``AlphaOS`` (alpha in [2/3, 1], beta = (2 - alpha)^2/4,
gamma = 3/2 - alpha, the element evaluated at the predictor displacement at t + alpha dt, the
initial-stiffness correction of the previous step), KR-alpha (Kolay-Ricles, rho_inf) and the
implicit Newmark average-acceleration rule with a fixed number of trial/measure passes.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from operator import itemgetter

import numpy as np

from vcontroller.hybrid.model import INTEGRATOR_NAMES, HybridModel

__all__ = ["INTEGRATOR_TYPES", "Integrator", "Measure", "amplification", "make_integrator"]

Measure = Callable[[np.ndarray], np.ndarray]
INTEGRATOR_TYPES: tuple[str, ...] = INTEGRATOR_NAMES


class Integrator:
    """The state of one scheme on one model; ``start`` once, then ``step`` per model step.

    ``d``, ``v``, ``a`` are the current displacement, velocity and acceleration: views of a
    buffer the next steps overwrite, so copy them to keep them.  ``t`` is the model time,
    ``trial`` the displacement last imposed through ``measure`` and ``force`` what it returned.
    """

    def __init__(self, kind: str, mass: np.ndarray, damping: np.ndarray, stiffness: np.ndarray,
                 k_experimental: np.ndarray, dt: float, accel: np.ndarray | None,
                 influence: np.ndarray, d0: np.ndarray, v0: np.ndarray, alpha: float = 1.0,
                 rho_inf: float = 1.0, iterations: int = 1) -> None:
        self.type = kind
        self.n = n = mass.shape[0]
        self.dt = dt
        self.iterations = iterations if kind == "newmark" else 1
        self._d0 = np.array(d0, dtype=float)
        self._v0 = np.array(v0, dtype=float)
        self._mass, self._damping, self._stiffness = mass, damping, stiffness
        self._minv = np.linalg.inv(mass)
        self._mi = mass @ np.asarray(influence, dtype=float)  # f = -M i ag
        self._accel = accel if accel is not None and np.any(accel) else None
        plain = _PLAIN[kind](mass, damping, stiffness, k_experimental, dt, alpha, rho_inf)
        self._plain = plain
        self.size = size = plain.size
        # The buffer z = [s, u, r, ag_k, ag_k+1]: u = P s is the step's trial, and one product
        # G z gives the next state and, below it, the next step's trial P G z.
        width = size + 2 * n + 2
        self._us = slice(size, size + n)
        self._rs = slice(size + n, size + 2 * n)
        self._fs = slice(size + 2 * n, width)
        self._ps = np.zeros((n, size))
        g = np.zeros((size, width))
        eye = np.eye(width)
        self._newmark = newmark = kind == "newmark"
        zn = np.zeros(n)
        for j in range(size):
            self._ps[:, j] = plain.trial(eye[j, :size])
        for j in range(width):
            s, r = eye[j, :size], eye[j, self._rs]
            f0, f1 = -self._mi * eye[j, size + 2 * n], -self._mi * eye[j, size + 2 * n + 1]
            if newmark:  # the last trial enters through Gx below
                g[:, j] = plain.update(s, zn, r, f0, f1) if j < size or j >= size + n else 0.0
            else:  # the trial is P s, already in the s columns
                g[:, j] = plain.update(s, self._ps @ s, r, f0, f1) if (
                    j < size or j >= size + n) else 0.0
        self._g = g
        self._g_ext = np.vstack([g, self._ps @ g])
        if newmark:
            # later trials x_(i+1) = X z + Xx x_i (z holds the last r), the state G z + Gx x
            self._x = np.zeros((n, width))
            self._xx = np.zeros((n, n))
            self._gx = np.zeros((size, n))
            for j in range(width):
                if self._us.start <= j < self._us.stop:
                    continue
                s, r = eye[j, :size], eye[j, self._rs]
                self._x[:, j] = plain.next_trial(s, zn, r, -self._mi * eye[j, size + 2 * n + 1])
            for j in range(n):
                e = np.eye(n)[:, j]
                self._xx[:, j] = plain.next_trial(np.zeros(size), e, zn, zn)
                self._gx[:, j] = plain.update(np.zeros(size), e, zn, zn, zn)
        self._z = np.zeros(width)
        self._z_next = np.zeros(width)
        self._pairs = (None if self._accel is None
                       else np.column_stack([self._accel[:-1], self._accel[1:]]))
        self.t = 0.0
        self.step_count = 0
        self.trial = np.zeros(n)
        self.force = np.zeros(n)

    # -- the state, as the interface names it
    @property
    def s(self) -> np.ndarray:
        """The scheme's whole state [d, v, a, extra...] (a view)."""
        return self._z[: self.size]

    @s.setter
    def s(self, value: np.ndarray) -> None:
        self._z[: self.size] = value
        self._z[self._us] = self._ps @ self._z[: self.size]

    @property
    def d(self) -> np.ndarray:
        return self._z[: self.n]

    @property
    def v(self) -> np.ndarray:
        return self._z[self.n : 2 * self.n]

    @property
    def a(self) -> np.ndarray:
        return self._z[2 * self.n : 3 * self.n]

    def start(self, measure: Measure) -> None:
        """Impose the initial displacement and find the initial acceleration from equilibrium."""
        d0, v0 = self._d0, self._v0
        r0 = np.array(measure(d0.copy()), dtype=float)
        f0 = -self._mi * self._accel[0] if self._accel is not None else 0.0
        a0 = self._minv @ (f0 - self._damping @ v0 - self._stiffness @ d0 - r0)
        self._z[:] = 0.0
        self.s = self._plain.initial(d0, v0, a0, r0)
        self.trial, self.force = d0.copy(), r0
        self.t = 0.0
        self.step_count = 0

    def step(self, measure: Measure) -> None:
        """One model step of dt: one trial (``iterations`` for newmark), then the new state.

        ``measure`` gets a view of the integrator's buffer: it must copy the trial to keep it.
        """
        z = self._z
        k = self.step_count
        u = z[self._us]
        r = measure(u)
        z[self._rs] = r
        if self._pairs is not None:
            z[self._fs] = self._pairs[k] if k < len(self._pairs) else 0.0
        nxt = self._z_next
        if self._newmark:
            for _ in range(self.iterations - 1):
                u = self._x.dot(z) + self._xx.dot(u)
                r = measure(u)
                z[self._rs] = r
            top = nxt[: self.size]
            np.dot(self._g, z, out=top)
            top += self._gx.dot(u)
            nxt[self._us] = self._ps.dot(top)
        else:
            np.dot(self._g_ext, z, out=nxt[: self.size + self.n])
        self._z, self._z_next = nxt, z
        self.trial, self.force = u, r
        self.step_count = k + 1
        self.t = self.step_count * self.dt

    def stepper(self, dofs: Sequence[int],
                measure_at: Callable[[tuple[float, ...]], Sequence[float]]
                ) -> Callable[[], list[float]] | None:
        """``step`` for a model whose measured forces act at ``dofs`` only (a rehearsal's
        experimental DOFs), without numpy calls on tiny arrays; None for ``newmark``.

        ``measure_at(values)`` gets the trial, then the velocity, then the acceleration at
        ``dofs`` as one tuple of floats, and returns the forces there.  The returned
        ``step()`` does what ``step`` does with the same buffers and the same product
        (``ndarray.dot``, np.dot's C code: the same numbers, to the bit), stores the forces
        and ground accelerations as scalars, and returns the new ``[state, next trial]`` as
        a list (``d`` first).
        Call it after ``start``; ``trial`` and ``force`` are then views of the buffers.
        """
        if self._newmark:
            return None
        n, size = self.n, self.size
        us0, rs0, fs0 = size, size + n, size + 2 * n
        dofs = list(dofs)
        get = itemgetter(*[us0 + i for i in dofs], *[n + i for i in dofs],
                         *[2 * n + i for i in dofs])
        slots = [rs0 + i for i in dofs]
        bufs = []
        for z in (self._z, self._z_next):
            z[self._rs] = 0.0  # the force is zero away from dofs; only they are stored below
            bufs.append((z, z[: size + n], z[self._us], z[self._rs]))
        dot, dt = self._g_ext.dot, self.dt  # np.dot's own code, without its dispatcher
        accel = self._accel.tolist() if self._accel is not None else None
        pairs = len(self._pairs) if self._pairs is not None else 0
        one = slots[0] if len(slots) == 1 else None
        cur = bufs[0]
        nxt_ = bufs[1]
        state = cur[1].tolist()

        def step() -> list[float]:
            nonlocal cur, nxt_, state
            z = cur[0]
            k = self.step_count
            q = measure_at(get(state))
            if one is not None:
                z[one] = q[0]
            else:
                for j, f in zip(slots, q, strict=True):
                    z[j] = f
            if accel is not None:
                if k < pairs:
                    z[fs0] = accel[k]
                    z[fs0 + 1] = accel[k + 1]
                else:
                    z[fs0] = 0.0
                    z[fs0 + 1] = 0.0
            top = nxt_[1]
            dot(z, top)
            self._z, self._z_next = nxt_[0], z
            self.trial, self.force = cur[2], cur[3]
            cur, nxt_ = nxt_, cur
            self.step_count = k = k + 1
            self.t = k * dt
            state = top.tolist()
            return state

        return step


# ------------------------------------------------------------------ the schemes, plainly
class _Scheme:
    """One scheme as linear maps of its state s = [d, v, a, extra...]."""

    size: int

    def __init__(self, m: np.ndarray, c: np.ndarray, k: np.ndarray, ke: np.ndarray,
                 dt: float, alpha: float, rho_inf: float) -> None:
        self.n = m.shape[0]
        self.m, self.c, self.k, self.ke, self.dt = m, c, k, ke, dt
        self.alpha, self.rho = alpha, rho_inf
        self.size = 3 * self.n
        self.setup()

    def setup(self) -> None:
        pass

    def split(self, s: np.ndarray) -> tuple[np.ndarray, ...]:
        n = self.n
        return tuple(s[i * n : (i + 1) * n] for i in range(self.size // n))

    def initial(self, d0: np.ndarray, v0: np.ndarray, a0: np.ndarray,
                r0: np.ndarray) -> np.ndarray:
        return np.concatenate([d0, v0, a0])

    def trial(self, s: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def update(self, s: np.ndarray, u: np.ndarray | None, r: np.ndarray, f0: np.ndarray,
               f1: np.ndarray) -> np.ndarray:
        raise NotImplementedError


class _CentralDifference(_Scheme):
    """Explicit Newmark (beta = 0, gamma = 1/2): d' = d + dt v + dt^2/2 a, then equilibrium."""

    def setup(self) -> None:
        self.lhs = np.linalg.inv(self.m + 0.5 * self.dt * self.c)

    def trial(self, s: np.ndarray) -> np.ndarray:
        d, v, a = self.split(s)
        return d + self.dt * v + 0.5 * self.dt**2 * a

    def update(self, s, u, r, f0, f1):
        _d, v, a = self.split(s)
        dt = self.dt
        a1 = self.lhs @ (f1 - self.k @ u - r - self.c @ (v + 0.5 * dt * a))
        return np.concatenate([u, v + 0.5 * dt * (a + a1), a1])


class _ChenRicles(_Scheme):
    """CR: v' = v + dt a1 a, d' = d + dt v + dt^2 a2 a, a1 = a2 = 4 (4M + 2 dt C + dt^2 K0)^-1 M."""

    def setup(self) -> None:
        dt = self.dt
        k0 = self.k + self.ke
        self.a1 = 4.0 * np.linalg.solve(4 * self.m + 2 * dt * self.c + dt**2 * k0, self.m)
        self.minv = np.linalg.inv(self.m)

    def trial(self, s):
        d, v, a = self.split(s)
        return d + self.dt * v + self.dt**2 * (self.a1 @ a)

    def update(self, s, u, r, f0, f1):
        _d, v, a = self.split(s)
        v1 = v + self.dt * (self.a1 @ a)
        a1 = self.minv @ (f1 - self.c @ v1 - self.k @ u - r)
        return np.concatenate([u, v1, a1])


class _AlphaOS(_Scheme):
    """OpenSees AlphaOS: predictor at t + dt, element at the predictor at t + alpha dt,
    linear correction with the initial stiffness K_I = K + K_e (also for the step before)."""

    def setup(self) -> None:
        al, dt = self.alpha, self.dt
        self.beta = (2.0 - al) ** 2 / 4.0
        self.gamma = 1.5 - al
        self.ki = self.k + self.ke
        self.lhs = np.linalg.inv(self.m + al * self.gamma * dt * self.c
                                 + al * self.beta * dt**2 * self.ki)
        self.size = 4 * self.n  # extra: the predictor displacement of the step before

    def initial(self, d0, v0, a0, r0):
        return np.concatenate([d0, v0, a0, d0])

    def predict(self, s):
        d, v, a, _ = self.split(s)
        dt = self.dt
        return (d + dt * v + (0.5 - self.beta) * dt**2 * a, v + (1.0 - self.gamma) * dt * a)

    def trial(self, s):
        dp = self.split(s)[3]
        return (1.0 - self.alpha) * dp + self.alpha * self.predict(s)[0]

    def update(self, s, u, r, f0, f1):
        d, v, _a, dp = self.split(s)
        al, dt = self.alpha, self.dt
        dt_p, vt_p = self.predict(s)
        v_al = (1.0 - al) * v + al * vt_p
        rhs = ((1.0 - al) * f0 + al * f1 - self.k @ u - r - self.c @ v_al
               - (1.0 - al) * (self.ki @ (d - dp)))
        a1 = self.lhs @ rhs
        return np.concatenate([dt_p + self.beta * dt**2 * a1, vt_p + self.gamma * dt * a1,
                               a1, dt_p])


class _KRAlpha(_Scheme):
    """KR-alpha (Kolay-Ricles): explicit d and v, then M[(I - a3) a' + a3 a] + C v_{1-af}
    + K d_{1-af} + r_{1-af} = f_{1-af} with the model-based a1, a2, a3 (plant-models.md §5.1)."""

    def setup(self) -> None:
        rho, dt, m = self.rho, self.dt, self.m
        self.af = rho / (rho + 1.0)
        self.am = (2 * rho**3 + rho**2 - 1.0) / (rho**3 + rho**2 + rho + 1.0)
        self.gamma = 0.5 - self.am + self.af
        self.beta = 0.25 * (1.0 - self.am + self.af) ** 2
        k0 = self.k + self.ke
        big = m + self.gamma * dt * self.c + self.beta * dt**2 * k0
        self.a1 = np.linalg.solve(big, m)
        self.a2 = (0.5 + self.gamma) * self.a1
        self.a3 = np.linalg.solve(big, self.am * m + self.af * self.gamma * dt * self.c
                                  + self.af * self.beta * dt**2 * k0)
        self.lhs = np.linalg.inv(m @ (np.eye(self.n) - self.a3))
        self.size = 4 * self.n  # extra: the restoring force of the step before

    def initial(self, d0, v0, a0, r0):
        return np.concatenate([d0, v0, a0, r0])

    def trial(self, s):
        d, v, a, _ = self.split(s)
        return d + self.dt * v + self.dt**2 * (self.a2 @ a)

    def update(self, s, u, r, f0, f1):
        d, v, a, r0 = self.split(s)
        af = self.af
        v1 = v + self.dt * (self.a1 @ a)
        rhs = ((1 - af) * f1 + af * f0 - self.m @ (self.a3 @ a)
               - self.c @ ((1 - af) * v1 + af * v) - self.k @ ((1 - af) * u + af * d)
               - (1 - af) * r - af * r0)
        return np.concatenate([u, v1, self.lhs @ rhs, r])


class _Newmark(_Scheme):
    """Implicit average acceleration (beta = 1/4, gamma = 1/2), fixed trial/measure passes.

    Each pass linearises the experimental force about the last trial with K_e:
    r(d) ~ r_i + K_e (d - x_i), solves for a' and gives the next trial x_{i+1} = d~ + dt^2/4 a'.
    The last pass's linearised solution is the step's state (one pass is the Newmark
    operator-splitting method, alpha-OS with alpha = 1).
    """

    def setup(self) -> None:
        dt = self.dt
        self.lhs = np.linalg.inv(self.m + 0.5 * dt * self.c + 0.25 * dt**2 * (self.k + self.ke))

    def predict(self, s):
        d, v, a = self.split(s)
        dt = self.dt
        return d + dt * v + 0.25 * dt**2 * a, v + 0.5 * dt * a

    def trial(self, s):
        return self.predict(s)[0]

    def solve(self, s, x, r, f1):
        dp, vp = self.predict(s)
        a1 = self.lhs @ (f1 - self.c @ vp - self.k @ dp - r - self.ke @ (dp - x))
        return dp, vp, a1

    def next_trial(self, s, x, r, f1):
        dp, _, a1 = self.solve(s, x, r, f1)
        return dp + 0.25 * self.dt**2 * a1

    def update(self, s, u, r, f0, f1):
        x = u if u is not None else np.zeros(self.n)
        dp, vp, a1 = self.solve(s, x, r, f1)
        return np.concatenate([dp + 0.25 * self.dt**2 * a1, vp + 0.5 * self.dt * a1, a1])


_PLAIN: dict[str, type[_Scheme]] = {
    "central-difference": _CentralDifference,
    "chen-ricles": _ChenRicles,
    "alpha-os": _AlphaOS,
    "kr-alpha": _KRAlpha,
    "newmark": _Newmark,
}


def make_integrator(model: HybridModel, k_experimental: np.ndarray | None = None) -> Integrator:
    """The model's integrator; ``k_experimental`` (n x n) is the experimental part's initial
    stiffness estimate the model-based schemes use (zeros when unknown)."""
    n = model.n
    ke = np.zeros((n, n)) if k_experimental is None else np.asarray(k_experimental, float)
    if ke.shape != (n, n):
        raise ValueError(f"k_experimental must be {n} x {n}, got {ke.shape}")
    spec = model.integrator
    if not np.all(np.isfinite(ke)):
        raise ValueError("k_experimental must be finite")
    try:
        return Integrator(spec.type, model.mass, model.damping, model.stiffness, ke, spec.dt,
                          model.excitation.accel, model.excitation.influence,
                          model.excitation.initial_displacement,
                          model.excitation.initial_velocity, alpha=spec.alpha,
                          rho_inf=spec.rho_inf, iterations=spec.iterations)
    except np.linalg.LinAlgError:
        raise ValueError(f"{spec.type}: its step matrix is singular for this model (mass, "
                         f"damping, dt and the experimental stiffness estimate)") from None


def amplification(type: str, omega_dt: float, zeta: float = 0.0, **params: float) -> np.ndarray:
    """The one-step amplification matrix of a scheme on a free SDOF, for tests and docs.

    The oscillator has m = 1, dt = 1, k = omega_dt^2, c = 2 zeta omega_dt.  ``params``:
    ``alpha``, ``rho_inf``, ``iterations`` as in ``[integrator]``; ``experimental`` (the
    fraction of k carried by the measured spring, default 1) and ``estimate`` (k_e used by
    the model-based schemes, as a fraction of the true k_e, default 1: exact).  The matrix
    acts on the scheme's state (d, v, a and its extra entries); the spectral radius is its
    largest |eigenvalue|, and the period follows from the angle of the complex pair.
    """
    if type not in _PLAIN:
        raise ValueError(f"unknown integrator {type!r}; one of {', '.join(INTEGRATOR_TYPES)}")
    frac = float(params.get("experimental", 1.0))
    k = omega_dt**2
    ke_true = frac * k
    m = np.eye(1)
    integ = Integrator(type, m, np.array([[2.0 * zeta * omega_dt]]),
                       np.array([[k - ke_true]]),
                       np.array([[ke_true * float(params.get("estimate", 1.0))]]), 1.0, None,
                       np.ones(1), np.zeros(1), np.zeros(1), alpha=float(params.get("alpha", 1.0)),
                       rho_inf=float(params.get("rho_inf", 1.0)),
                       iterations=int(params.get("iterations", 1)))

    def measure(u: np.ndarray) -> np.ndarray:
        return ke_true * u

    cols = []
    for j in range(integ.size):
        integ.s = np.eye(integ.size)[:, j]
        integ.step_count = 0
        integ.step(measure)
        cols.append(integ.s.copy())
    return np.column_stack(cols)
