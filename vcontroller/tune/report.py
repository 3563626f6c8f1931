"""Before/after table and the PNG of a tune (square-wave response, Bode of the loop).

matplotlib is imported only in ``write_png`` (Agg canvas, no display needed).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from vcontroller.tune import loop as lp
from vcontroller.tune.core import Figures, TuneResult

__all__ = ["table", "write_png"]


def _num(v: float | None, fmt: str) -> str:
    return "-" if v is None or not math.isfinite(v) else format(v, fmt)


def table(res: TuneResult) -> str:
    """The before/after lines the command prints."""
    b, a, p = res.measured_before, res.measured_after, res.predicted
    g0, g1 = res.before, res.after
    u = res.unit
    rows: list[tuple[str, str, str, str]] = [
        ("P (V/" + u + ")", f"{g0.P:.4g}", f"{g1.P:.4g}", ""),
        ("I (V/(" + u + " s))", f"{g0.I:.4g}", f"{g1.I:.4g}", ""),
        ("D (V s/" + u + ")", f"{g0.D:.4g}", f"{g1.D:.4g}", ""),
        ("F (V s/" + u + ")", f"{g0.F:.4g}", f"{g1.F:.4g}", ""),
        ("forward-loop filter (Hz)", f"{g0.lowpass:g}" if g0.lowpass else "off",
         f"{g1.lowpass:g}" if g1.lowpass else "off", ""),
    ]

    def fig_rows(f: Figures) -> list[str]:
        return [_num(f.overshoot_pct, ".1f"), _num(f.ramp_overshoot_pct, ".1f"),
                _num(f.rise_ms, ".1f"), _num(f.bandwidth_hz, ".1f"),
                _num(f.gain_margin_db, ".1f"), _num(f.phase_margin_deg, ".1f"),
                _num(f.delay_ms, ".1f")]

    names = ["step overshoot (%)", f"ramp overshoot ({lp.RAMP_S:g} s, %)", "rise time (ms)",
             "bandwidth (-3 dB, Hz)", "gain margin (dB)", "phase margin (deg)",
             "equivalent delay (ms)"]
    for n, x, y, z in zip(names, fig_rows(b), fig_rows(a), fig_rows(p), strict=True):
        rows.append((n, x, y, z))
    w = max(len(r[0]) for r in rows)
    head = (f'control channel "{res.channel}", {res.mode} ({res.amplitude:g} {res.unit} '
            "tests, measured on the station; predicted: the fitted plant)")
    out = [head, f"{'':{w}}  {'before':>10}  {'after':>10}  {'predicted':>10}"]
    out += [f"{r[0]:{w}}  {r[1]:>10}  {r[2]:>10}  {r[3]:>10}" for r in rows]
    out += [f"note: {n}" for n in res.notes]
    return "\n".join(out)


def write_png(res: TuneResult, dest: str | Path) -> Path:
    """Square-wave response before/after (measured) and the loop's Bode plot (model)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    dest = Path(dest)
    fig = Figure(figsize=(10.0, 9.0), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    ax_t, ax_m, ax_p = fig.subplots(3, 1)
    rate = res.plant.rate
    for (c, y), label, col in ((res.square_before, "before", "C3"),
                               (res.square_after, "after", "C0")):
        t = np.arange(len(c)) / rate
        if label == "before":
            ax_t.plot(t, c, "-", color="0.5", lw=1.0, label="command")
        ax_t.plot(t, y, "-", color=col, lw=1.2, label=f"feedback, {label}")
    ax_t.set_xlabel("time (s)")
    ax_t.set_ylabel(res.unit)
    ax_t.set_title(f'{res.channel}, {res.mode}: square wave on the station')
    ax_t.legend(loc="best", fontsize=8)
    f = np.geomspace(0.1, rate / 2 * 0.99, 800)
    for g, label, col in ((res.before, "before", "C3"), (res.after, "after", "C0")):
        L = lp.Loop(res.plant, g).loop_frf(f)
        ax_m.semilogx(f, 20 * np.log10(np.abs(L)), color=col, label=f"loop gain, {label}")
        ax_p.semilogx(f, np.degrees(np.unwrap(np.angle(L))), color=col, label=label)
    ax_m.axhline(0.0, color="0.6", lw=0.8)
    ax_p.axhline(-180.0, color="0.6", lw=0.8)
    ax_m.set_ylabel("|L| (dB)")
    ax_p.set_ylabel("phase (deg)")
    ax_p.set_ylim(-720, 0)
    ax_p.set_xlabel("frequency (Hz)")
    ax_m.set_ylim(-60, 60)
    ax_m.legend(loc="best", fontsize=8)
    ax_m.set_title("Bode of the loop: fitted plant x the station's discrete PIDF")
    fig.savefig(dest)
    return dest
