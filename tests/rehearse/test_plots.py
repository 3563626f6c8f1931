"""The rehearsal's plots (vcontroller/hybrid/plots.py) from a small synthetic history: the
files a user finds, valid PNGs of the figures' size, the axes and lines each figure holds."""

from __future__ import annotations

import numpy as np
import pytest

from vcontroller.hybrid.plots import dof_names_of, figures, write_plots

DT = 0.01
DELAY_STEPS = 3  # the "actuator" lags the command by 30 ms
K = 2.5  # force = K * measured displacement


def history(ndof: int = 2, steps: int = 300) -> dict[str, np.ndarray]:
    t = np.arange(steps) * DT
    h = {"time": t, "x_0": np.sin(t)}
    for i in range(ndof):
        cmd = (i + 1) * np.sin(2 * np.pi * t)
        disp = np.concatenate((np.zeros(DELAY_STEPS), cmd[:-DELAY_STEPS]))
        h[f"cmd_{i}"], h[f"disp_{i}"], h[f"force_{i}"] = cmd, disp, K * disp
    return h


def reference() -> dict[str, np.ndarray]:
    t = np.arange(400) * DT
    return {"time": t, "x_0": 1.1 * np.sin(t), "other": np.zeros_like(t)}


def test_files_are_named_for_the_user_and_are_pngs_of_the_figures_size(tmp_path):
    from matplotlib.image import imread

    figs = figures(history(), reference=reference())
    paths = write_plots(history(), tmp_path / "plots", reference=reference(),
                        units={"length": "mm", "force": "kN"})
    assert [p.name for p in paths] == ["command-feedback.png", "tracking-error.png",
                                       "synchronization.png", "hysteresis-0.png",
                                       "hysteresis-1.png", "reference.png"]
    assert list(figs) == [p.name for p in paths]
    for p in paths:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        height, width = imread(p).shape[:2]
        w, h = figs[p.name].get_size_inches() * figs[p.name].dpi
        assert (width, height) == (round(w), round(h)), p.name


def test_each_figure_has_one_axes_per_dof_and_the_lines_it_says():
    h = history(ndof=2)
    figs = figures(h, reference=reference())
    assert len(figs["command-feedback.png"].axes) == 2
    assert len(figs["tracking-error.png"].axes) == 2
    assert len(figs["synchronization.png"].axes) == 2
    assert len(figs["hysteresis-0.png"].axes) == 1
    assert len(figs["reference.png"].axes) == 1  # x_0 is the only column both hold

    cmd_ax = figs["command-feedback.png"].axes[1]
    assert [ln.get_label() for ln in cmd_ax.get_lines()] == ["command", "measured"]
    np.testing.assert_array_equal(cmd_ax.get_lines()[0].get_ydata(), h["cmd_1"])

    err = figs["tracking-error.png"].axes[0].get_lines()[0]
    np.testing.assert_array_equal(err.get_ydata(), h["disp_0"] - h["cmd_0"])

    diag, meas = figs["synchronization.png"].axes[1].get_lines()[:2]
    x, y = diag.get_xdata(), diag.get_ydata()
    np.testing.assert_array_equal(x, y)  # the 45° line
    assert x[0] == min(h["cmd_1"].min(), h["disp_1"].min())
    assert x[-1] == max(h["cmd_1"].max(), h["disp_1"].max())
    np.testing.assert_array_equal(meas.get_xdata(), h["cmd_1"])
    np.testing.assert_array_equal(meas.get_ydata(), h["disp_1"])

    loop = figs["hysteresis-1.png"].axes[0].get_lines()[0]
    np.testing.assert_array_equal(loop.get_xdata(), h["disp_1"])
    np.testing.assert_array_equal(loop.get_ydata(), h["force_1"])

    ref, rehearsal = figs["reference.png"].axes[0].get_lines()
    assert (ref.get_label(), rehearsal.get_label()) == ("reference", "rehearsal")
    assert len(ref.get_xdata()) == 400 and len(rehearsal.get_xdata()) == 300


def test_more_dofs_than_a_row_of_synchronisation_plots():
    figs = figures(history(ndof=4))
    assert len(figs["synchronization.png"].axes) == 4  # a 3 x 2 grid with two left empty
    assert len(figs["command-feedback.png"].axes) == 4
    assert "reference.png" not in figs


def test_dof_names_come_from_the_history_or_the_caller():
    h = history(ndof=3)
    assert dof_names_of(h) == ["0", "1", "2"]
    figs = figures(h, dof_names=["2"])
    assert len(figs["command-feedback.png"].axes) == 1
    assert [k for k in figs if k.startswith("hysteresis")] == ["hysteresis-2.png"]
    named = {"time": h["time"], "cmd_Ch 1": h["cmd_0"], "disp_Ch 1": h["disp_0"],
             "force_Ch 1": h["force_0"]}
    assert "hysteresis-ch-1.png" in figures(named)


def test_a_dof_without_force_gets_no_loop():
    h = history(ndof=1)
    del h["force_0"]
    assert sorted(figures(h)) == ["command-feedback.png", "synchronization.png",
                                  "tracking-error.png"]


def test_long_histories_are_drawn_as_an_envelope_that_keeps_the_peaks():
    h = history(ndof=1, steps=50_000)
    h["disp_0"][12_345] = 99.0
    line = figures(h)["command-feedback.png"].axes[0].get_lines()[1]
    assert len(line.get_ydata()) < 10_000
    assert line.get_ydata().max() == 99.0


@pytest.mark.parametrize("change, why", [
    (lambda h: h.pop("time"), "no time column"),
    (lambda h: [h.pop(k) for k in list(h) if k.startswith("cmd_")], "no experimental DOF"),
    (lambda h: h.update({k: v[:0] for k, v in h.items()}), "no step to plot"),
    (lambda h: h.update(force_0=h["force_0"][:-1]), "force_0 do not have one value per step"),
])
def test_bad_histories_are_refused_and_nothing_written(tmp_path, change, why):
    h = history(ndof=1)
    change(h)
    with pytest.raises(ValueError, match=why):
        write_plots(h, tmp_path / "plots")
    assert not (tmp_path / "plots").exists()


def test_a_reference_with_nothing_in_common_is_refused(tmp_path):
    with pytest.raises(ValueError, match="no column in common with the history"):
        write_plots(history(), tmp_path / "plots", reference={"time": np.arange(3.0),
                                                              "y": np.zeros(3)})
    assert not (tmp_path / "plots").exists()
    with pytest.raises(ValueError, match="no cmd_x, disp_x column"):
        figures(history(), dof_names=["x"])
