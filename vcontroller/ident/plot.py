"""PNG of an identification: measured vs fitted FRF (magnitude, phase, coherence), step response.

matplotlib is imported only here (Agg canvas, no display needed).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vcontroller.ident.estimate import COHERENCE_MIN, settle_samples, simulate
from vcontroller.ident.study import Identification

__all__ = ["step_response", "write_png"]


def step_response(ident: Identification) -> tuple[np.ndarray, np.ndarray]:
    """(t, y) of the fitted model to a unit step, long enough to settle."""
    n = max(64, 2 * settle_samples(ident.num, ident.den, ident.rate, ident.delay))
    y = simulate(ident.num, ident.den, ident.delay, ident.rate, np.ones(n), pad=n)
    return np.arange(n) / ident.rate, y


def write_png(ident: Identification, dest: str | Path) -> Path:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    dest = Path(dest)
    fig = Figure(figsize=(10.0, 9.0), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    ax_m, ax_p, ax_c, ax_s = fig.subplots(4, 1)
    frf, band = ident.frf, ident.band
    f = frf.f
    fmax = f[band].max()
    shown = f <= min(ident.rate / 2, 2 * fmax)
    ff = np.geomspace(max(f[shown].min(), 1e-3), f[shown].max(), 600)
    Hf = ident.response(ff)
    marker = "o" if frf.method == "sine dwell" else "."
    ax_m.loglog(f[shown], np.abs(frf.H[shown]), marker, ms=2.5, color="0.6", label="measured")
    ax_m.loglog(f[band], np.abs(frf.H[band]), marker, ms=3, color="C0", label="measured, usable")
    ax_m.loglog(ff, np.abs(Hf), "-", color="C3", lw=1.2,
                label=f"fit {ident.fit.nb},{ident.fit.na} + {ident.delay * 1e3:.3g} ms")
    unit = f"{ident.output_unit or '-'}/{ident.input_unit or '-'}"
    ax_m.set_ylabel(f"|H| ({unit})")
    ax_m.legend(fontsize="small")
    meas_ph = np.degrees(np.unwrap(np.angle(frf.H[shown])))
    ax_p.semilogx(f[shown], meas_ph, marker, ms=2.5, color="C0")
    ax_p.semilogx(ff, np.degrees(np.unwrap(np.angle(Hf))), "-", color="C3", lw=1.2)
    ax_p.set_ylabel("phase (deg)")
    ax_c.semilogx(f[shown], frf.coh[shown], marker, ms=2.5, color="C0")
    ax_c.axhline(COHERENCE_MIN, color="0.4", lw=0.8, ls="--")
    ax_c.set_ylim(0, 1.05)
    ax_c.set_ylabel("coherence")
    ax_c.set_xlabel("frequency (Hz)")
    for ax in (ax_m, ax_p, ax_c):
        ax.grid(True, which="both", alpha=0.3)
    t, y = step_response(ident)
    ax_s.plot(t * 1e3, y, color="C3")
    ax_s.axhline(ident.dc_gain, color="0.4", lw=0.8, ls="--")
    ax_s.set_xlabel("time (ms)")
    ax_s.set_ylabel("step response")
    ax_s.grid(True, alpha=0.3)
    fig.suptitle(f"{ident.input_name} -> {ident.output_name} at {ident.rate:g} Hz")
    fig.savefig(dest)
    return dest
