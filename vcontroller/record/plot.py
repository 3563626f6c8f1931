"""``vcontroller plot FILE.h5``: PNG time histories and x-y (hysteresis) plots of a recording.

Time histories go in one figure with one axes per (dimension, unit), so forces share an axis
with forces and displacements with displacements, titled with the station name; an axis is
labelled with its signals' unit (a unitless dimension shows the unit alone).  Flags (signals
that are only ever 0 or 1: HSM On, Interlock, Run/Stop) get a panel of their own, one step
trace per flag, and counters (System Tick Count) another, so neither squashes the physical
signals.  ``t_from``/``t_to`` cut a time window.  Each ``--xy X,Y`` pair gets its own
figure.  Files land beside the recording (or in ``--out``), named ``<recording>_time.png`` and
``<recording>_xy_<y>_vs_<x>.png``.  matplotlib's Agg canvas is used directly (no pyplot, no
global backend switch) and imported only when plotting.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from vcontroller.record.reader import (
    Recording,
    RecordingError,
    UnknownSignalError,
    read_recording,
    recording_signals,
)

MAX_TIME_BUCKETS = 4000  # per line: min/max envelope keeps peaks at a fraction of the points
MAX_XY_POINTS = 200_000


def _split_xy(pair: str | Sequence[str], available: Sequence[str]) -> tuple[str, str]:
    """``"X,Y"`` -> (X, Y); a comma inside a signal name is fine if only one split fits."""
    if not isinstance(pair, str):
        x, y = pair
        return _known(x, available), _known(y, available)
    known = set(available)
    fits = []
    for i, ch in enumerate(pair):
        if ch != ",":
            continue
        x, y = pair[:i], pair[i + 1 :]
        for cand in ((x, y), (x.strip(), y.strip())):
            if cand[0] in known and cand[1] in known and cand not in fits:
                fits.append(cand)
    if len(fits) == 1:
        return fits[0]
    if len(fits) > 1:
        raise RecordingError(f"--xy {pair!r} is ambiguous: could be {fits}")
    if "," not in pair:
        raise RecordingError(f"--xy wants two signal names as X,Y, not {pair!r}")
    x, y = (s.strip() for s in pair.split(",", 1))
    raise UnknownSignalError([n for n in (x, y) if n not in known] or [pair], available)


def _known(name: str, available: Sequence[str]) -> str:
    if name not in available:
        raise UnknownSignalError([name], available)
    return name


def _slug(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9]+", "-", name).strip("-").lower() or "signal"


def _envelope(t: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Min/max per bucket, so a 30-minute run plots fast and still shows every peak."""
    n = len(y)
    if n <= 2 * MAX_TIME_BUCKETS:
        return t, y
    size = -(-n // MAX_TIME_BUCKETS)
    m = n // size * size
    yb = y[:m].reshape(-1, size)
    tb = t[:m].reshape(-1, size)
    lo, hi = np.nanmin(yb, axis=1), np.nanmax(yb, axis=1)
    tt = np.repeat(tb[:, 0], 2)
    yy = np.column_stack((lo, hi)).ravel()
    if m < n:
        tt = np.concatenate((tt, t[m:]))
        yy = np.concatenate((yy, y[m:]))
    return tt, yy


UNITLESS = ("", "Unitless")
NO_UNIT = ("", "-")


@dataclass(frozen=True)
class Panel:
    """One axes of the time-history figure: ``kind`` is "signals", "counters" or "flags"."""

    kind: str
    label: str
    members: tuple[str, ...]


def signal_kind(rec: Recording, name: str) -> str:
    """"flag" (only 0 or 1), "counter" (a unitless integer count that never decreases, such as
    System Tick Count) or "signal" (a physical signal)."""
    if rec.dimensions.get(name, "") not in UNITLESS or rec.units.get(name, "") not in NO_UNIT:
        return "signal"
    y = rec.signals[name]
    y = y[np.isfinite(y)]
    if len(y) == 0:
        return "signal"
    if np.all((y == 0.0) | (y == 1.0)):
        return "flag"
    if np.all(y == np.round(y)) and np.all(np.diff(y) >= 0) and len(np.unique(y)) > 2:
        return "counter"
    return "signal"


def _axis_label(rec: Recording, dimension: str, unit: str, members: Sequence[str]) -> str:
    """The signal's own name and unit when alone; else its dimension and unit."""
    shown = unit if unit not in NO_UNIT else ""
    if len(members) == 1:
        return f"{members[0]} ({shown})" if shown else members[0]
    if dimension in UNITLESS:
        return shown or "Value"
    return f"{dimension} ({shown})" if shown else dimension


def plan_panels(rec: Recording, names: Sequence[str]) -> list[Panel]:
    """The time-history axes: physical signals by (dimension, unit), then counters, flags."""
    groups: dict[tuple[str, str], list[str]] = {}
    counters: list[str] = []
    flags: list[str] = []
    for name in names:
        kind = signal_kind(rec, name)
        if kind == "flag":
            flags.append(name)
        elif kind == "counter":
            counters.append(name)
        else:
            key = (rec.dimensions.get(name, ""), rec.units.get(name, ""))
            groups.setdefault(key, []).append(name)
    panels = [Panel("signals", _axis_label(rec, d, u, m), tuple(m))
              for (d, u), m in groups.items()]
    if counters:
        panels.append(Panel("counters", "Count", tuple(counters)))
    if flags:
        panels.append(Panel("flags", "Flags (0/1)", tuple(flags)))
    return panels


def window(rec: Recording, t_from: float | None = None, t_to: float | None = None) -> Recording:
    """The samples with ``t_from <= time <= t_to`` (either end open when None)."""
    if t_from is None and t_to is None:
        return rec
    lo = -np.inf if t_from is None else float(t_from)
    hi = np.inf if t_to is None else float(t_to)
    if not lo <= hi:
        raise RecordingError(f"--from {t_from} is after --to {t_to}")
    keep = (rec.time >= lo) & (rec.time <= hi)
    if not keep.any():
        span = f"{rec.time[0]:g} to {rec.time[-1]:g} s" if len(rec) else "no samples"
        raise RecordingError(f"no samples between {lo:g} and {hi:g} s (the recording holds "
                             f"{span})")
    return replace(rec, time=rec.time[keep], signals={k: v[keep] for k, v in rec.signals.items()})


def _label(rec: Recording, name: str) -> str:
    unit = rec.units.get(name, "")
    return f"{name} ({unit})" if unit not in NO_UNIT else name


def _title(rec: Recording) -> str:
    title = f"{rec.station} — {rec.path.name}" if rec.station else rec.path.name
    if rec.state and rec.state != "closed":
        title += f" [{rec.state}]"
    return title


def _new_figure(width: float, height: float) -> Any:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def time_figure(rec: Recording, names: Sequence[str]) -> Any:
    """The time-history Figure (Agg canvas) of ``names``: one axes per ``plan_panels`` entry."""
    panels = plan_panels(rec, names)
    heights = [max(1.0, 0.35 * len(p.members)) if p.kind == "flags" else 2.2 for p in panels]
    fig = _new_figure(10.0, 1.2 + sum(heights))
    axes = fig.subplots(len(panels), 1, sharex=True, squeeze=False,
                        gridspec_kw={"height_ratios": heights})[:, 0]
    for ax, panel in zip(axes, panels, strict=True):
        if panel.kind == "flags":  # one 0/1 step trace per flag, stacked
            for i, name in enumerate(panel.members):
                y = rec.signals[name]
                ax.plot(rec.time, i + 0.8 * y, drawstyle="steps-post", linewidth=0.8,
                        label=name)
            ax.set_yticks([i + 0.4 for i in range(len(panel.members))], panel.members,
                          fontsize="small")
            ax.set_ylim(-0.3, len(panel.members))
        else:
            for name in panel.members:
                tt, yy = _envelope(rec.time, rec.signals[name])
                ax.plot(tt, yy, linewidth=0.8, label=name)
            ax.legend(loc="upper right", fontsize="small")
        ax.set_ylabel(panel.label)
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("Time (s)")
    axes[-1].set_xlim(float(rec.time[0]), float(rec.time[-1]))
    fig.suptitle(_title(rec))
    return fig


def _time_figure(rec: Recording, names: Sequence[str], dest: Path) -> Path:
    time_figure(rec, names).savefig(dest)
    return dest


def xy_figure(rec: Recording, x: str, y: str) -> Any:
    """The Figure of ``y`` against ``x``."""
    fig = _new_figure(7.0, 6.0)
    ax = fig.subplots()
    step = max(1, -(-len(rec.time) // MAX_XY_POINTS))
    ax.plot(rec.signals[x][::step], rec.signals[y][::step], linewidth=0.8)
    ax.set_xlabel(_label(rec, x))
    ax.set_ylabel(_label(rec, y))
    ax.grid(True, alpha=0.3)
    ax.set_title(f"{_title(rec)}\n{y} vs {x}")
    return fig


def _xy_figure(rec: Recording, x: str, y: str, dest: Path) -> Path:
    xy_figure(rec, x, y).savefig(dest)
    return dest


def plot_recording(
    path: str | Path,
    signals: Iterable[str] | None = None,
    xy: Iterable[str | Sequence[str]] | None = None,
    out_dir: str | Path | None = None,
    t_from: float | None = None,
    t_to: float | None = None,
) -> list[Path]:
    """Write the time-history PNG (``signals``, default all) and one PNG per ``xy`` pair.

    ``t_from``/``t_to`` (s) keep the samples in that time window.

    With ``xy`` given and ``signals`` not, only the x-y plots are drawn.  Unknown names raise
    ``UnknownSignalError`` listing what the recording holds; nothing is written then.
    """
    path = Path(path)
    available = recording_signals(path)
    pairs = [_split_xy(p, available) for p in (xy or ())]
    if signals is not None:
        names = list(dict.fromkeys(signals))
        unknown = [n for n in names if n not in available]
        if unknown:
            raise UnknownSignalError(unknown, available)
    else:
        names = [] if pairs else list(available)
    wanted = list(dict.fromkeys([*names, *(n for p in pairs for n in p)]))
    rec = read_recording(path, wanted)
    if len(rec) == 0:
        raise RecordingError(f"{path} holds no samples yet")
    rec = window(rec, t_from, t_to)
    out = Path(out_dir) if out_dir is not None else path.parent
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    if names:
        written.append(_time_figure(rec, names, out / f"{path.stem}_time.png"))
    for x, y in pairs:
        dest = out / f"{path.stem}_xy_{_slug(y)}_vs_{_slug(x)}.png"
        k = 2
        while dest in written:
            dest = out / f"{path.stem}_xy_{_slug(y)}_vs_{_slug(x)}_{k}.png"
            k += 1
        written.append(_xy_figure(rec, x, y, dest))
    return written


__all__ = [
    "Panel",
    "plan_panels",
    "plot_recording",
    "signal_kind",
    "time_figure",
    "window",
    "xy_figure",
]
