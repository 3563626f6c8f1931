"""FRF estimation and the fit of ``e^{−jωτ}·num(z⁻¹)/den(z⁻¹)`` (plant-models.md §3.2).

The FRF is H1 = S_uy/S_uu averaged over Hann windows (50 % overlap) that hold only valid
samples, each linearly detrended (DC offsets and drifts drop out), or, for a run whose input
is one sine, the least-squares sine-dwell ratio.  The fit minimises the relative complex error
weighted by γ²/(1−γ²), the inverse variance of H1 (Bendat & Piersol): a linear
Sanathanan–Koerner fit per delay on a grid, then Levenberg–Marquardt on delay and coefficients
together.  numpy only, so the command starts fast and needs no scipy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vcontroller.ident.data import IdentError, Run

__all__ = [
    "COARSE_BINS",
    "COHERENCE_MIN",
    "FRF",
    "MAX_FIT_BINS",
    "MAX_ORDER",
    "REFINE",
    "SINE_FRACTION",
    "SLOW_WINDOWS",
    "Fit",
    "delay_upper",
    "detrend",
    "detrend_rows",
    "fit_bins",
    "fit_order",
    "model_frf",
    "nrmse",
    "select_order",
    "settle_samples",
    "simulate",
    "sine_dwell",
    "welch",
    "window_length",
    "zpowers",
]

COHERENCE_MIN = 0.8  # bins at or above this coherence form the usable band
SINE_FRACTION = 0.95  # input variance one sinusoid must explain for a run to be a sine dwell
MAX_FIT_BINS = 400
MAX_ORDER = 4
COARSE_BINS = 100  # bins the orders are first ranked on
SLOW_WINDOWS = 4
REFINE = 5  # orders refined by Levenberg–Marquardt after the linear fit ranked them


@dataclass
class FRF:
    """Measured FRF: frequencies (Hz), H, coherence, and how many windows went into it."""

    f: np.ndarray
    H: np.ndarray
    coh: np.ndarray
    averages: int
    method: str  # "welch" or "sine dwell"
    window: int = 0  # samples per Welch window (0: sine dwells, no window)

    @property
    def weight(self) -> np.ndarray:
        c = np.clip(self.coh, 0.0, 0.9999)
        return c / (1.0 - c)


def detrend_rows(x: np.ndarray) -> np.ndarray:
    """Each row minus its least-squares straight line (offsets and drifts out)."""
    x = np.atleast_2d(x)
    n = x.shape[-1]
    t = np.arange(n) - (n - 1) / 2
    mean = x.mean(axis=-1, keepdims=True)
    slope = (x @ t)[..., None] / float(t @ t)
    return x - mean - slope * t


def detrend(x: np.ndarray) -> np.ndarray:
    return detrend_rows(x)[0]


def window_length(runs: list[Run]) -> int:
    """Hann window: about 2 s, halved until at least 8 windows fit in the valid data."""
    rate = runs[0].rate
    n = 1 << max(6, round(math.log2(max(rate * 2.0, 64))))
    while n > 64:
        count = sum(max(0, (b - a - n) // (n // 2) + 1) for r in runs for a, b in r.segments(n))
        if count >= 8:
            break
        n //= 2
    return n


def welch(runs: list[Run], nperseg: int) -> FRF:
    """H1 and coherence over every fully valid window of every run."""
    win = 0.5 - 0.5 * np.cos(2 * np.pi * np.arange(nperseg) / nperseg)  # periodic Hann
    step = nperseg // 2
    suu = syy = 0.0
    suy: complex | np.ndarray = 0.0
    count = 0
    for r in runs:
        for a, b in r.segments(nperseg):
            starts = np.arange(a, b - nperseg + 1, step)
            if not len(starts):
                continue
            idx = starts[:, None] + np.arange(nperseg)[None, :]
            U = np.fft.rfft(detrend_rows(r.u[idx]) * win, axis=1)
            Y = np.fft.rfft(detrend_rows(r.y[idx]) * win, axis=1)
            suu = suu + np.sum(np.abs(U) ** 2, axis=0)
            syy = syy + np.sum(np.abs(Y) ** 2, axis=0)
            suy = suy + np.sum(np.conj(U) * Y, axis=0)
            count += len(starts)
    if not count:
        raise IdentError(f"no stretch of {nperseg} valid samples: too little clean data")
    f = np.fft.rfftfreq(nperseg, 1.0 / runs[0].rate)
    with np.errstate(divide="ignore", invalid="ignore"):
        H = suy / suu
        coh = np.abs(suy) ** 2 / (suu * syy)
    coh = np.nan_to_num(coh, nan=0.0)
    H = np.nan_to_num(H, nan=0.0)
    return FRF(f[1:], H[1:], coh[1:], count, "welch", nperseg)


def _sine_fit(t: np.ndarray, x: np.ndarray, f: float) -> tuple[complex, float]:
    """(complex amplitude, explained fraction) of x ≈ Re(A e^{j2πft}) + c0 + c1 t."""
    w = 2 * np.pi * f
    tm = t - t.mean()
    M = np.column_stack([np.cos(w * t), -np.sin(w * t), np.ones_like(t), tm])
    coef, *_ = np.linalg.lstsq(M, x, rcond=None)
    resid = x - M @ coef
    base = x - M[:, 2:] @ coef[2:]
    total = float(np.dot(base, base))
    frac = 1.0 - float(np.dot(resid, resid)) / total if total > 0 else 0.0
    return complex(coef[0], coef[1]), frac


def _golden(fun, a: float, b: float, tol: float) -> float:
    """Golden-section minimum of a unimodal fun on [a, b]."""
    g = (math.sqrt(5) - 1) / 2
    c, d = b - g * (b - a), a + g * (b - a)
    fc, fd = fun(c), fun(d)
    while b - a > tol:
        if fc < fd:
            b, d, fd = d, c, fc
            c = b - g * (b - a)
            fc = fun(c)
        else:
            a, c, fc = c, d, fd
            d = a + g * (b - a)
            fd = fun(d)
    return (a + b) / 2


def sine_dwell(run: Run) -> tuple[float, complex, float] | None:
    """(f, H, explained output fraction) when the run's input is one sine, else None."""
    a, b = max(run.segments(), key=lambda s: s[1] - s[0])
    idx = np.flatnonzero(run.valid)
    t = idx / run.rate
    u, y = run.u[idx], run.y[idx]
    seg = run.u[a:b] - np.mean(run.u[a:b])
    spec = np.abs(np.fft.rfft(seg * np.hanning(len(seg))))
    k = int(np.argmax(spec[1:])) + 1
    if k >= len(spec) - 1:
        return None
    power = spec**2
    if power[max(0, k - 3):k + 4].sum() < 0.8 * power[1:].sum():
        return None  # not one tone: broadband
    y0, y1, y2 = spec[k - 1], spec[k], spec[k + 1]
    den = y0 - 2 * y1 + y2
    shift = 0.5 * (y0 - y2) / den if den else 0.0
    df = run.rate / len(seg)
    f0 = (k + shift) * df
    f = _golden(lambda f: -_sine_fit(t, u, f)[1], f0 - df, f0 + df, df * 1e-4)
    A_u, frac_u = _sine_fit(t, u, f)
    if frac_u < SINE_FRACTION or abs(A_u) == 0:
        return None
    A_y, frac_y = _sine_fit(t, y, f)
    return f, A_y / A_u, max(0.0, min(frac_y, 1.0))


