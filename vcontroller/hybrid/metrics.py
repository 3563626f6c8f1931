"""Accuracy measures of a hybrid test: the RTHS benchmark's J1-J9, the FEI, the energy error.

Definitions in docs/model-file.md ("Metrics"): J1-J9 as the benchmark's evaluation script
(plant-models.md §1.4), the frequency evaluation index as the Fermandois lab computes it
(plant-models.md §3.2), and the energy the hybrid loop injects: the work of the measured
restoring force on the measured minus on the commanded displacement, in percent of the
input energy.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["benchmark_j", "energy_error", "energy_series", "fei", "input_energy",
           "tracking_delay"]


def _arr(x: object) -> np.ndarray:
    return np.asarray(x, dtype=float)


def tracking_delay(dt: float, x_t: np.ndarray, x_m: np.ndarray, window: int = 49) -> float:
    """J1's lag in seconds: the j in 0..window maximising corr(x_m[j:], x_t[:N-j]), times dt."""
    x_t, x_m = _arr(x_t), _arr(x_m)
    n = min(len(x_t), len(x_m))
    best_j, best = 0, -math.inf
    for j in range(0, min(window, n - 2) + 1):
        a, b = x_m[j:n], x_t[: n - j]
        sa, sb = a.std(), b.std()
        if sa == 0 or sb == 0:
            continue
        c = float(np.mean((a - a.mean()) * (b - b.mean())) / (sa * sb))
        if c > best:
            best_j, best = j, c
    return best_j * dt


def _rms_ratio(err: np.ndarray, ref: np.ndarray) -> float | None:
    s = float(np.std(ref))
    return None if s == 0 else 100.0 * float(np.std(err)) / s


def _peak_ratio(err: np.ndarray, ref: np.ndarray) -> float | None:
    p = float(np.max(np.abs(ref)))
    return None if p == 0 else 100.0 * float(np.max(np.abs(err))) / p


def benchmark_j(dt: float, x_t: np.ndarray, x_m: np.ndarray, x_ref1: np.ndarray | None = None,
                x_num: np.ndarray | None = None, x_ref_num: np.ndarray | None = None,
                window: int = 49) -> dict[str, float | None]:
    """J1 (ms) and J2-J9 (percent) of plant-models.md §1.4; None where an input is absent.

    ``x_t``/``x_m``: target and measured displacement of the experimental DOF; ``x_ref1``:
    the reference structure's response there; ``x_num``/``x_ref_num``: (N, k) responses of the
    numerical DOFs (the benchmark's DOFs 2 and 3 are columns 0 and 1) in the hybrid run and
    in the reference.  ``window`` is J1's largest lag in samples (49 as the benchmark, which
    caps J1 at 49 dt).  Values are not rounded (the benchmark prints 0.1 ms and 0.01 %).
    """
    x_t, x_m = _arr(x_t), _arr(x_m)
    n = min(len(x_t), len(x_m))
    x_t, x_m = x_t[:n], x_m[:n]
    out: dict[str, float | None] = {f"J{i}": None for i in range(1, 10)}
    out["J1"] = 1000.0 * tracking_delay(dt, x_t, x_m, window)
    out["J2"] = _rms_ratio(x_m - x_t, x_t)
    out["J3"] = _peak_ratio(x_m - x_t, x_t)
    if x_ref1 is not None:
        ref = _arr(x_ref1)[:n]
        out["J4"] = _rms_ratio(x_m - ref, ref)
        out["J5"] = _peak_ratio(x_m - ref, ref)
    if x_num is not None and x_ref_num is not None:
        num = _arr(x_num).reshape(len(x_num), -1)
        ref = _arr(x_ref_num).reshape(len(x_ref_num), -1)
        m = min(len(num), len(ref))
        for col in range(min(2, num.shape[1], ref.shape[1])):
            e = num[:m, col] - ref[:m, col]
            out[f"J{6 + col}"] = _rms_ratio(e, ref[:m, col])
            out[f"J{8 + col}"] = _peak_ratio(e, ref[:m, col])
    return out


