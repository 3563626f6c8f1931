"""The station's discrete PIDF and the loop it closes around a fitted plant (docs/tuning.md).

The controller is the one vcontroller/station/codegen.py generates, tick by tick:

    e_k  = r_k - y_{k-1}                      (the feedback read is the last tick's sensor)
    u_k  = P e_k + I T sum_{j<=k} e_j - D (y_{k-1} - y_{k-2})/T + F (r_k - r_{k-1})/T
    lp_k = lp_{k-1} + a (u_k - lp_{k-1}),     a = 1 - exp(-2 pi f_lp T)   (forward-loop filter)
    Output_k = polarity * lp_k, clamped at +-10 V

so, with z^-1 one tick, the loop gain is ``pol Lp(z) Cy(z) z^-1 G(z)`` where G is the plant
from valve Output to the recorded feedback.  Polynomials here are in powers of z^-1
(``c[0] + c[1] z^-1 + ...``), as vcontroller/ident/estimate.py fits them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "RAMP_S", "STEP_S", "Gains", "Loop", "Plant", "StepMetrics", "bandwidth",
    "controller_polys", "margins_from_frf", "step_input", "step_metrics",
]

STEP_S = 1.0  # seconds of a predicted step / ramp response
RAMP_S = 0.05  # the ramp a hybrid port plays (ports.ramp_time of the shipped stations)


@dataclass(frozen=True, slots=True)
class Gains:
    """One control mode's PIDF and forward-loop filter (lowpass 0: off)."""

    P: float
    I: float = 0.0
    D: float = 0.0
    F: float = 0.0
    lowpass: float = 0.0

    def as_dict(self) -> dict[str, float]:
        return {"P": self.P, "I": self.I, "D": self.D, "F": self.F, "lowpass": self.lowpass}


@dataclass(frozen=True, slots=True)
class Plant:
    """G(z) = z^-delay_ticks num(z^-1) / den(z^-1): valve Output (V) -> feedback."""

    num: np.ndarray
    den: np.ndarray
    delay_ticks: int
    rate: float

    def frf(self, f: np.ndarray) -> np.ndarray:
        z1 = np.exp(-2j * np.pi * np.asarray(f, float) / self.rate)
        return (z1 ** self.delay_ticks) * np.polyval(self.num[::-1], z1) / np.polyval(
            self.den[::-1], z1)

    def zinv_num(self) -> np.ndarray:
        return np.concatenate([np.zeros(self.delay_ticks), self.num])


