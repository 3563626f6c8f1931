"""The rehearsal's plots (vcontroller/hybrid/plots.py) from a small synthetic history: the
files a user finds, valid PNGs of the figures' size, the axes and lines each figure holds."""

from __future__ import annotations

import numpy as np
import pytest
from client_helpers import PY, RUN_TIMEOUT, SDOF, ideal

from vcontroller.hybrid.client import run_client
from vcontroller.hybrid.plots import figures, write_plots

DT = 0.01
DELAY_STEPS = 3  # the "actuator" lags the command by 30 ms
K = 2.5  # force = K * measured displacement
NAMES = ["Ch 1", "Ch 2"]


def history(ndof: int = 2, steps: int = 300) -> dict[str, np.ndarray]:
    """A rehearsal's history: two model DOFs, ``ndof`` experimental ones."""
    t = np.arange(steps) * DT
    cmd = np.column_stack([(j + 1) * np.sin(2 * np.pi * t) for j in range(ndof)])
    meas = np.vstack((np.zeros((DELAY_STEPS, ndof)), cmd[:-DELAY_STEPS]))
    return {"time": t, "station_time": t, "displacement": np.column_stack((np.sin(t), t)),
            "command": cmd, "measured": meas, "force": K * meas}


def reference() -> dict[str, np.ndarray]:
    t = np.arange(400) * DT
    return {"time": t, "displacement": np.column_stack((1.1 * np.sin(t), t)),
            "other": np.zeros_like(t)}


def test_files_are_named_for_the_user_and_are_pngs_of_the_figures_size(tmp_path):
    from matplotlib.image import imread

    figs = figures(history(), reference=reference(), dof_names=NAMES)
    paths = write_plots(history(), tmp_path / "plots", reference=reference(), dof_names=NAMES,
                        units={"station_length": "mm", "station_force": "kN",
                               "model_length": "m"})
    assert [p.name for p in paths] == ["command-feedback.png", "tracking-error.png",
                                       "synchronization.png", "hysteresis-ch-1.png",
                                       "hysteresis-ch-2.png", "reference.png"]
    assert list(figs) == [p.name for p in paths]
    for p in paths:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        height, width = imread(p).shape[:2]
        w, h = figs[p.name].get_size_inches() * figs[p.name].dpi
        assert (width, height) == (round(w), round(h)), p.name


def test_each_figure_has_one_axes_per_dof_and_the_lines_it_says():
    h = history(ndof=2)
    figs = figures(h, reference=reference(), dof_names=NAMES,
                   units={"station_length": "mm", "model_length": "m"})
    assert len(figs["command-feedback.png"].axes) == 2
    assert len(figs["tracking-error.png"].axes) == 2
    assert len(figs["synchronization.png"].axes) == 2
    assert len(figs["hysteresis-ch-1.png"].axes) == 1
    assert len(figs["reference.png"].axes) == 2  # the two model DOFs ("other" is not shared)

    cmd_ax = figs["command-feedback.png"].axes[1]
    assert cmd_ax.get_ylabel() == "Ch 2 (mm)"
    assert [ln.get_label() for ln in cmd_ax.get_lines()] == ["command", "measured"]
    np.testing.assert_array_equal(cmd_ax.get_lines()[0].get_ydata(), h["command"][:, 1])

    err = figs["tracking-error.png"].axes[0].get_lines()[0]
    np.testing.assert_array_equal(err.get_ydata(), h["command"][:, 0] - h["measured"][:, 0])

    diag, meas = figs["synchronization.png"].axes[1].get_lines()[:2]
    x, y = diag.get_xdata(), diag.get_ydata()
    np.testing.assert_array_equal(x, y)  # the 45° line, over the data's range
    assert x[0] == min(h["command"][:, 1].min(), h["measured"][:, 1].min())
    assert x[-1] == max(h["command"][:, 1].max(), h["measured"][:, 1].max())
    np.testing.assert_array_equal(meas.get_xdata(), h["command"][:, 1])
    np.testing.assert_array_equal(meas.get_ydata(), h["measured"][:, 1])

    loop = figs["hysteresis-ch-2.png"].axes[0].get_lines()[0]
    np.testing.assert_array_equal(loop.get_xdata(), h["measured"][:, 1])
    np.testing.assert_array_equal(loop.get_ydata(), h["force"][:, 1])

    ax = figs["reference.png"].axes[0]
    assert ax.get_ylabel() == "u0 (m)"
    ref, rehearsal = ax.get_lines()
    assert (ref.get_label(), rehearsal.get_label()) == ("reference", "rehearsal")
    np.testing.assert_array_equal(ref.get_ydata(), reference()["displacement"][:, 0])
    np.testing.assert_array_equal(rehearsal.get_ydata(), h["displacement"][:, 0])


