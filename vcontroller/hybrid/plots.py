"""The rehearsal's plots (``vcontroller rehearse --plots DIR``): PNGs from its history.

What a user looks at to judge a hybrid test before the real one:

* ``command-feedback.png``: each experimental DOF's command and measured displacement against
  time, one axes per DOF;
* ``tracking-error.png``: command minus measured displacement against time (the summary's
  rms and peak error; an actuator's lag shows as an error that grows with the velocity),
  one axes per DOF;
* ``synchronization.png``: the synchronisation subspace plot, measured against commanded
  displacement with the 45° line of perfect tracking; a delay opens it into an ellipse whose
  width grows with the delay, one axes per DOF;
* ``hysteresis-<dof>.png``: the force–displacement loop of each experimental DOF;
* ``reference.png``: with a reference response, every entry both hold (the model DOFs'
  displacements) against it, one axes per column.

The history is a rehearsal's (vcontroller.hybrid.rehearsal, or vcontroller.hybrid.client for
an external model): ``time``, then ``command``, ``measured`` and ``force`` as steps x
experimental DOFs.  Figures follow vcontroller.record.plot (``vcontroller plot``):
matplotlib's Agg canvas directly, no pyplot and no global backend switch, imported only when
plotting; its figure sizes, line widths and min/max envelope for long time histories.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["figures", "write_plots"]

PANEL_HEIGHT = 2.2  # inches per time-history axes, as vcontroller plot
XY_SIZE = (7.0, 6.0)  # an x-y figure, as vcontroller plot
MAX_XY_POINTS = 200_000  # beyond this an x-y line is decimated


def _slug(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9]+", "-", name).strip("-").lower() or "dof"


def _columns(a: Any) -> np.ndarray:
    """A history entry as steps x columns (a 1-D array is one column)."""
    a = np.asarray(a, dtype=float)
    return a[:, None] if a.ndim == 1 else a


def _unit(units: Mapping[str, str], *keys: str) -> str:
    u = next((units[k] for k in keys if units.get(k)), "")
    return f" ({u})" if u else ""


def _xy(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    step = max(1, -(-len(x) // MAX_XY_POINTS))
    return x[::step], y[::step]


def _time_figure(new_figure: Any, n: int, title: str) -> tuple[Any, Any]:
    fig = new_figure(10.0, 1.2 + PANEL_HEIGHT * n)
    axes = fig.subplots(n, 1, sharex=True, squeeze=False)[:, 0]
    fig.suptitle(title)
    return fig, axes


def figures(history: Mapping[str, np.ndarray], *,
            reference: Mapping[str, np.ndarray] | None = None,
            dof_names: Sequence[str] | None = None,
            units: Mapping[str, str] | None = None,
            title: str = "") -> dict[str, Any]:
    """The rehearsal's figures (matplotlib ``Figure`` on an Agg canvas) by file name.

    Parameters
    ----------
    history : mapping of str to array
        Per model step, as vcontroller.hybrid.rehearsal and vcontroller.hybrid.client make
        it: ``time`` (steps,); ``command`` and ``measured`` (steps x experimental DOFs);
        optionally ``force`` (the same shape: one hysteresis plot per DOF) and
        ``displacement`` (steps x model DOFs).
    reference : mapping of str to array, optional
        A reference response: ``time`` and entries named as the history's (e.g.
        ``displacement``, steps x model DOFs, the full structure analysed numerically);
        every entry both hold, besides ``time``, is drawn against it, column by column.
    dof_names : sequence of str, optional
        The experimental DOFs' names, one per column (default "0", "1", ...): the control
        channels, as the rehearsal's ``dof_names``.
    units : mapping, optional
        Axis label units: ``station_length``, ``station_force`` and ``model_length`` (a
        rehearsal's ``units``); ``length`` and ``force`` (a model file's) stand in for them.
    title : str
        Put before each figure's title (e.g. the station's name).

    Returns
    -------
    dict of str to Figure
        ``command-feedback.png``, ``tracking-error.png``, ``synchronization.png``,
        ``hysteresis-<dof>.png`` per DOF with a force, ``reference.png`` with a reference.

    Raises
    ------
    ValueError
        No ``time``, ``command`` or ``measured``, entries whose shapes do not fit, no step at
        all, or a reference with nothing in common with the history.
    """
    from vcontroller.record.plot import _envelope, _new_figure

    units = units or {}
    missing = [k for k in ("time", "command", "measured") if k not in history]
    if missing:
        raise ValueError(f"the history has no {', '.join(missing)} (it has "
                         f"{', '.join(history) or 'nothing'})")
    t = np.asarray(history["time"], dtype=float)
    if t.ndim != 1 or len(t) == 0:
        raise ValueError("the history holds no step to plot")
    cols = {k: _columns(v) for k, v in history.items() if k != "time"}
    uneven = [k for k, v in cols.items() if len(v) != len(t)]
    if uneven:
        raise ValueError(f"{', '.join(uneven)} do not have one row per step ({len(t)})")
    cmd, meas = cols["command"], cols["measured"]
    k = cmd.shape[1]
    if k == 0:
        raise ValueError("the history has no experimental DOF to plot")
    for name in ("measured", "force"):
        if name in cols and cols[name].shape != cmd.shape:
            raise ValueError(f"{name} has {cols[name].shape[1]} DOF(s), command {k}")
    names = list(dof_names) if dof_names is not None else [str(j) for j in range(k)]
    if len(names) != k:
        raise ValueError(f"{len(names)} DOF name(s) for {k} experimental DOF(s)")
    prefix = f"{title} — " if title else ""
    lu = _unit(units, "station_length", "length")
    fu = _unit(units, "station_force", "force")
    out: dict[str, Any] = {}

    fig, axes = _time_figure(_new_figure, k, prefix + "command and measured displacement")
    for j, ax in enumerate(axes):
        ax.plot(*_envelope(t, cmd[:, j]), linewidth=0.8, label="command")
        ax.plot(*_envelope(t, meas[:, j]), linewidth=0.8, label="measured")
        ax.set_ylabel(f"{names[j]}{lu}")
        ax.legend(loc="upper right", fontsize="small")
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("Time (s)")
    out["command-feedback.png"] = fig

    fig, axes = _time_figure(_new_figure, k, prefix + "tracking error (command − measured)")
    for j, ax in enumerate(axes):
        ax.plot(*_envelope(t, cmd[:, j] - meas[:, j]), linewidth=0.8)
        ax.axhline(0.0, color="0.5", linewidth=0.6)
        ax.set_ylabel(f"{names[j]} error{lu}")
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("Time (s)")
    out["tracking-error.png"] = fig

    ncols = min(k, 3)
    nrows = -(-k // ncols)
    fig = _new_figure(XY_SIZE[0] * ncols * 0.8, XY_SIZE[1] * nrows * 0.8 + 0.4)
    grid = fig.subplots(nrows, ncols, squeeze=False).ravel()
    for ax in grid[k:]:
        ax.remove()
    for j, ax in enumerate(grid[:k]):
        x, y = cmd[:, j], meas[:, j]
        finite = np.isfinite(x) & np.isfinite(y)
        lo = float(min(x[finite].min(), y[finite].min())) if finite.any() else -1.0
        hi = float(max(x[finite].max(), y[finite].max())) if finite.any() else 1.0
        if hi <= lo:
            lo, hi = lo - 1.0, hi + 1.0
        ax.plot([lo, hi], [lo, hi], color="0.2", linewidth=0.8, linestyle="--",
                label="perfect tracking", zorder=3)  # over the data: where it strays shows
        ax.plot(*_xy(x, y), linewidth=0.8, label="measured")
        ax.set_xlabel(f"{names[j]} command{lu}")
        ax.set_ylabel(f"{names[j]} measured{lu}")
        ax.set_aspect("equal", adjustable="datalim")
        ax.legend(loc="upper left", fontsize="small")
        ax.grid(True, alpha=0.3)
    fig.suptitle(prefix + "synchronisation subspace")
    out["synchronization.png"] = fig

    if "force" in cols:
        force = cols["force"]
        for j in range(k):
            fig = _new_figure(*XY_SIZE)
            ax = fig.subplots()
            ax.plot(*_xy(meas[:, j], force[:, j]), linewidth=0.8)
            ax.set_xlabel(f"{names[j]} displacement{lu}")
            ax.set_ylabel(f"{names[j]} force{fu}")
            ax.grid(True, alpha=0.3)
            ax.set_title(prefix + f"force–displacement, {names[j]}")
            name, n = f"hysteresis-{_slug(names[j])}.png", 2
            while name in out:  # two names with one slug
                name, n = f"hysteresis-{_slug(names[j])}-{n}.png", n + 1
            out[name] = fig

    if reference is not None:
        out["reference.png"] = _reference_figure(_new_figure, _envelope, t, cols, reference,
                                                 names, units, prefix)
    return out


def _reference_figure(new_figure: Any, envelope: Any, t: np.ndarray,
                      cols: Mapping[str, np.ndarray], reference: Mapping[str, np.ndarray],
                      names: Sequence[str], units: Mapping[str, str], prefix: str) -> Any:
    if "time" not in reference:
        raise ValueError("the reference has no time column")
    rt = np.asarray(reference["time"], dtype=float)
    common = [key for key in cols if key not in ("time", "station_time") and key in reference]
    if not common:
        raise ValueError("the reference has nothing in common with the history (it has "
                         f"{', '.join(k for k in reference if k != 'time') or 'nothing'})")
    panels = []
    for key in common:
        ref = _columns(reference[key])
        if len(ref) != len(rt) or ref.shape[1] != cols[key].shape[1]:
            raise ValueError(f"the reference's {key} is {ref.shape[0]} x {ref.shape[1]}: it "
                             f"needs one row per reference step ({len(rt)}) and "
                             f"{cols[key].shape[1]} column(s), as the history's")
        for j in range(ref.shape[1]):
            if key == "displacement":
                label = f"u{j}{_unit(units, 'model_length', 'length')}"
            else:
                unit = _unit(units, "station_force", "force") if key == "force" else _unit(
                    units, "station_length", "length")
                label = f"{names[j] if j < len(names) else j} {key}{unit}"
            panels.append((label, ref[:, j], cols[key][:, j]))
    fig, axes = _time_figure(new_figure, len(panels), prefix + "response against the "
                             "reference")
    for ax, (label, ref_y, y) in zip(axes, panels, strict=True):
        ax.plot(*envelope(rt, ref_y), linewidth=0.8, color="0.2", linestyle="--",
                label="reference", zorder=3)  # over the rehearsal, so both show
        ax.plot(*envelope(t, y), linewidth=0.8, label="rehearsal")
        ax.set_ylabel(label)
        ax.legend(loc="upper right", fontsize="small")
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("Time (s)")
    return fig


def write_plots(history: Mapping[str, np.ndarray], out_dir: str | Path, *,
                reference: Mapping[str, np.ndarray] | None = None,
                dof_names: Sequence[str] | None = None,
                units: Mapping[str, str] | None = None, title: str = "") -> list[Path]:
    """Write the rehearsal's PNGs into ``out_dir`` (made if needed); see ``figures``.

    Parameters
    ----------
    history : mapping of str to array
        The rehearsal's history, as for ``figures``.
    out_dir : str or Path
        The folder the files go to (made if needed).
    reference : mapping of str to array, optional
        A reference response, as for ``figures``.
    dof_names : sequence of str, optional
        The experimental DOFs' names, as for ``figures``.
    units : mapping, optional
        Axis label units, as for ``figures``.
    title : str
        Put before each figure's title.

    Returns
    -------
    list of Path
        The files written, in ``figures``'s order.

    Raises
    ------
    ValueError
        As ``figures`` (nothing is written then).
    """
    figs = figures(history, reference=reference, dof_names=dof_names, units=units, title=title)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name, fig in figs.items():
        fig.savefig(out / name)
        written.append(out / name)
    return written