def _pm(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a + b for polynomials in z^-1 of different lengths (a design evaluates thousands)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    if len(a) < len(b):
        a, b = b, a
    out = a.copy()
    out[:len(b)] += b
    return out


def controller_polys(g: Gains, rate: float, on: str) -> tuple[np.ndarray, np.ndarray]:
    """(num, den) of the PIDF acting on the feedback (``on="y"``: P, I, D) or on the
    command (``on="r"``: P, I, F), the forward-loop filter included."""
    T = 1.0 / rate
    diff = np.array([1.0, -1.0])
    rate_gain = g.D if on == "y" else g.F
    if g.I:
        num = _pm(_pm(g.P * diff, np.array([g.I * T])), rate_gain * rate * np.convolve(diff, diff))
        den = diff.copy()
    else:
        num = _pm(np.array([g.P]), rate_gain * rate * diff)
        den = np.array([1.0])
    if g.lowpass > 0:
        a = 1.0 - math.exp(-2.0 * math.pi * g.lowpass / rate)
        num = a * num
        den = np.convolve(den, [1.0, -(1.0 - a)])
    return num, den


@dataclass
class Loop:
    """The closed loop of a plant and a PIDF: loop gain L and command -> feedback T."""

    plant: Plant
    gains: Gains
    polarity: float = 1.0
    _cache: tuple | None = field(default=None, init=False, repr=False, compare=False)

    def _parts(self):
        """(loop num, loop den, closed-loop num, closed-loop den, command den), computed once
        per loop (a design asks each loop for its step, ramp, FRFs and poles)."""
        c = self._cache
        if c is None or not (c[0] is self.plant and c[1] == self.gains
                             and c[2] == self.polarity):
            c = self._cache = (self.plant, self.gains, self.polarity, self._compute_parts())
        return c[3]

    def _compute_parts(self):
        g, p = self.gains, self.plant
        ny, dy = controller_polys(g, p.rate, "y")
        nr, dr = controller_polys(g, p.rate, "r")  # same denominator as dy
        bg, ag = p.zinv_num(), p.den
        lnum = self.polarity * np.convolve(np.convolve(ny, [0.0, 1.0]), bg)
        lden = np.convolve(dy, ag)
        tnum = self.polarity * np.convolve(nr, bg)
        tden = _pm(lden, lnum)
        return lnum, lden, tnum, tden, dr

    def poles(self) -> np.ndarray:
        return np.roots(np.trim_zeros(self._parts()[3], "b"))

    def stable(self) -> bool:
        p = self.poles()
        return bool(len(p) == 0 or np.max(np.abs(p)) < 1.0 - 1e-9)

    def response(self, r: np.ndarray) -> np.ndarray:
        """The feedback's response to the command samples r (linear: no valve clamp)."""
        from scipy.signal import lfilter

        _, _, tnum, tden, _ = self._parts()
        return lfilter(tnum, tden, r)

    def loop_frf(self, f: np.ndarray) -> np.ndarray:
        lnum, lden, *_ = self._parts()
        z1 = np.exp(-2j * np.pi * np.asarray(f, float) / self.plant.rate)
        return np.polyval(lnum[::-1], z1) / np.polyval(lden[::-1], z1)

    def closed_frf(self, f: np.ndarray) -> np.ndarray:
        _, _, tnum, tden, _ = self._parts()
        z1 = np.exp(-2j * np.pi * np.asarray(f, float) / self.plant.rate)
        return np.polyval(tnum[::-1], z1) / np.polyval(tden[::-1], z1)

    def control_tfs(self):
        """(L, T) as python-control discrete transfer functions (dt = 1/rate)."""
        import control

        lnum, lden, tnum, tden, _ = self._parts()
        dt = 1.0 / self.plant.rate

        def tf(b, a):
            n = max(len(b), len(a))
            return control.tf(np.pad(b, (0, n - len(b))), np.pad(a, (0, n - len(a))), dt)

        return tf(lnum, lden), tf(tnum, tden)


def step_input(rate: float, amplitude: float = 1.0, ramp_s: float = 0.0,
               seconds: float = STEP_S) -> np.ndarray:
    """A step (ramp_s 0) or a ramp to ``amplitude`` over ramp_s, then held, as the station's
    ramp source plays it (the first point one tick after the start)."""
    n = round(seconds * rate)
    k = np.arange(1, n + 1, dtype=float)
    m = max(1, round(ramp_s * rate))
    return amplitude * np.minimum(k / m, 1.0) if ramp_s > 0 else np.full(n, amplitude)


@dataclass
class StepMetrics:
    """Overshoot (% of the step), 10-90 % rise time (s) and the lag at half the step (s)."""

    overshoot_pct: float
    rise_s: float
    lag_s: float


def step_metrics(r: np.ndarray, y: np.ndarray, rate: float, amplitude: float,
                 y0: float = 0.0) -> StepMetrics:
    """What the 793's tuning display reads off a step or ramp response about level y0."""
    d = (np.asarray(y, float) - y0) / amplitude
    rn = (np.asarray(r, float) - y0) / amplitude if len(r) else np.zeros(0)
    final = 1.0
    over = max(0.0, float(np.max(d)) - final) * 100.0
    i10 = np.flatnonzero(d >= 0.1)
    i90 = np.flatnonzero(d >= 0.9)
    rise = (i90[0] - i10[0]) / rate if len(i10) and len(i90) else math.inf
    half_y = np.flatnonzero(d >= 0.5)
    half_r = np.flatnonzero(rn >= 0.5)
    lag = (half_y[0] - half_r[0]) / rate if len(half_y) and len(half_r) else math.inf
    return StepMetrics(over, float(rise), float(lag))


def bandwidth(f: np.ndarray, H: np.ndarray) -> float | None:
    """First frequency where |H| falls below -3 dB of its low-frequency value."""
    m = np.abs(H) / max(abs(H[0]), 1e-300)
    below = np.flatnonzero(m < 1.0 / math.sqrt(2.0))
    if not len(below) or below[0] == 0:
        return None
    k = int(below[0])
    f0, f1, m0, m1 = f[k - 1], f[k], m[k - 1], m[k]
    return float(f0 + (m0 - 1 / math.sqrt(2)) * (f1 - f0) / (m0 - m1))


def margins_from_frf(f: np.ndarray, Lf: np.ndarray) -> tuple[float, float, float, float]:
    """(gain margin dB, phase margin deg, phase crossover Hz, gain crossover Hz) of a loop
    gain sampled on f (the first crossings; inf where there is none)."""
    mag = np.abs(Lf)
    ph = np.unwrap(np.angle(Lf))
    gm, pm, fpc, fgc = math.inf, math.inf, math.inf, math.inf
    c = np.flatnonzero((mag[:-1] >= 1.0) & (mag[1:] < 1.0))
    if len(c):
        k = int(c[0])
        t = (mag[k] - 1.0) / (mag[k] - mag[k + 1])
        fgc = float(f[k] + t * (f[k + 1] - f[k]))
        phk = ph[k] + t * (ph[k + 1] - ph[k])
        pm = float(180.0 + math.degrees(phk))
        pm = (pm + 180.0) % 360.0 - 180.0
    x = np.flatnonzero(np.diff(np.floor((ph + math.pi) / (2 * math.pi))) != 0)
    if len(x):
        k = int(x[0])
        target = (math.floor((ph[k] + math.pi) / (2 * math.pi))) * 2 * math.pi - math.pi
        t = (ph[k] - target) / (ph[k] - ph[k + 1]) if ph[k] != ph[k + 1] else 0.0
        fpc = float(f[k] + t * (f[k + 1] - f[k]))
        m = mag[k] + t * (mag[k + 1] - mag[k])
        gm = float(-20.0 * math.log10(max(m, 1e-300)))
    return gm, pm, fpc, fgc