def test_a_client_run_compares_what_its_reference_holds():
    # a --client run has no model DOFs: a reference of the measured response is drawn
    h = history(ndof=1)
    del h["displacement"]
    ref = {"time": h["time"], "measured": 0.9 * h["measured"]}
    figs = figures(h, reference=ref)
    assert [ax.get_ylabel() for ax in figs["reference.png"].axes] == ["0 measured"]


def test_more_dofs_than_a_row_of_synchronisation_plots():
    figs = figures(history(ndof=4))
    assert len(figs["synchronization.png"].axes) == 4  # a 3 x 2 grid with two left empty
    assert len(figs["command-feedback.png"].axes) == 4
    assert sorted(k for k in figs if k.startswith("hysteresis")) == [
        f"hysteresis-{j}.png" for j in range(4)]
    assert "reference.png" not in figs


def test_a_history_without_force_gets_no_loop():
    h = history(ndof=1)
    del h["force"]
    assert sorted(figures(h)) == ["command-feedback.png", "synchronization.png",
                                  "tracking-error.png"]


def test_names_with_one_slug_get_files_of_their_own():
    figs = figures(history(ndof=2), dof_names=["Ch 1", "ch-1"])
    assert [k for k in figs if k.startswith("hysteresis")] == ["hysteresis-ch-1.png",
                                                               "hysteresis-ch-1-2.png"]


def test_long_histories_are_drawn_as_an_envelope_that_keeps_the_peaks():
    h = history(ndof=1, steps=50_000)
    h["measured"][12_345, 0] = 99.0
    line = figures(h)["command-feedback.png"].axes[0].get_lines()[1]
    assert len(line.get_ydata()) < 10_000
    assert line.get_ydata().max() == 99.0


@pytest.mark.parametrize("change, why", [
    (lambda h: h.pop("time"), "the history has no time"),
    (lambda h: h.pop("command"), "the history has no command"),
    (lambda h: h.update({k: v[:0] for k, v in h.items()}), "no step to plot"),
    (lambda h: h.update(force=h["force"][:-1]), "force do not have one row per step"),
    (lambda h: h.update(force=h["force"][:, :1]), "force has 1 DOF"),
    (lambda h: h.update(command=h["command"][:, :0], measured=h["measured"][:, :0],
                        force=h["force"][:, :0]), "no experimental DOF"),
])
def test_bad_histories_are_refused_and_nothing_written(tmp_path, change, why):
    h = history(ndof=2)
    change(h)
    with pytest.raises(ValueError, match=why):
        write_plots(h, tmp_path / "plots")
    assert not (tmp_path / "plots").exists()


def test_a_reference_that_does_not_fit_is_refused(tmp_path):
    with pytest.raises(ValueError, match="nothing in common with the history"):
        write_plots(history(), tmp_path / "plots", reference={"time": np.arange(3.0),
                                                              "y": np.zeros(3)})
    assert not (tmp_path / "plots").exists()
    with pytest.raises(ValueError, match="needs one row per reference step"):
        figures(history(), reference={"time": np.arange(3.0), "displacement": np.zeros((3, 1))})
    with pytest.raises(ValueError, match="3 DOF name"):
        figures(history(), dof_names=["a", "b", "c"])


def test_plots_of_an_openseespy_client_run(tmp_path):
    run = run_client(ideal(), [PY, str(SDOF), "--port", "{port}", "--duration", "6"],
                     timeout=RUN_TIMEOUT)
    assert run.ended == "client finished", run.stderr_tail
    paths = write_plots(run.history, tmp_path, dof_names=run.dof_names,
                        units={"length": "mm", "force": "kN"}, title="ideal")
    assert [p.name for p in paths] == ["command-feedback.png", "tracking-error.png",
                                       "synchronization.png", "hysteresis-dof-1.png"]
    assert all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in paths)
