"""Excitation signals for characterization tests: square wave, sine dwell, sine sweep, noise.

Each is sampled at the station's system rate, one value per tick, and is an offset about the
channel's command when the test starts (docs/characterization.md).  The sine dwell, sweep and
noise start and end at 0, so the command does not jump: the dwell runs whole cycles, the
sweep fades out over its last cycles, and the noise fades in and out.  The square wave steps
at once (its response is a step response) and runs whole cycles.  The noise is periodic over
one repeat (made in the frequency domain), so repeats join without a seam and an FRF from
whole periods has no leakage.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

__all__ = [
    "MAX_TICKS",
    "NOISE_FADE_S",
    "SWEEPS",
    "SWEEP_FADE_CYCLES",
    "TESTS",
    "Excitation",
    "ExcitationError",
    "make_excitation",
]

TESTS = ("square", "sine", "sweep", "noise")
SWEEPS = ("log", "linear")
NOISE_FADE_S = 0.25  # fade-in and fade-out of a noise test (at most a tenth of it)
SWEEP_FADE_CYCLES = 2.0  # the sweep fades out over its last cycles at the top frequency
MAX_TICKS = 1 << 21  # longest test (every repeat): its table holds two floats per tick


class ExcitationError(ValueError):
    """Parameters that make no test (a frequency above Nyquist, an empty band, ...)."""


@dataclass(slots=True)
class Excitation:
    """One test's offsets from the centre command, tick by tick.

    Parameters
    ----------
    test : str
        ``square``, ``sine``, ``sweep`` or ``noise``.
    rate : int
        Samples per second (the system rate).
    values : Any
        The offsets, a float64 array (mm, kN, ... as the command), one per tick.
    repeat_ticks : int
        Ticks of one repeat; ``values`` holds ``repeats`` of them.
    repeats : int
        How many times the test runs back to back.
    amplitude : float
        The largest offset asked for (peak).
    description : dict
        What was asked: frequency or band, sweep type, seed, duration of a repeat.
    """

    test: str
    rate: int
    values: Any
    repeat_ticks: int
    repeats: int
    amplitude: float
    description: dict[str, Any] = field(default_factory=dict)

    @property
    def duration(self) -> float:
        """Seconds of the whole test (every repeat)."""
        return len(self.values) / self.rate

    @property
    def peak(self) -> float:
        """The largest offset the samples reach."""
        import numpy as np

        return float(np.max(np.abs(self.values))) if len(self.values) else 0.0


def _check_frequency(f: float, rate: int, what: str) -> float:
    if not (math.isfinite(f) and f > 0):
        raise ExcitationError(f"{what} must be a positive number of Hz, not {f:g}")
    if f >= rate / 2:
        raise ExcitationError(f"{what} {f:g} Hz is not below the Nyquist frequency "
                              f"{rate / 2:g} Hz of the system rate {rate} Hz")
    return float(f)


def _check_band(band: tuple[float, float], rate: int, allow_zero: bool) -> tuple[float, float]:
    f1, f2 = (float(b) for b in band)
    if not (math.isfinite(f1) and math.isfinite(f2)) or f1 < 0 or (f1 == 0 and not allow_zero):
        raise ExcitationError(f"band {f1:g},{f2:g}: the lower frequency must be "
                              f"{'0 or more' if allow_zero else 'positive'}")
    if f2 <= f1:
        raise ExcitationError(f"band {f1:g},{f2:g}: the upper frequency must be above the lower")
    if f2 > rate / 2:
        raise ExcitationError(f"band {f1:g},{f2:g}: the upper frequency is above the Nyquist "
                              f"frequency {rate / 2:g} Hz of the system rate {rate} Hz")
    return f1, f2


def _ticks(duration: float, rate: int) -> int:
    if not (math.isfinite(duration) and duration > 0):
        raise ExcitationError(f"the duration must be a positive number of seconds, not "
                              f"{duration:g}")
    n = round(duration * rate)
    if n < 2:
        raise ExcitationError(f"a duration of {duration:g} s is less than two ticks")
    return n


def make_excitation(test: str, rate: int, amplitude: float, duration: float,
                    frequency: float | None = None, band: tuple[float, float] | None = None,
                    repeats: int = 1, sweep: str = "log", seed: int = 0) -> Excitation:
    """Sample a characterization test's excitation at the system rate.

    Parameters
    ----------
    test : str
        ``square`` (levels +A and -A, a period of 1/frequency), ``sine`` (a dwell at
        frequency), ``sweep`` (a chirp over band, log or linear) or ``noise`` (random,
        band-limited to band).
    rate : int
        The system rate (samples per second).
    amplitude : float
        Peak offset from the centre command (for noise: its largest excursion).
    duration : float
        Seconds of one repeat; a square wave or a sine dwell runs the nearest whole number
        of cycles (at least one).
    frequency : float, optional
        Hz, for ``square`` and ``sine``.
    band : tuple of float, optional
        (F1, F2) in Hz, for ``sweep`` and ``noise``.
    repeats : int
        Repeats, back to back.
    sweep : str
        ``log`` (equal time per octave) or ``linear`` (constant rate of frequency change).
    seed : int
        The noise's random seed (the same seed gives the same noise).

    Returns
    -------
    Excitation
        The offsets and what they are.

    Raises
    ------
    ExcitationError
        Parameters that make no test; the message says which.
    """
    import numpy as np

    if test not in TESTS:
        raise ExcitationError(f'unknown test "{test}"; tests: {", ".join(TESTS)}')
    if not (math.isfinite(amplitude) and amplitude > 0):
        raise ExcitationError(f"the amplitude must be a positive number, not {amplitude:g}")
    if repeats < 1:
        raise ExcitationError(f"repeats must be at least 1, not {repeats}")
    if math.isfinite(duration) and duration * rate * repeats > MAX_TICKS:
        raise ExcitationError(f"{repeats} x {duration:g} s is longer than the longest test, "
                              f"{MAX_TICKS} ticks ({MAX_TICKS / rate:g} s at {rate} Hz)")
    desc: dict[str, Any] = {}
    if test in ("square", "sine"):
        if frequency is None:
            raise ExcitationError(f"a {test} test needs --frequency HZ")
        if band is not None:
            raise ExcitationError(f"a {test} test takes --frequency, not --band")
        f = _check_frequency(frequency, rate, "the frequency")
        _ticks(duration, rate)
        cycles = max(1, round(duration * f))
        n = round(cycles * rate / f)
        k = np.arange(n, dtype=np.float64)
        phase = k * (f / rate)  # cycles
        if test == "sine":
            x = amplitude * np.sin(2.0 * np.pi * phase)
        else:  # +A the first half period, -A the second; 0 again after the last
            x = np.where((phase % 1.0) < 0.5, amplitude, -amplitude)
        desc.update(frequency_hz=f, cycles=int(cycles))
    else:
        if band is None:
            raise ExcitationError(f"a {test} test needs --band F1,F2")
        if frequency is not None:
            raise ExcitationError(f"a {test} test takes --band, not --frequency")
        f1, f2 = _check_band(band, rate, allow_zero=test == "noise")
        n = _ticks(duration, rate)
        t = np.arange(n, dtype=np.float64) / rate
        T = n / rate
        if test == "sweep":
            if sweep not in SWEEPS:
                raise ExcitationError(f'unknown sweep "{sweep}"; sweeps: {", ".join(SWEEPS)}')
            if sweep == "linear":
                phase = f1 * t + (f2 - f1) / (2.0 * T) * t * t
            else:
                beta = math.log(f2 / f1) / T
                phase = f1 * np.expm1(beta * t) / beta
            x = amplitude * np.sin(2.0 * np.pi * phase)
            m = min(n // 4, max(1, round(SWEEP_FADE_CYCLES * rate / f2)))
            x[n - m:] *= 0.5 * (1.0 + np.cos(np.pi * np.arange(1, m + 1) / m))
            desc.update(band_hz=[f1, f2], sweep=sweep)
        else:
            rng = np.random.default_rng(seed)
            spec = np.fft.rfft(rng.standard_normal(n))
            freqs = np.fft.rfftfreq(n, 1.0 / rate)
            spec[(freqs < f1) | (freqs > f2)] = 0.0
            if f1 == 0.0:
                spec[0] = 0.0  # no DC: the noise is about the centre command
            if not np.any(spec):
                raise ExcitationError(f"band {f1:g},{f2:g} Hz holds no frequency of a "
                                      f"{T:g} s test (resolution {rate / n:g} Hz)")
            x = np.fft.irfft(spec, n)
            x *= amplitude / np.max(np.abs(x))
            desc.update(band_hz=[f1, f2], seed=int(seed))
        del t
    x = np.tile(x, repeats)
    if test == "noise":  # periodic: fade only where the whole test starts and ends
        m = min(len(x) // 10, round(NOISE_FADE_S * rate))
        if m > 0:
            ramp = 0.5 * (1.0 - np.cos(np.pi * np.arange(m) / m))
            x[:m] *= ramp
            x[len(x) - m:] *= ramp[::-1]
    desc["repeat_s"] = n / rate
    return Excitation(test, int(rate), np.ascontiguousarray(x, dtype=np.float64), int(n),
                      int(repeats), float(amplitude), desc)
