"""``vcontroller plot FILE.h5``: PNG time histories and x-y (hysteresis) plots of a recording.

Time histories go in one figure with one axes per (dimension, unit), so forces share an axis
with forces and displacements with displacements, titled with the station name.  Each ``--xy
X,Y`` pair gets its own figure.  Files land beside the recording (or in ``--out``), named
``<recording>_time.png`` and ``<recording>_xy_<y>_vs_<x>.png``.  matplotlib's Agg canvas is
used directly (no pyplot, no global backend switch) and imported only when plotting.
"""

from __future__ import annotations

import argparse
import re
import sys
from collections.abc import Iterable, Sequence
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


def _label(rec: Recording, name: str) -> str:
    unit = rec.units.get(name, "")
    return f"{name} ({unit})" if unit else name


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


def _time_figure(rec: Recording, names: Sequence[str], dest: Path) -> Path:
    groups: dict[tuple[str, str], list[str]] = {}
    for name in names:
        groups.setdefault((rec.dimensions.get(name, ""), rec.units.get(name, "")), []).append(name)
    fig = _new_figure(10.0, 1.2 + 2.2 * max(1, len(groups)))
    axes = fig.subplots(max(1, len(groups)), 1, sharex=True, squeeze=False)[:, 0]
    for ax, ((dimension, unit), members) in zip(axes, groups.items(), strict=False):
        for name in members:
            tt, yy = _envelope(rec.time, rec.signals[name])
            ax.plot(tt, yy, linewidth=0.8, label=name)
        ax.set_ylabel(f"{dimension or 'Value'} ({unit})" if unit else (dimension or "Value"))
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right", fontsize="small")
    axes[-1].set_xlabel("Time (s)")
    fig.suptitle(_title(rec))
    fig.savefig(dest)
    return dest


def _xy_figure(rec: Recording, x: str, y: str, dest: Path) -> Path:
    fig = _new_figure(7.0, 6.0)
    ax = fig.subplots()
    step = max(1, -(-len(rec.time) // MAX_XY_POINTS))
    ax.plot(rec.signals[x][::step], rec.signals[y][::step], linewidth=0.8)
    ax.set_xlabel(_label(rec, x))
    ax.set_ylabel(_label(rec, y))
    ax.grid(True, alpha=0.3)
    ax.set_title(f"{_title(rec)}\n{y} vs {x}")
    fig.savefig(dest)
    return dest


def plot_recording(
    path: str | Path,
    signals: Iterable[str] | None = None,
    xy: Iterable[str | Sequence[str]] | None = None,
    out_dir: str | Path | None = None,
) -> list[Path]:
    """Write the time-history PNG (``signals``, default all) and one PNG per ``xy`` pair.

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


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``vcontroller plot`` (kept in vcontroller.commands.plot: no numpy there)."""
    from vcontroller.commands.plot import add_arguments as add

    add(parser)


def run(args: argparse.Namespace) -> int:
    """Run ``vcontroller plot``: print each PNG written; 2 for a bad name, 1 for a bad file."""
    try:
        paths = plot_recording(args.file, args.signals, args.xy, args.out)
    except RecordingError as exc:
        print(f"vcontroller plot: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"vcontroller plot: {exc}", file=sys.stderr)
        return 1
    for p in paths:
        print(p)
    return 0
