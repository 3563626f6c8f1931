"""Synthetic plants known only as data, made with scipy (the identification's test inputs)."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def true_frf(f, fn: float, zeta: float, delay: float, gain: float = 1.0) -> np.ndarray:
    """The continuous plant K·wn²/(s² + 2ζwn s + wn²)·e^{−sτ} at s = j2πf."""
    s = 2j * np.pi * np.asarray(f, dtype=float)
    wn = 2 * np.pi * fn
    return gain * wn**2 / (s**2 + 2 * zeta * wn * s + wn**2) * np.exp(-s * delay)


def excitation(rate: float, seconds: float, band: float, seed: int, rms: float = 1.0):
    """Band-limited Gaussian noise: white noise through a 4th-order Butterworth at ``band``."""
    from scipy.signal import butter, sosfilt

    rng = np.random.default_rng(seed)
    n = round(rate * seconds)
    sos = butter(4, band, fs=rate, output="sos")
    u = sosfilt(sos, rng.standard_normal(n + 2048))[2048:]
    return u * (rms / np.std(u))


def respond(u, rate: float, fn: float, zeta: float, delay: float, gain: float = 1.0):
    """The plant's sampled response: exact fractional delay (FFT, band-limited input) then
    the continuous 2nd-order system discretised for a piecewise-linear input (FOH)."""
    from scipy.signal import cont2discrete, lfilter

    n = len(u)
    m = 1 << int(np.ceil(np.log2(2 * n)))
    U = np.fft.rfft(u, m)
    f = np.fft.rfftfreq(m, 1.0 / rate)
    ud = np.fft.irfft(U * np.exp(-2j * np.pi * f * delay), m)[:n]
    wn = 2 * np.pi * fn
    b, a, _ = cont2discrete(([gain * wn**2], [1.0, 2 * zeta * wn, wn**2]), 1.0 / rate, "foh")
    return lfilter(np.ravel(b), a, ud)


def plant_data(rate=1024.0, seconds=60.0, fn=15.0, zeta=0.7, delay=7.3e-3, noise=0.01,
               band=80.0, seed=1, gain=1.0):
    """(t, u, y): band-limited noise through the plant, output noise ``noise`` × rms(y)."""
    rng = np.random.default_rng(seed + 1000)
    u = excitation(rate, seconds, band, seed)
    y = respond(u, rate, fn, zeta, delay, gain)
    y = y + noise * np.std(y) * rng.standard_normal(len(y))
    t = np.arange(len(u)) / rate
    return t, u, y


def write_csv(path: Path, t, u, y, *, delim: str = ",", names=("Time (s)",
              "Ch 1 Command (mm)", "Ch 1 Displacement (mm)"), units_row=None, fmt="%.9g"):
    """A controller-style export: header of names (units in it or in a second row)."""
    cols = np.column_stack([t, u, y])
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(delim.join(names) + "\n")
        if units_row:
            fh.write(delim.join(units_row) + "\n")
        np.savetxt(fh, cols, delimiter=delim, fmt=fmt)
    return path
