"""One identification study: runs → FRF → fitted filter + delay → quality on held-out data."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vcontroller.ident import estimate as est
from vcontroller.ident.data import IdentError, Run, load_run

__all__ = [
    "HOLDOUT",
    "MIN_BINS",
    "XCORR_SAMPLES",
    "Identification",
    "identify",
    "phase_slope_delay",
    "xcorr_delay",
]

HOLDOUT = 0.3  # share of a single run kept for the time-domain check
MIN_BINS = 6  # usable (coherent) Welch bins below which the study is refused
XCORR_SAMPLES = 1 << 16  # the cross-correlation delay is read off this many samples at most


@dataclass
class Identification:
    rate: float
    fit: est.Fit
    candidates: list[est.Fit]
    frf: est.FRF
    band: np.ndarray
    estimation: list[Run]
    validation: list[Run]
    input_name: str
    output_name: str
    input_unit: str
    output_unit: str
    sources: list[str]
    quality: dict[str, Any] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    order_given: bool = False

    @property
    def num(self) -> np.ndarray:
        return self.fit.num

    @property
    def den(self) -> np.ndarray:
        return self.fit.den

    @property
    def delay(self) -> float:
        return self.fit.delay

    @property
    def dc_gain(self) -> float:
        d = float(np.sum(self.den))
        return float(np.sum(self.num)) / d if d else math.inf

    def response(self, f) -> np.ndarray:
        return est.model_frf(self.num, self.den, self.delay, f, self.rate)

    def bandwidth(self) -> float | None:
        """First frequency where |H| falls to 1/√2 of the DC gain (None if it never does)."""
        g0 = abs(self.dc_gain)
        if not math.isfinite(g0) or g0 == 0:
            return None
        f = np.linspace(0.0, self.rate / 2, 8193)
        m = np.abs(est.model_frf(self.num, self.den, 0.0, f, self.rate)) / g0
        below = np.flatnonzero(m < 1 / math.sqrt(2))
        if not len(below):
            return None
        k = int(below[0])
        f0, f1, m0, m1 = f[k - 1], f[k], m[k - 1], m[k]
        return float(f0 + (m0 - 1 / math.sqrt(2)) * (f1 - f0) / (m0 - m1))

    def step_info(self) -> dict[str, float] | None:
        """The fitted model's unit-step response as python-control reads it (overshoot, 10-90 %
        rise, 2 % settling, peak): what the plant does to a step command, the way a lab
        judges a loop (the delay to the nearest tick; rise and settling are measured from
        the step, so they include it).  None for a model that does not settle."""
        import control

        d = round(self.delay * self.rate)
        num = np.concatenate([np.zeros(d), np.asarray(self.num, float)])
        den = np.asarray(self.den, float)
        n = max(len(num), len(den))
        if len(den) > 1 and np.max(np.abs(np.roots(den))) >= 1.0 - 1e-9:
            return None
        if not math.isfinite(self.dc_gain) or self.dc_gain == 0:
            return None
        sys = control.tf(np.pad(num, (0, n - len(num))), np.pad(den, (0, n - len(den))),
                         1.0 / self.rate)
        ticks = est.settle_samples(self.num, self.den, self.rate, self.delay)
        T = np.arange(max(4 * ticks, 64)) / self.rate
        info = control.step_info(sys, T=T)
        return {"overshoot_pct": float(info["Overshoot"]), "rise_time_s": float(info["RiseTime"]),
                "settling_time_s": float(info["SettlingTime"]), "peak": float(info["Peak"])}

    def band_edges(self) -> tuple[float, float]:
        f = self.frf.f[self.band]
        return float(f.min()), float(f.max())

    def to_json(self) -> dict[str, Any]:
        lo, hi = self.band_edges()
        bw = self.bandwidth()
        return {
            "rate_hz": self.rate,
            "delay_s": self.delay,
            "delay_ms": self.delay * 1e3,
            "num": [float(v) for v in self.num],
            "den": [float(v) for v in self.den],
            "convention": "H(e^{jwT}) = e^{-jw*delay_s} * num(e^{-jwT}) / den(e^{-jwT}), "
                          "coefficients in powers of z^-1, T = 1/rate_hz",
            "order": {"nb": self.fit.nb, "na": self.fit.na,
                      "chosen_by": "given" if self.order_given else "BIC"},
            "dc_gain": self.dc_gain,
            "bandwidth_hz": bw,
            "step": self.step_info(),
            "input": {"name": self.input_name, "unit": self.input_unit},
            "output": {"name": self.output_name, "unit": self.output_unit},
            "frf": {"method": self.frf.method, "averages": self.frf.averages,
                    "coherence_min": est.COHERENCE_MIN, "band_hz": [lo, hi],
                    "bins": int(self.band.sum())},
            "quality": self.quality,
            "candidates": [{"nb": c.nb, "na": c.na, "bic": c.bic, "delay_s": c.delay,
                            "stable": c.stable, "refined": c.refined,
                            "delay_in_numerator": c.delay_in_numerator,
                            "too_slow": c.too_slow}
                           for c in self.candidates],
            "sources": self.sources,
            "estimation": [r.source for r in self.estimation],
            "validation": [r.source for r in self.validation],
            "warnings": self.warnings,
        }


def _split(runs: list[Run]) -> tuple[list[Run], list[Run]]:
    """Several runs: the last is held out.  One run: its last HOLDOUT of valid samples."""
    if len(runs) >= 2:
        return runs[:-1], runs[-1:]
    r = runs[0]
    idx = np.flatnonzero(r.valid)
    cut = int(idx[int(len(idx) * (1 - HOLDOUT))])
    return [r.part(0, cut, "estimation")], [r.part(cut, len(r.u), "held out")]


def _frf(runs: list[Run]) -> est.FRF:
    """Sine dwells give one point each; the other runs are averaged into one Welch FRF."""
    points, broadband = [], []
    for r in runs:
        dwell = est.sine_dwell(r)
        if dwell is None:
            broadband.append(r)
        else:
            points.append(dwell)
    parts = []
    if broadband:
        parts.append(est.welch(broadband, est.window_length(broadband)))
    if points:
        pts = sorted(points)
        parts.append(est.FRF(np.array([p[0] for p in pts]), np.array([p[1] for p in pts]),
                             np.array([p[2] for p in pts]), len(pts), "sine dwell"))
    if len(parts) == 1:
        return parts[0]
    order = np.argsort(np.concatenate([p.f for p in parts]))
    return est.FRF(np.concatenate([p.f for p in parts])[order],
                   np.concatenate([p.H for p in parts])[order],
                   np.concatenate([p.coh for p in parts])[order],
                   sum(p.averages for p in parts), "welch + sine dwell", parts[0].window)


def identify(paths: list[str | Path], input_name: str, output_name: str, *,
             order: tuple[int, int] | None = None, delay: float | None = None,
             rate: float | None = None) -> Identification:
    """Identify ``output = e^{−sτ}·num/den · input`` from the runs (see the module doc)."""
    if not paths:
        raise IdentError("no data files")
    runs = [load_run(p, input_name, output_name, rate) for p in paths]
    rates = {r.rate for r in runs}
    if len(rates) > 1:
        raise IdentError("the runs have different rates: "
                         + ", ".join(f"{r.source} {r.rate:g} Hz" for r in runs))
    fs = runs[0].rate
    warnings = [f"{Path(r.source).name}: {n}" for r in runs for n in r.notes]
    for r in runs:
        uv = r.u[r.valid]
        if np.ptp(uv) <= 1e-12 * max(1.0, float(np.max(np.abs(uv)))):
            raise IdentError(f"{r.source}: the input {r.input_name!r} does not move: nothing "
                             "to identify")
    if order is not None and (order[0] < 0 or order[1] < 0 or order[0] > order[1] + 1
                              or order[1] > 12):
        raise IdentError("--order NB,NA: 0 <= NB <= NA + 1 and NA <= 12")
    if delay is not None and not (delay >= 0 and math.isfinite(delay)):
        raise IdentError("--delay must be auto or a non-negative number of seconds")
    estimation, validation = _split(runs)
    frf = _frf(estimation)
    band = frf.coh >= est.COHERENCE_MIN
    need = 1 if frf.method == "sine dwell" else MIN_BINS
    if band.sum() < need:
        k = int(np.argmax(frf.coh))
        raise IdentError(
            f"too little excitation: coherence >= {est.COHERENCE_MIN} in {int(band.sum())} "
            f"frequency bin(s) (best {frf.coh[k]:.2f} at {frf.f[k]:.3g} Hz); raise the "
            "amplitude, widen the band or record longer")
    fb = frf.f[band]
    lo, hi = float(fb.min()), float(fb.max())
    inside = (frf.f >= lo) & (frf.f <= hi)
    holes = int((inside & ~band).sum())
    if frf.method != "sine dwell" and holes > 0.2 * inside.sum():
        warnings.append(f"low coherence: usable band {lo:.3g}-{hi:.3g} Hz "
                        f"({int(band.sum())} of {int(inside.sum())} bins there with coherence "
                        f">= {est.COHERENCE_MIN}); the fit holds in that band only")
    if band.sum() < 3:
        warnings.append(f"{int(band.sum())} frequency point(s) only ({lo:.3g} Hz): the delay is "
                        "the phase delay there, the lag included; dwell at more frequencies "
                        "for a filter")
    sel = est.fit_bins(frf, band)
    fit, cands = est.select_order(frf, sel, fs, order, delay)
    ident = Identification(fs, fit, cands, frf, band, estimation, validation,
                           runs[0].input_name, runs[0].output_name, runs[0].input_unit,
                           runs[0].output_unit, [r.source for r in runs], warnings=warnings,
                           order_given=order is not None)
    Hm, Hf = frf.H[band], ident.response(fb)
    rel = np.abs(Hf - Hm) / np.abs(Hm)
    mag = np.abs(np.abs(Hf) / np.abs(Hm) - 1)
    ph = np.degrees(np.abs(np.angle(Hf / Hm)))
    bw = ident.bandwidth()
    below = fb <= (bw if bw is not None else hi)
    val, nval = est.nrmse(validation, fit.num, fit.den, fit.delay)
    fit_n, _ = est.nrmse(estimation, fit.num, fit.den, fit.delay)
    ident.quality = {
        "nrmse_heldout": val,
        "nrmse_heldout_samples": nval,
        "nrmse_estimation": fit_n,
        "frf_rel_error_rms": float(np.sqrt(np.mean(rel ** 2))),
        "frf_rel_error_max": float(rel.max()),
        "frf_mag_error_max_below_bw": float(mag[below].max()) if below.any() else None,
        "frf_phase_error_deg_max_below_bw": float(ph[below].max()) if below.any() else None,
        "xcorr_delay_s": xcorr_delay(estimation),
        "phase_slope_delay_s": phase_slope_delay(frf, band, bw),
    }
    if bw is not None and bw > hi:
        warnings.append(f"the -3 dB bandwidth {bw:.3g} Hz is above the usable band (to "
                        f"{hi:.3g} Hz): extrapolated")
    if math.isnan(val):
        warnings.append("no held-out stretch long enough for the time-domain check")
    return ident


def phase_slope_delay(frf: est.FRF, band: np.ndarray, bw: float | None) -> float | None:
    """−d∠H/dω over the usable bins below the bandwidth (least squares through the origin
    phase): the low-frequency group delay, lag included; for comparison, like the
    cross-correlation."""
    keep = band & (frf.f <= (bw if bw is not None else np.inf))
    if keep.sum() < 2:
        return None
    w = 2 * np.pi * frf.f[keep]
    ph = np.unwrap(np.angle(frf.H[keep]))
    slope = np.polyfit(w, ph, 1)[0]
    return float(-slope)


def xcorr_delay(runs: list[Run]) -> float | None:
    """Lag of the peak input/output cross-correlation (plant-models.md §3.2, 4): the delay
    plus the lag's group delay, for comparison with the fitted pure delay."""
    best = None
    for r in runs:
        for a, b in r.segments(64):
            if best is None or b - a > best[1] - best[0]:
                best = (a, b, r)
    if best is None:
        return None
    a, b, r = best
    b = min(b, a + XCORR_SAMPLES)
    u, y = est.detrend(r.u[a:b]), est.detrend(r.y[a:b])
    m = 1 << math.ceil(math.log2(2 * len(u)))
    c = np.fft.irfft(np.conj(np.fft.rfft(u, m)) * np.fft.rfft(y, m), m)[: len(u) // 2]
    c /= len(u) - np.arange(len(c))  # per overlapping sample: no bias toward short lags
    return float(int(np.argmax(c)) / r.rate)