# -- model -----------------------------------------------------------------------------------


def zpowers(f: np.ndarray, rate: float, order: int) -> np.ndarray:
    """Columns z^-0 .. z^-order at z = e^{j2πf/rate}."""
    z1 = np.exp(-2j * np.pi * np.asarray(f, dtype=float) / rate)
    out = np.empty((len(z1), order + 1), dtype=complex)
    out[:, 0] = 1.0
    for k in range(1, order + 1):
        out[:, k] = out[:, k - 1] * z1
    return out


def _poly(c: np.ndarray, z1: np.ndarray) -> np.ndarray:
    """c[0] + c[1] z⁻¹ + ... by Horner, at z⁻¹ = z1."""
    acc = np.full(z1.shape, c[-1], dtype=complex)
    for v in c[-2::-1]:
        acc = acc * z1 + v
    return acc


def model_frf(num, den, delay: float, f: np.ndarray, rate: float) -> np.ndarray:
    """H(e^{jωΔt}) = e^{−jω·delay}·num(e^{−jωΔt})/den(e^{−jωΔt})."""
    num, den = np.atleast_1d(num).astype(float), np.atleast_1d(den).astype(float)
    f = np.asarray(f, dtype=float)
    z1 = np.exp(-2j * np.pi * f / rate)
    return np.exp(-2j * np.pi * f * delay) * _poly(num, z1) / _poly(den, z1)


