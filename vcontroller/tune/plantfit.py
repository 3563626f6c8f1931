"""Fit the plant the PIDF sees (valve Output -> feedback) from tests run in closed loop.

In closed loop the H1 estimate Output -> feedback is biased toward -1/C wherever the sensor
noise the PIDF feeds back outweighs the excitation (the noise reaches the valve through the
controller), so the FRF is taken through the command: G = S_r,y / S_r,u (the indirect
estimate; the command is what excites both and the noise is uncorrelated with it), with
coherence the lesser of command->Output's and command->feedback's.  The feedback is
differenced first for a plant that integrates (a valve drives a flow, and a fitted model must
be stable, vcontroller/ident/estimate.py), and the fit's integrator put back after:
G(z) = z^-d num/den / (1 - z^-1); a plant with a loop of its own inside (the RTHS
benchmark's), flat at low frequency, is fitted as it is.  The fit itself is identify's
(Sanathanan-Koerner, then Levenberg-Marquardt on delay and coefficients; order by BIC;
docs/identification.md).

That fit weighs each frequency bin by its coherence, and the sweep's few seconds give the bins
near the crossover no more weight than the rest: fits of equal cost predicted a tuned step's
overshoot anywhere from 0 to 3 %.  So the fit is then refined in the loop (`refine_in_loop`):
its coefficients adjusted, output error, until the loop model with the station's exact PIDF
replays the measured square wave, ramp and sweep, which weighs the band the overshoot is made
of as the station itself does.
"""

from __future__ import annotations

import numpy as np

from vcontroller.ident import estimate as est
from vcontroller.ident.data import IdentError, Run
from vcontroller.tune.loop import Gains, Loop, Plant


def indirect_frf(runs: list[tuple[np.ndarray, np.ndarray, np.ndarray]], rate: float,
                 nperseg: int) -> est.FRF:
    """G = S_ry / S_ru averaged over Hann windows (50 % overlap) of every (r, u, y) run."""
    win = 0.5 - 0.5 * np.cos(2 * np.pi * np.arange(nperseg) / nperseg)
    step = nperseg // 2
    srr = suu = syy = 0.0
    sru: complex | np.ndarray = 0.0
    sry: complex | np.ndarray = 0.0
    count = 0
    for r, u, y in runs:
        starts = np.arange(0, len(r) - nperseg + 1, step)
        if not len(starts):
            continue
        idx = starts[:, None] + np.arange(nperseg)[None, :]
        R, U, Y = (np.fft.rfft(est.detrend_rows(x[idx]) * win, axis=1) for x in (r, u, y))
        srr = srr + np.sum(np.abs(R) ** 2, axis=0)
        suu = suu + np.sum(np.abs(U) ** 2, axis=0)
        syy = syy + np.sum(np.abs(Y) ** 2, axis=0)
        sru = sru + np.sum(np.conj(R) * U, axis=0)
        sry = sry + np.sum(np.conj(R) * Y, axis=0)
        count += len(starts)
    if not count:
        raise IdentError(f"no stretch of {nperseg} samples to estimate a response from")
    f = np.fft.rfftfreq(nperseg, 1.0 / rate)
    with np.errstate(divide="ignore", invalid="ignore"):
        H = sry / sru
        coh = np.minimum(np.abs(sru) ** 2 / (srr * suu), np.abs(sry) ** 2 / (srr * syy))
    coh = np.nan_to_num(coh, nan=0.0)
    H = np.nan_to_num(H, nan=0.0)
    return est.FRF(f[1:], H[1:], coh[1:], count, "welch (through the command)", nperseg)


def _usable(frf: est.FRF, band: tuple[float, float]) -> np.ndarray:
    return (frf.coh >= est.COHERENCE_MIN) & (frf.f >= band[0]) & (frf.f <= band[1])


def _fit(frf: est.FRF, band: tuple[float, float], rate: float, integrating: bool) -> Plant:
    usable = _usable(frf, band)
    if usable.sum() < 6:
        k = int(np.argmax(frf.coh))
        raise IdentError(f"the feedback hardly follows the command: coherence >= "
                         f"{est.COHERENCE_MIN} in {int(usable.sum())} frequency bin(s) (best "
                         f"{frf.coh[k]:.2f} at {frf.f[k]:.3g} Hz)")
    sel = est.fit_bins(frf, usable)
    fit, _ = est.select_order(frf, sel, rate, None, None)
    d = round(fit.delay * rate)
    # the fractional part of the delay as a first-order Lagrange (linear) interpolation
    frac = fit.delay * rate - d
    num = np.asarray(fit.num, float)
    if abs(frac) > 1e-6:
        if frac < 0:
            d -= 1
            frac += 1.0
        num = np.convolve(num, [1.0 - frac, frac])
    den = np.asarray(fit.den, float)
    if integrating:
        den = np.convolve(den, [1.0, -1.0])
    return Plant(num, den, d, rate)


