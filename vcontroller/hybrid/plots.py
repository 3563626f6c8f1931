"""The rehearsal's plots (``vcontroller rehearse --plots DIR``): PNGs from its history.

What a user looks at to judge a hybrid test before the real one:

* ``command-feedback.png``: each experimental DOF's command and measured displacement against
  time, one axes per DOF;
* ``tracking-error.png``: measured minus commanded displacement against time (the actuator's
  lag shows as an error that grows with the velocity), one axes per DOF;
* ``synchronization.png``: the synchronisation subspace plot, measured against commanded
  displacement with the 45° line of perfect tracking; a delay opens it into an ellipse whose
  width grows with the delay, one axes per DOF;
* ``hysteresis-<dof>.png``: the force–displacement loop of each experimental DOF;
* ``reference.png``: with a reference history, every column both histories hold (the model
  DOFs' displacements) against the reference response, one axes per column.

The history is a dict of per-step arrays (``time``, ``cmd_<dof>``, ``disp_<dof>``,
``force_<dof>``, ...), as vcontroller.hybrid.rehearsal and vcontroller.hybrid.client make
it.  Figures follow vcontroller.record.plot (``vcontroller plot``): matplotlib's Agg canvas
directly, no pyplot and no global backend switch, imported only when plotting; its figure
sizes, line widths and min/max envelope for long time histories.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["dof_names_of", "figures", "write_plots"]

PANEL_HEIGHT = 2.2  # inches per time-history axes, as vcontroller plot
XY_SIZE = (7.0, 6.0)  # an x-y figure, as vcontroller plot
MAX_XY_POINTS = 200_000  # beyond this an x-y line is decimated


def dof_names_of(history: Mapping[str, np.ndarray]) -> list[str]:
    """The experimental DOFs a history holds: ``<dof>`` of every ``cmd_<dof>`` column, in
    order, that also has ``disp_<dof>``."""
    return [k[4:] for k in history if k.startswith("cmd_") and f"disp_{k[4:]}" in history]


def _slug(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9]+", "-", name).strip("-").lower() or "dof"


def _unit(units: Mapping[str, str], kind: str) -> str:
    u = units.get(kind, "")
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
        Per model step: ``time`` and, for each experimental DOF, ``cmd_<dof>``,
        ``disp_<dof>`` and ``force_<dof>`` (a DOF without force gets no hysteresis plot).
    reference : mapping of str to array, optional
        A reference response (``time`` and columns named as the history's); every column both
        hold, besides ``time``, is drawn against it in ``reference.png``.
    dof_names : sequence of str, optional
        The DOFs to draw (default: every ``cmd_<dof>`` of the history).
    units : mapping, optional
        ``{"length": "mm", "force": "kN"}`` for the axis labels (a model file's ``units``).
    title : str
        Put before each figure's title (e.g. the station and the model).

    Returns
    -------
    dict of str to Figure
        ``command-feedback.png``, ``tracking-error.png``, ``synchronization.png``,
        ``hysteresis-<dof>.png`` per DOF with a force, ``reference.png`` with a reference.

    Raises
    ------
    ValueError
        No ``time``, no DOF to draw, a DOF's columns missing, columns of unequal lengths, no
        step at all, or a reference with no column in common with the history.
    """
    from vcontroller.record.plot import _envelope, _new_figure

    units = units or {}
    if "time" not in history:
        raise ValueError(f"the history has no time column (it has {', '.join(history)})")
    names = list(dof_names) if dof_names is not None else dof_names_of(history)
    if not names:
        raise ValueError("the history has no experimental DOF (cmd_<dof> and disp_<dof> "
                         "columns) to plot")
    missing = [c for d in names for c in (f"cmd_{d}", f"disp_{d}") if c not in history]
    if missing:
        raise ValueError(f"the history has no {', '.join(missing)} column")
    t = np.asarray(history["time"], dtype=float)
    if len(t) == 0:
        raise ValueError("the history holds no step to plot")
    cols = {k: np.asarray(v, dtype=float) for k, v in history.items()}
    uneven = [k for k, v in cols.items() if v.shape != t.shape]
    if uneven:
        raise ValueError(f"columns {', '.join(uneven)} do not have one value per step "
                         f"({len(t)})")
    prefix = f"{title} — " if title else ""
    lu, fu = _unit(units, "length"), _unit(units, "force")
    out: dict[str, Any] = {}

    fig, axes = _time_figure(_new_figure, len(names), prefix + "command and measured "
                             "displacement")
    for ax, d in zip(axes, names, strict=True):
        for kind, label in (("cmd", "command"), ("disp", "measured")):
            ax.plot(*_envelope(t, cols[f"{kind}_{d}"]), linewidth=0.8, label=label)
        ax.set_ylabel(f"DOF {d}{lu}")
        ax.legend(loc="upper right", fontsize="small")
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("Time (s)")
    out["command-feedback.png"] = fig

    fig, axes = _time_figure(_new_figure, len(names), prefix + "tracking error (measured − "
                             "command)")
    for ax, d in zip(axes, names, strict=True):
        ax.plot(*_envelope(t, cols[f"disp_{d}"] - cols[f"cmd_{d}"]), linewidth=0.8)
        ax.axhline(0.0, color="0.5", linewidth=0.6)
        ax.set_ylabel(f"DOF {d} error{lu}")
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("Time (s)")
    out["tracking-error.png"] = fig

    ncols = min(len(names), 3)
    nrows = -(-len(names) // ncols)
    fig = _new_figure(XY_SIZE[0] * ncols * 0.8, XY_SIZE[1] * nrows * 0.8 + 0.4)
    grid = fig.subplots(nrows, ncols, squeeze=False)
    for i, ax in enumerate(grid.ravel()):
        if i >= len(names):
            ax.remove()
            continue
        d = names[i]
        x, y = cols[f"cmd_{d}"], cols[f"disp_{d}"]
        finite = np.isfinite(x) & np.isfinite(y)
        lo = float(min(x[finite].min(), y[finite].min())) if finite.any() else -1.0
        hi = float(max(x[finite].max(), y[finite].max())) if finite.any() else 1.0
        if hi <= lo:
            lo, hi = lo - 1.0, hi + 1.0
        ax.plot([lo, hi], [lo, hi], color="0.5", linewidth=0.8, linestyle="--",
                label="perfect tracking")
        ax.plot(*_xy(x, y), linewidth=0.8, label="measured")
        ax.set_xlabel(f"DOF {d} command{lu}")
        ax.set_ylabel(f"DOF {d} measured{lu}")
        ax.set_aspect("equal", adjustable="datalim")
        ax.legend(loc="upper left", fontsize="small")
        ax.grid(True, alpha=0.3)
    fig.suptitle(prefix + "synchronisation subspace")
    out["synchronization.png"] = fig

    used: set[str] = set()
    for d in names:
        if f"force_{d}" not in cols:
            continue
        fig = _new_figure(*XY_SIZE)
        ax = fig.subplots()
        ax.plot(*_xy(cols[f"disp_{d}"], cols[f"force_{d}"]), linewidth=0.8)
        ax.set_xlabel(f"DOF {d} displacement{lu}")
        ax.set_ylabel(f"DOF {d} force{fu}")
        ax.grid(True, alpha=0.3)
        ax.set_title(prefix + f"force–displacement, DOF {d}")
        name, k = f"hysteresis-{_slug(d)}.png", 2
        while name in used:  # two names with one slug
            name, k = f"hysteresis-{_slug(d)}-{k}.png", k + 1
        used.add(name)
        out[name] = fig

    if reference is not None:
        out["reference.png"] = _reference_figure(_new_figure, _envelope, t, cols, reference,
                                                 prefix)
    return out


def _reference_figure(new_figure: Any, envelope: Any, t: np.ndarray,
                      cols: Mapping[str, np.ndarray], reference: Mapping[str, np.ndarray],
                      prefix: str) -> Any:
    if "time" not in reference:
        raise ValueError("the reference has no time column")
    rt = np.asarray(reference["time"], dtype=float)
    common = [k for k in cols if k != "time" and k in reference]
    if not common:
        raise ValueError("the reference has no column in common with the history (it has "
                         f"{', '.join(k for k in reference if k != 'time') or 'none'})")
    fig, axes = _time_figure(new_figure, len(common), prefix + "response against the "
                             "reference")
    for ax, k in zip(axes, common, strict=True):
        ref = np.asarray(reference[k], dtype=float)
        if ref.shape != rt.shape:
            raise ValueError(f"the reference's {k} does not have one value per step "
                             f"({len(rt)})")
        ax.plot(*envelope(rt, ref), linewidth=0.8, color="0.3", linestyle="--",
                label="reference")
        ax.plot(*envelope(t, cols[k]), linewidth=0.8, label="rehearsal")
        ax.set_ylabel(k)
        ax.legend(loc="upper right", fontsize="small")
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("Time (s)")
    return fig


def write_plots(history: Mapping[str, np.ndarray], out_dir: str | Path, *,
                reference: Mapping[str, np.ndarray] | None = None,
                dof_names: Sequence[str] | None = None,
                units: Mapping[str, str] | None = None, title: str = "") -> list[Path]:
    """Write the rehearsal's PNGs into ``out_dir`` (made if needed); see ``figures``.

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