@dataclass
class Fit:
    nb: int
    na: int
    num: np.ndarray
    den: np.ndarray
    delay: float
    cost: float  # weighted relative squared error summed over the fit bins
    bic: float = math.inf
    stable: bool = True
    refined: bool = True
    # a zero outside the unit circle with Re z > 0 lags the phase at low frequency just like
    # a delay: such a fit hides part of the delay in num, so it is no candidate
    delay_in_numerator: bool = False
    # a pole slower than SLOW_WINDOWS Welch windows is below what the FRF resolves: no candidate
    too_slow: bool = False


def _sk(G, Zb, Za, wrow, iters: int = 2):
    """Sanathanan–Koerner: linear LS of num − G·(den − 1) = G, rows weighted by
    wrow / |den_prev|; G is (T, N), one row per trial delay, solved together (batched QR)."""
    nb1, na = Zb.shape[1], Za.shape[1] - 1
    T, N = G.shape
    A = np.empty((T, N, nb1 + na), dtype=complex)
    A[:, :, :nb1] = Zb[None]
    if na:
        A[:, :, nb1:] = -G[:, :, None] * Za[None, :, 1:]
    scale = np.broadcast_to(wrow, (T, N))
    for _ in range(iters):
        As = A * scale[:, :, None]
        rhs = G * scale
        M = np.concatenate([As.real, As.imag], axis=1)
        r = np.concatenate([rhs.real, rhs.imag], axis=1)
        Q, R = np.linalg.qr(M)
        qtb = np.einsum("tnk,tn->tk", Q, r)
        try:
            x = np.linalg.solve(R, qtb[:, :, None])[:, :, 0]
        except np.linalg.LinAlgError:
            x = np.stack([np.linalg.lstsq(R[i], qtb[i], rcond=None)[0] for i in range(T)])
        if not na:
            break
        d = Za @ np.concatenate([np.ones((T, 1)), x[:, nb1:]], axis=1).T  # (N, T)
        scale = wrow[None, :] / np.maximum(np.abs(d.T), 1e-12)
    num = x[:, :nb1]
    den = np.concatenate([np.ones((T, 1)), x[:, nb1:]], axis=1)
    return num, den


def _cost(num, den, delay, fr, rate, Hm, w):
    e = (model_frf(num, den, delay, fr, rate) - Hm) / np.abs(Hm)
    return float(np.sum(w * np.abs(e) ** 2))


def _levenberg(resid_jac, p0: np.ndarray, iters: int = 60) -> np.ndarray:
    """Levenberg–Marquardt on a small parameter vector; p[0] >= 0 kept when ``pos0``."""
    p = p0.copy()
    r, J = resid_jac(p)
    cost = float(r @ r)
    lam = 1e-3
    for _ in range(iters):
        JtJ = J.T @ J
        g = J.T @ r
        diag = np.diag(JtJ).copy()
        diag[diag <= 0] = 1.0
        improved = False
        for _ in range(12):
            try:
                step = np.linalg.solve(JtJ + lam * np.diag(diag), -g)
            except np.linalg.LinAlgError:
                lam *= 10
                continue
            q = p + step
            rq, Jq = resid_jac(q)
            cq = float(rq @ rq)
            if np.isfinite(cq) and cq < cost:
                improved = True
                break
            lam *= 10
        if not improved:
            break
        rel = (cost - cq) / max(cost, 1e-300)
        p, r, J, cost = q, rq, Jq, cq
        lam = max(lam / 10, 1e-12)
        if rel < 1e-10:
            break
    return p