def fei(dt: float, x_t: np.ndarray, x_m: np.ndarray) -> dict[str, float | None]:
    """Frequency evaluation index of the measured against the target displacement.

    As ``Freq_Resp_Tong.m`` (plant-models.md §3.2): one-sided spectra (inner bins doubled),
    weights |X_t|^2, FEI = sum(X_m/X_t w) / sum(w), equivalent frequency sum(w f)/sum(w),
    amplitude |FEI|, phase atan(Im/Re), delay -phase/(2 pi f_eq).  Returns amplitude,
    frequency_hz, phase_rad and delay_ms (None for a signal without spectrum).
    """
    x_t, x_m = _arr(x_t), _arr(x_m)
    n = min(len(x_t), len(x_m))
    half = math.ceil(n / 2)
    ft = np.fft.fft(x_t[:n])[:half]
    fm = np.fft.fft(x_m[:n])[:half]
    ft[1:-1] *= 2
    fm[1:-1] *= 2
    freqs = np.arange(half) / (n * dt)
    w = np.abs(ft) ** 2
    total = float(np.sum(w))
    empty = {"amplitude": None, "frequency_hz": None, "phase_rad": None, "delay_ms": None}
    if total == 0 or not math.isfinite(total):
        return empty
    f_eq = float(np.sum(w * freqs) / total)
    index = complex(np.sum(fm * np.conj(ft)) / total)  # = sum(X_m / X_t * |X_t|^2) / sum
    phase = math.atan(index.imag / index.real) if index.real != 0 else math.copysign(
        math.pi / 2, index.imag)
    return {"amplitude": abs(index), "frequency_hz": f_eq, "phase_rad": phase,
            "delay_ms": (-phase / (2 * math.pi * f_eq) * 1000.0) if f_eq > 0 else None}


def energy_series(force: np.ndarray, x_cmd: np.ndarray, x_meas: np.ndarray) -> np.ndarray:
    """Cumulative energy the loop injected: sum of r (dx_m - dx_c), trapezoidal, per step.

    ``force``, ``x_cmd``, ``x_meas``: (N,) or (N, k) measured restoring force, commanded and
    measured displacement of the experimental DOFs.  Positive: the model gave out less work
    along its (commanded) path than the specimen took along its own, so the difference
    stayed in the model as injected energy (a lagging actuator does this: negative damping).
    """
    r, xc, xm = _arr(force), _arr(x_cmd), _arr(x_meas)
    r, xc, xm = (a.reshape(len(a), -1) for a in (r, xc, xm))
    mid = 0.5 * (r[1:] + r[:-1])
    per_step = np.sum(mid * (np.diff(xm, axis=0) - np.diff(xc, axis=0)), axis=1)
    return np.concatenate([[0.0], np.cumsum(per_step)])


def input_energy(ext_force: np.ndarray, disp: np.ndarray, initial: float = 0.0) -> float:
    """Energy put into the model: initial energy plus the work of the external force,
    sum of f . dd (trapezoidal) over the model's (N, n) displacements (relative input energy)."""
    f, d = _arr(ext_force), _arr(disp)
    f, d = f.reshape(len(f), -1), d.reshape(len(d), -1)
    work = float(np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(d, axis=0)))
    return initial + work


def energy_error(force: np.ndarray, x_cmd: np.ndarray, x_meas: np.ndarray,
                 e_input: float | None = None) -> dict[str, float | None]:
    """The hybrid loop's energy error over the run (docs/model-file.md, "Energy error").

    Returns ``commanded_J`` (work of the measured force on the commanded displacement),
    ``measured_J`` (on the measured displacement), ``error_J`` = measured - commanded (> 0:
    energy injected into the model), ``input_J`` and ``percent`` = 100 error / |input|
    (None without an input energy).  "_J" means in model energy units (force x length).
    """
    r, xc, xm = _arr(force), _arr(x_cmd), _arr(x_meas)
    r, xc, xm = (a.reshape(len(a), -1) for a in (r, xc, xm))
    mid = 0.5 * (r[1:] + r[:-1])
    w_cmd = float(np.sum(mid * np.diff(xc, axis=0)))
    w_meas = float(np.sum(mid * np.diff(xm, axis=0)))
    err = w_meas - w_cmd
    percent = None
    if e_input is not None and e_input != 0 and math.isfinite(e_input):
        percent = 100.0 * err / abs(e_input)
    return {"commanded_J": w_cmd, "measured_J": w_meas, "error_J": err,
            "input_J": e_input, "percent": percent}
