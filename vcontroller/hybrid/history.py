"""A rehearsal's summary (``--summary FILE.json``) and history (``--history FILE.csv``).

The summary keys are docs/rehearsal.md's; the J's and the FEI come from
vcontroller.hybrid.metrics (plant-models.md §1.4), the reference response from
vcontroller.hybrid.reference when the model has a ``[reference]``.  The tracking error is the
command minus the measured displacement of each experimental DOF, in the station's units.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from vcontroller.hybrid.model import HybridModel
    from vcontroller.hybrid.rehearsal import Rehearsal
    from vcontroller.hybrid.verdict import Verdict

__all__ = ["columns", "make_summary", "write_history", "write_summary"]


def _num(x: Any) -> float | None:
    """A JSON number: None for NaN/inf (JSON has neither)."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def _clean(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    if isinstance(value, bool | str) or value is None:
        return value
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        return _num(value)
    return value


def _reference(model: HybridModel, steps: int) -> np.ndarray | None:
    """The full structure's displacement (steps x n, model units), or None without
    ``[reference]``."""
    from vcontroller.hybrid.reference import reference_response

    ref = reference_response(model)
    return None if ref is None else np.asarray(ref["displacement"])[:steps]


def _energy(model: HybridModel, history: dict[str, np.ndarray], lf: np.ndarray,
            ff: np.ndarray) -> dict | None:
    """The hybrid loop's energy error in model units (metrics.energy_error), against the
    energy put in: the initial state's plus the external force's work."""
    from vcontroller.hybrid import metrics

    steps = len(history["time"])
    if steps < 2:
        return None
    force, cmd, meas = history["force"] / ff, history["command"] / lf, history["measured"] / lf
    ex = model.excitation
    d0, v0 = ex.initial_displacement, ex.initial_velocity
    ix = [e.dof for e in model.experimental]
    initial = float(0.5 * v0 @ model.mass @ v0 + 0.5 * d0 @ model.stiffness @ d0
                    + 0.5 * force[0] @ d0[ix])
    e_in = metrics.input_energy(model.external_forces()[:steps], history["displacement"],
                                initial)
    return metrics.energy_error(force, cmd, meas, e_in)