def fit_order(frf: FRF, sel: np.ndarray, rate: float, nb: int, na: int,
              delay: float | None, delay_max: float, refine: bool = True,
              Z: np.ndarray | None = None, start: Fit | None = None) -> Fit:
    """Best delay and coefficients for one order: grid + SK, then Levenberg–Marquardt."""
    fr, Hm, w = frf.f[sel], frf.H[sel], frf.weight[sel]
    mag = np.maximum(np.abs(Hm), 1e-300)
    wrow = np.sqrt(w) / mag
    if Z is None or Z.shape[1] <= max(nb, na):
        Z = zpowers(fr, rate, max(nb, na))
    Zb, Za = Z[:, :nb + 1], Z[:, :na + 1]
    omega = 2 * np.pi * fr
    grid = np.linspace(0.0, delay_max, 25) if delay is None else np.array([delay])
    best = None if start is None else (0.0, start.delay, start.num, start.den)
    sw = np.sqrt(w)
    if start is None:
        E = np.exp(-1j * omega[None, :] * grid[:, None])  # (T, N)
        nums, dens = _sk(Hm[None, :] / E, Zb, Za, wrow)
        model = E * (nums @ Zb.T) / (dens @ Za.T)
        e = (model - Hm[None, :]) / mag * sw
        costs = np.sum(e.real**2 + e.imag**2, axis=1)
        costs[~np.isfinite(costs)] = np.inf
        i = int(np.argmin(costs))
        best = (costs[i], grid[i], nums[i], dens[i])
    _, tau, num, den = best
    free = delay is None
    tick = 1.0 / rate

    def unpack(p):
        t = p[0] * tick if free else delay
        q = p[1:] if free else p
        return q[:nb + 1], np.concatenate(([1.0], q[nb + 1:])), t

    def resid_jac(p):
        n_, d_, t_ = unpack(p)
        t_ = max(t_, 0.0)
        E = np.exp(-1j * omega * t_)
        N, D = Zb @ n_, Za @ d_
        s = np.sqrt(w) / mag
        model = E * N / D
        e = (model - Hm) * s
        cols = []
        if free:
            cols.append(-1j * omega * tick * model * s)
        cols += [Zb[:, i] * E / D * s for i in range(nb + 1)]
        cols += [-Za[:, i] * model / D * s for i in range(1, na + 1)]
        Jc = np.column_stack(cols)
        return np.concatenate([e.real, e.imag]), np.vstack([Jc.real, Jc.imag])

    p0 = np.array(([tau / tick] if free else []) + [*num, *den[1:]])
    try:
        p = _levenberg(resid_jac, p0) if refine else p0
    except (ValueError, np.linalg.LinAlgError, FloatingPointError):
        p = p0
    if free and p[0] < 0:  # the delay is a pure delay: refit at 0
        p[0] = 0.0
    num, den, tau = unpack(p)
    cost = _cost(num, den, tau, fr, rate, Hm, w)
    if not np.isfinite(cost):
        num, den, tau = unpack(p0)
        cost = _cost(num, den, tau, fr, rate, Hm, w)
    poles = np.roots(den) if na else np.array([])
    stable = bool(np.all(np.abs(poles) < 1.0 - 1e-9))
    zeros = np.roots(num) if nb and np.any(num) else np.array([])
    hidden = bool(np.any((np.abs(zeros) > 1.0) & (zeros.real > 0)))
    slow = False
    if stable and len(poles) and frf.window:
        r = float(np.max(np.abs(poles)))
        slow = r > 0 and math.log(1e-3) / math.log(r) > SLOW_WINDOWS * frf.window
    return Fit(nb, na, np.asarray(num, float), np.asarray(den, float), float(tau), cost,
               stable=stable, refined=refine, delay_in_numerator=hidden, too_slow=slow)


def fit_bins(frf: FRF, band: np.ndarray) -> np.ndarray:
    """Indices of the usable bins, thinned to MAX_FIT_BINS log-spaced ones."""
    idx = np.flatnonzero(band)
    if len(idx) <= MAX_FIT_BINS:
        return idx
    f = frf.f[idx]
    targets = np.geomspace(f[0], f[-1], MAX_FIT_BINS)
    pick = np.unique(np.searchsorted(f, targets).clip(0, len(idx) - 1))
    return idx[pick]


def delay_upper(frf: FRF, sel: np.ndarray) -> float:
    """Grid top for the pure delay: the largest phase delay −∠H/ω over the band, plus margin."""
    f, H = frf.f[sel], frf.H[sel]
    order = np.argsort(f)
    ph = np.unwrap(np.angle(H[order]))  # from the lowest bin's phase in (−π, π]
    tau = -ph / (2 * np.pi * f[order])
    return float(max(np.max(tau), 0.0)) * 1.5