def integrates(frf: est.FRF, usable: np.ndarray) -> bool:
    """Whether the plant integrates: |H| falls as 1/f over the lowest usable octaves (a flow
    into a volume), where a plant with a loop of its own is flat there."""
    idx = np.flatnonzero(usable)
    if len(idx) < 3:
        return True
    f = frf.f[idx]
    low = idx[f <= f[0] * 4.0]
    if len(low) < 3:
        low = idx[:3]
    slope = np.polyfit(np.log(frf.f[low]), np.log(np.abs(frf.H[low]) + 1e-300), 1)[0]
    return bool(slope < -0.5)


def refine_in_loop(plant: Plant, polarity: float,
                   records: list[tuple[Gains, np.ndarray, np.ndarray]],
                   integrating: bool) -> Plant:
    """The plant whose loops best replay ``records``: (gains measured with, command, feedback
    about the held command) triples, least squares on the feedback's time error, each record
    scaled by its own spread, from the frequency-domain fit and the pure delays one tick
    either side of it.  The fit as it was where nothing improves on it."""
    from scipy.optimize import least_squares

    den_d = np.asarray(plant.den, float)
    if integrating:  # the integrator stays exact: refine the rest
        den_d, rem = np.polynomial.polynomial.polydiv(den_d, [1.0, -1.0])
        if np.max(np.abs(rem)) > 1e-9 * np.max(np.abs(den_d)):
            return plant
    recs = [(g, r, y, 1.0 / max(float(np.std(y)), 1e-12)) for g, r, y in records if len(r) > 8]
    if not recs:
        return plant
    nb = len(plant.num)
    tail = [1.0, -1.0] if integrating else [1.0]

    def make(x: np.ndarray, d: int) -> Plant:
        return Plant(x[:nb], np.convolve(np.concatenate(([1.0], x[nb:])), tail), d, plant.rate)

    def resid(x: np.ndarray, d: int) -> np.ndarray:
        p = make(x, d)
        with np.errstate(all="ignore"):
            e = np.concatenate([(Loop(p, g, polarity).response(r) - y) * w
                                for g, r, y, w in recs])
        return e if np.all(np.isfinite(e)) and np.max(np.abs(e)) < 1e6 else np.full_like(e, 1e3)

    x0 = np.concatenate([plant.num, den_d[1:]])
    best = (0.5 * float(np.sum(resid(x0, plant.delay_ticks) ** 2)), x0, plant.delay_ticks)
    for d in range(max(plant.delay_ticks - 1, 0), plant.delay_ticks + 2):
        try:
            sol = least_squares(resid, x0, args=(d,), method="lm", x_scale="jac")
        except (ValueError, np.linalg.LinAlgError):
            continue
        if np.isfinite(sol.cost) and sol.cost < best[0]:
            best = (float(sol.cost), sol.x, d)
    refined = make(best[1], best[2])
    held = all(Loop(refined, g, polarity).stable() for g in {rec[0] for rec in recs})
    return refined if held else plant


def fit_plant(runs: list[tuple[np.ndarray, np.ndarray, np.ndarray]], rate: float,
              band: tuple[float, float]) -> tuple[Plant, est.FRF, np.ndarray, bool]:
    """The plant valve Output -> feedback from closed-loop (command, Output, feedback) runs.

    The plant either integrates (a valve driving an actuator's flow: the feedback differenced,
    the integrator put back) or not (a drive with a loop of its own inside, as the RTHS
    benchmark plant), told apart by the measured FRF's
    slope at its lowest frequencies.  Returns the plant, the measured FRF, its usable bins and
    whether the plant integrates.
    """
    nperseg = 512 if rate <= 2048 else 1024
    direct = indirect_frf(runs, rate, nperseg)
    diffed = indirect_frf([(r, u, np.diff(y, prepend=y[0])) for r, u, y in runs], rate,
                          nperseg)
    usable = _usable(direct, band)
    integrating = integrates(direct, usable)
    plant = _fit(diffed if integrating else direct, band, rate, integrating)
    return plant, direct, usable, integrating


__all__ = ["Run", "fit_plant", "indirect_frf", "refine_in_loop"]