def make_summary(model: HybridModel | None, history: dict[str, np.ndarray], verdict: Verdict,
                 *, names: Sequence[str], units: dict[str, str], station: str, clock: str,
                 wall_s: float, cpu_s: float, late_ticks: int, limit_trips: int,
                 ticks_per_step: int | None, stopped_by: str, station_report: dict,
                 length_factors: Sequence[float], force_factors: Sequence[float],
                 dt: float | None = None, client: dict | None = None
                 ) -> tuple[dict, list[str]]:
    """The summary document and its human lines.

    ``model`` is None for an external model (``--client``): then ``dt`` is the history's
    step, there is no reference (J4-J9 null) and the energy error has no input energy.
    """
    from vcontroller.hybrid import metrics

    if model is not None:
        dt = model.integrator.dt
    cmd, meas, force = history["command"], history["measured"], history["force"]
    steps = len(history["time"])
    err = cmd - meas
    finite = err[np.isfinite(err)]
    rms_error = float(np.sqrt(np.mean(finite**2))) if finite.size else None
    peak_error = float(np.max(np.abs(finite))) if finite.size else None
    f_ok = force[np.isfinite(force)]
    peak_force = float(np.max(np.abs(f_ok))) if f_ok.size else None
    js: dict[str, float | None] = {f"J{i}": None for i in range(1, 10)}
    fei = None
    energy = None
    lf = np.asarray(length_factors, dtype=float)
    ff = np.asarray(force_factors, dtype=float)
    if steps >= 2 and cmd.shape[1] and dt:
        x_ref1 = x_num = x_ref_num = None
        if model is not None:
            exp0 = model.experimental[0].dof
            expd = {e.dof for e in model.experimental}
            numerical = [i for i in range(model.n) if i not in expd]
            ref = _reference(model, steps)
            x_ref1 = ref[:, exp0] * length_factors[0] if ref is not None else None
            x_num = history["displacement"][:, numerical] if numerical else None
            x_ref_num = ref[:, numerical] if ref is not None and numerical else None
        js.update(metrics.benchmark_j(dt, cmd[:, 0], meas[:, 0], x_ref1=x_ref1,
                                      x_num=x_num, x_ref_num=x_ref_num))
        fei = metrics.fei(dt, cmd[:, 0], meas[:, 0])
        if model is not None:
            energy = _energy(model, history, lf, ff)
        else:
            energy = metrics.energy_error(force / ff, cmd / lf, meas / lf, None)
    kind = model.integrator.type if model is not None else None
    summary: dict[str, Any] = {
        "station": station,
        "model": str(model.path) if model is not None and model.path is not None else None,
        "client": client,
        "integrator": kind,
        "dt": dt,
        "time_scale": model.integrator.time_scale if model is not None else None,
        "ticks_per_step": ticks_per_step,
        "clock": clock,
        # an in-process history starts with the initial state; a client's with its first step
        "steps": model.nsteps if model is not None else steps,
        "steps_done": max(0, steps - 1) if model is not None else steps,
        "stopped_by": stopped_by,
        **verdict.summary(),
        **js,
        "fei": fei,
        "peak_force": peak_force,
        "rms_error": rms_error,
        "peak_error": peak_error,
        "energy_error": energy,
        "limit_trips": limit_trips,
        "late_ticks": late_ticks,
        "wall_s": round(wall_s, 4),
        "cpu_s": round(cpu_s, 4),
        "units": dict(units),
        "experimental_dofs": list(names),
        "signs": list(verdict.signs),
        "station_fault": station_report["exit_status"] == 3,
        "faults": station_report["faults"],
        "interlocks": station_report["interlocks_during_run"],
        "stopping_limits": station_report["stopping_limits"],
        "exit_status": station_report["exit_status"],
    }
    summary = _clean(summary)
    lines = [_verdict_line(summary)]
    lu, fu = units["station_length"], units["station_force"]
    what = f"({kind}), {ticks_per_step} tick(s) a step" if kind else "(external model)"
    lines.append(f"  {summary['steps_done']} of {summary['steps']} steps of {_g(dt)} s "
                 f"{what}, {clock} clock, {summary['wall_s']:.3f} s wall")
    if peak_force is not None:
        lines.append(f"  peak force {peak_force:.4g} {fu}; tracking error rms "
                     f"{_g(rms_error)} {lu}, peak {_g(peak_error)} {lu}")
    jtext = ", ".join(f"J{i} {_g(summary[f'J{i}'])}" for i in range(1, 10)
                      if summary[f"J{i}"] is not None)
    if jtext:
        lines.append(f"  {jtext} (J1 ms, J2-J9 %)")
    if summary["limit_trips"] or summary["late_ticks"]:
        lines.append(f"  limit trips {summary['limit_trips']}, late ticks "
                     f"{summary['late_ticks']}")
    if summary["station_fault"]:
        lines.append("  station fault: " + "; ".join(
            [*summary["faults"], *summary["interlocks"], *summary["stopping_limits"]]))
    return summary, lines


def _g(x: float | None) -> str:
    return "n/a" if x is None else f"{x:.4g}"


def _verdict_line(s: dict) -> str:
    if s["stable"]:
        return f"rehearsal on {s['station']}: stable"
    dofs = ", ".join(f'"{d}"' for d in s["unstable_dofs"])
    return (f"rehearsal on {s['station']}: UNSTABLE from t = {s['onset_s']:.4f} s: "
            f"{s['instability']}" + (f" (DOFs {dofs})" if dofs else ""))


def write_summary(path: str | Path, summary: dict) -> None:
    Path(path).write_text(json.dumps(summary, indent=2) + "\n")


def columns(r: Rehearsal) -> list[str]:
    """The history's column names, each with its unit."""
    u = r.units
    ml = u["model_length"] or "model length"
    n = r.history["displacement"].shape[1]
    cols = ["time (s)", "station time (s)"] + [f"u{i} ({ml})" for i in range(n)]
    for kind, unit in (("command", u["station_length"]), ("displacement", u["station_length"]),
                       ("force", u["station_force"])):
        cols += [f"{name} {kind} ({unit})" for name in r.dof_names]
    return cols


def write_history(path: str | Path, r: Rehearsal) -> None:
    """One row per model step, full double precision, a header naming columns and units."""
    h = r.history
    table = np.column_stack([h["time"], h["station_time"], h["displacement"], h["command"],
                             h["measured"], h["force"]])
    header = ",".join(f'"{c}"' if "," in c else c for c in columns(r))
    np.savetxt(path, table, delimiter=",", header=header, comments="", fmt="%.17g")