def select_order(frf: FRF, sel: np.ndarray, rate: float, order: tuple[int, int] | None,
                 delay: float | None) -> tuple[Fit, list[Fit]]:
    """The fit at --order, or the stable candidate with the lowest BIC (one that hides delay
    in its numerator only when every stable one does)."""
    tmax = delay_upper(frf, sel) + 4.0 / rate
    n_eq = 2 * len(sel)
    if order is not None:
        cands = [order]
    else:
        cands = [(nb, na) for na in range(MAX_ORDER + 1) for nb in range(na + 1)]

    def scored(ft: Fit) -> Fit:
        k = ft.nb + 1 + ft.na + (1 if delay is None else 0)
        ft.bic = n_eq * math.log(max(ft.cost, 1e-300) / n_eq) + k * math.log(n_eq)
        return ft

    def nparams(c: tuple[int, int]) -> int:
        return c[0] + 1 + c[1] + (delay is None)

    # fewer parameters than equations; exactly as many only if nothing else fits (one sine
    # dwell: gain and delay)
    cands = [c for c in cands if nparams(c) < n_eq] or [c for c in cands if nparams(c) <= n_eq]
    top = max([MAX_ORDER, *(max(c) for c in cands)])
    Z = zpowers(frf.f[sel], rate, top)
    if len(cands) == 1:
        fits = [scored(fit_order(frf, sel, rate, *cands[0], delay, tmax, Z=Z))]
    else:
        # every order by the linear fit on every few bins; the REFINE best of them, from
        # there, by Levenberg–Marquardt on all bins; the others scored on all bins as they are
        coarse = sel[:: max(1, len(sel) // COARSE_BINS)]
        Zc = zpowers(frf.f[coarse], rate, top)
        fits = [fit_order(frf, coarse, rate, nb, na, delay, tmax, refine=False, Z=Zc)
                for nb, na in cands]
        for ft in fits:
            ft.cost = _cost(ft.num, ft.den, ft.delay, frf.f[sel], rate, frf.H[sel],
                            frf.weight[sel])
            scored(ft)
        ranked = sorted(range(len(fits)), key=lambda i: (
            not fits[i].stable or fits[i].delay_in_numerator or fits[i].too_slow,
            fits[i].bic))[:REFINE]
        for i in ranked:
            fits[i] = scored(fit_order(frf, sel, rate, fits[i].nb, fits[i].na, delay, tmax,
                                       Z=Z, start=fits[i]))
    fits = [ft for ft in fits if ft.refined] + [ft for ft in fits if not ft.refined]
    if not fits:
        raise IdentError(f"too few FRF points ({len(sel)}) for the order asked")
    good = ([ft for ft in fits if ft.stable and not ft.delay_in_numerator and not ft.too_slow]
            or [ft for ft in fits if ft.stable and not ft.too_slow]
            or [ft for ft in fits if ft.stable])
    if not good:
        raise IdentError("every fitted model is unstable: the data do not look like a stable "
                         "loop (check --input/--output)")
    best = min(good, key=lambda ft: (not ft.refined, ft.bic))
    return best, fits


# -- time domain -----------------------------------------------------------------------------


def simulate(num, den, delay: float, rate: float, u: np.ndarray, pad: int = 0) -> np.ndarray:
    """The model's response to u (zero before the start) by FFT, zero-padded by ``pad``
    samples beyond the impulse response's settling so nothing wraps around: the model's
    H(e^{jωΔt}) applied exactly, fractional delay included."""
    n = len(u)
    m = 1 << math.ceil(math.log2(n + pad + 1))
    f = np.fft.rfftfreq(m, 1.0 / rate)
    # num and den on the FFT's grid are their own DFTs
    H = np.fft.rfft(np.asarray(num, float), m) / np.fft.rfft(np.asarray(den, float), m)
    H *= np.exp(-2j * np.pi * f * delay)
    return np.fft.irfft(np.fft.rfft(u, m) * H, m)[:n]


def settle_samples(num, den, rate: float, delay: float) -> int:
    """Samples until the model's impulse response has decayed to 0.1 % (start transient)."""
    den = np.atleast_1d(den)
    k = 0.0
    if len(den) > 1:
        r = float(np.max(np.abs(np.roots(den))))
        k = math.log(1e-3) / math.log(r) if 0 < r < 1 else 0.0
    return math.ceil(k + delay * rate) + 8


def nrmse(runs: list[Run], num, den, delay: float) -> tuple[float, int]:
    """rms(y − ŷ)/rms(y − ȳ) over the valid stretches (u, y and ŷ each linearly detrended,
    the start transient skipped); and the number of samples it is over."""
    err2 = tot2 = 0.0
    count = 0
    for r in runs:
        longest = max((b - a for a, b in r.segments()), default=0)
        skip = min(settle_samples(num, den, r.rate, delay), longest // 4)
        for a, b in r.segments(4 * skip + 16):
            u = detrend(r.u[a:b])
            y = detrend(r.y[a:b])
            yh = simulate(num, den, delay, r.rate, u, pad=skip)
            # offsets and drifts are not the model's to predict: removed from both sides
            yy = detrend(y[skip:])
            e = yy - detrend(yh[skip:])
            err2 += float(np.dot(e, e))
            tot2 += float(np.dot(yy - yy.mean(), yy - yy.mean()))
            count += len(e)
    if not count or tot2 <= 0:
        return math.nan, 0
    return math.sqrt(err2 / tot2), count
