"""``vcontroller plot``: PNGs from a real recording, name checks, and the CLI helpers."""

from __future__ import annotations

import argparse
from pathlib import Path

import h5py
import numpy as np
import pytest
from record_helpers import png_size

from vcontroller.commands.plot import add_arguments, run
from vcontroller.record.plot import _envelope, plot_recording
from vcontroller.record.reader import RecordingError, UnknownSignalError
from vcontroller.record.recorder import Recorder

RATE = 1024
SIGNALS = [
    ("Ch 1 Displacement", "mm", "Length"),
    ("Ch 1 Force", "kN", "Force"),
    ("Ch 1 Force, filtered", "kN", "Force"),  # a comma inside a name
    ("Ch 2 Displacement", "mm", "Length"),
]


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Four seconds of a hysteretic specimen, recorded through the real writer."""
    path = tmp_path_factory.mktemp("plot") / "cyclic test.h5"
    rec = Recorder(path, SIGNALS, RATE, attrs={"station": "Plot Station"}, on_full="wait")
    rec.start()
    block = rec.new_block()
    for k in range(16):
        t = (np.arange(rec.block_rows) + k * rec.block_rows) / RATE
        d = 10 * np.sin(2 * np.pi * 0.5 * t) * (1 + t / 4)
        block[:, 0] = t
        block[:, 1] = d
        block[:, 2] = 3 * d + 15 * np.sign(np.cos(2 * np.pi * 0.5 * t))
        block[:, 3] = block[:, 2] * 0.98
        block[:, 4] = -d / 2
        assert rec.write(block)
    rec.close()
    return path


def test_time_history_png(recording: Path, tmp_path: Path) -> None:
    paths = plot_recording(recording, out_dir=tmp_path)
    assert paths == [tmp_path / "cyclic test_time.png"]
    # Two axes (Length, Force): 10 x (1.2 + 2 * 2.2) inches at 100 dpi.
    assert png_size(paths[0]) == (1000, 560)
    assert paths[0].stat().st_size > 20_000


def test_xy_and_selected_signals(recording: Path, tmp_path: Path) -> None:
    paths = plot_recording(
        recording,
        signals=["Ch 1 Force"],
        xy=["Ch 1 Displacement,Ch 1 Force", ("Ch 2 Displacement", "Ch 1 Force, filtered")],
        out_dir=tmp_path / "figs",
    )
    assert [p.name for p in paths] == [
        "cyclic test_time.png",
        "cyclic test_xy_ch-1-force_vs_ch-1-displacement.png",
        "cyclic test_xy_ch-1-force-filtered_vs_ch-2-displacement.png",
    ]
    assert png_size(paths[0]) == (1000, 340)  # one axes: forces only
    for p in paths[1:]:
        assert png_size(p) == (700, 600)
        assert p.stat().st_size > 15_000


def test_xy_only_and_comma_in_name(recording: Path, tmp_path: Path) -> None:
    paths = plot_recording(
        recording, xy=["Ch 1 Displacement, Ch 1 Force, filtered"], out_dir=tmp_path
    )
    assert [p.name for p in paths] == [
        "cyclic test_xy_ch-1-force-filtered_vs_ch-1-displacement.png"
    ]
    png_size(paths[0])


def test_default_output_beside_the_recording(recording: Path) -> None:
    (path,) = plot_recording(recording, xy=["Ch 1 Displacement,Ch 2 Displacement"])
    assert path.parent == recording.parent and path.name.startswith("cyclic test_xy_")
    png_size(path)


def test_unknown_names_list_what_is_there(recording: Path, tmp_path: Path) -> None:
    with pytest.raises(UnknownSignalError) as err:
        plot_recording(recording, signals=["Ch 1 Force", "Ch 3 Force"], out_dir=tmp_path)
    msg = str(err.value)
    assert "'Ch 3 Force'" in msg
    for name, _, _ in SIGNALS:
        assert repr(name) in msg
    with pytest.raises(UnknownSignalError, match="'Ch 9 Displacement'"):
        plot_recording(recording, xy=["Ch 9 Displacement,Ch 1 Force"], out_dir=tmp_path)
    with pytest.raises(RecordingError, match="X,Y"):
        plot_recording(recording, xy=["Ch 1 Force"], out_dir=tmp_path)
    assert list(tmp_path.iterdir()) == []  # nothing written on a bad request


def test_cli_helpers(recording: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    parser = argparse.ArgumentParser(prog="vcontroller plot")
    add_arguments(parser)
    args = parser.parse_args(
        [
            str(recording),
            "--signals",
            "Ch 1 Force",
            "Ch 1 Displacement",
            "--xy",
            "Ch 1 Displacement,Ch 1 Force",
            "--out",
            str(tmp_path),
        ]
    )
    assert run(args) == 0
    printed = capsys.readouterr().out.split("\n")
    assert printed[:2] == [
        str(tmp_path / "cyclic test_time.png"),
        str(tmp_path / "cyclic test_xy_ch-1-force_vs_ch-1-displacement.png"),
    ]
    assert png_size(tmp_path / "cyclic test_time.png") == (1000, 560)

    assert (
        run(parser.parse_args([str(recording), "--signals", "Nope", "--out", str(tmp_path)])) == 2
    )
    assert "available signals: 'Ch 1 Displacement'" in capsys.readouterr().err
    assert run(parser.parse_args([str(tmp_path / "missing.h5")])) == 1
    assert "no recording" in capsys.readouterr().err

    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f["x"] = np.arange(3.0)
    assert run(parser.parse_args([str(other)])) == 2
    assert "not a vcontroller recording" in capsys.readouterr().err


def test_envelope_keeps_every_peak() -> None:
    n = 4096 * 60
    t = np.arange(n) / 4096
    y = np.sin(t)
    y[123_457] = 50.0
    y[200_001] = -50.0
    tt, yy = _envelope(t, y)
    assert len(yy) <= 2 * 4000 + 4096
    assert yy.max() == 50.0 and yy.min() == -50.0
    assert np.all(np.diff(tt) >= 0)


# ------------------------------------------------------------------ panels, units, window
STATION_SIGNALS = [
    ("System Tick Count", "", "Unitless"),
    ("HSM On", "", "Unitless"),
    ("Interlock", "", "Unitless"),
    ("HSM Pressure", "", "Unitless"),  # 0..1 but not only 0 and 1: a physical signal
    ("Ch 1 Displacement", "mm", "Length"),
    ("Ch 1 Command", "mm", "Length"),
    ("Valve Spool", "-", "Unitless"),
    ("Valve Flow", "mm^3/s", "Unitless"),
]


@pytest.fixture(scope="module")
def station_recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two seconds shaped like a station's recording: counters, flags, unitless signals."""
    path = tmp_path_factory.mktemp("panels") / "station.h5"
    rec = Recorder(path, STATION_SIGNALS, RATE, attrs={"station": "Panels"}, on_full="wait")
    rec.start()
    block = rec.new_block()
    for k in range(8):
        tick = np.arange(rec.block_rows) + k * rec.block_rows
        t = tick / RATE
        block[:, 0] = t
        block[:, 1] = tick
        block[:, 2] = (t >= 0.5).astype(float)
        block[:, 3] = 0.0
        block[:, 4] = np.minimum(1.0, t)
        block[:, 5] = 10 * np.sin(2 * np.pi * t)
        block[:, 6] = 10 * np.sin(2 * np.pi * (t - 0.01))
        block[:, 7] = 0.3 * np.cos(2 * np.pi * t)
        block[:, 8] = 8e5 * np.cos(2 * np.pi * t)
        assert rec.write(block)
    rec.close()
    return path


def test_flags_and_counters_get_panels_of_their_own(station_recording: Path) -> None:
    from vcontroller.record.plot import plan_panels, signal_kind, time_figure
    from vcontroller.record.reader import read_recording

    rec = read_recording(station_recording)
    kinds = {name: signal_kind(rec, name) for name in rec.available}
    assert kinds == {
        "System Tick Count": "counter",
        "HSM On": "flag",
        "Interlock": "flag",  # never set, still a flag
        "HSM Pressure": "signal",
        "Ch 1 Displacement": "signal",
        "Ch 1 Command": "signal",
        "Valve Spool": "signal",
        "Valve Flow": "signal",
    }
    panels = plan_panels(rec, rec.available)
    assert [(p.kind, p.label, p.members) for p in panels] == [
        ("signals", "HSM Pressure", ("HSM Pressure",)),
        ("signals", "Length (mm)", ("Ch 1 Displacement", "Ch 1 Command")),
        ("signals", "Valve Spool", ("Valve Spool",)),
        ("signals", "Valve Flow (mm^3/s)", ("Valve Flow",)),  # its own unit, not "Unitless"
        ("counters", "Count", ("System Tick Count",)),
        ("flags", "Flags (0/1)", ("HSM On", "Interlock")),
    ]
    fig = time_figure(rec, rec.available)
    axes = fig.axes
    assert [ax.get_ylabel() for ax in axes] == [p.label for p in panels]
    assert not any("Unitless" in ax.get_ylabel() for ax in axes)
    flags = axes[-1]
    assert [line.get_label() for line in flags.get_lines()] == ["HSM On", "Interlock"]
    assert [t.get_text() for t in flags.get_yticklabels()] == ["HSM On", "Interlock"]
    hsm_on, interlock = (line.get_ydata() for line in flags.get_lines())
    assert set(hsm_on) == {0.0, 0.8} and set(interlock) == {1.0}  # stacked 0/1 steps
    (count,) = axes[-2].get_lines()
    assert count.get_label() == "System Tick Count" and count.get_ydata()[-1] == 8 * 256 - 1
    for ax in axes[:-2]:  # no 0/1 flag or tick count on a physical signal's axis
        labels = {line.get_label() for line in ax.get_lines()}
        assert not labels & {"HSM On", "Interlock", "System Tick Count"}


def test_a_time_window_keeps_only_its_samples(station_recording: Path, tmp_path: Path) -> None:
    from vcontroller.record.plot import time_figure, window
    from vcontroller.record.reader import read_recording

    rec = read_recording(station_recording)
    part = window(rec, 0.5, 1.25)
    assert part.time[0] == 0.5 and part.time[-1] == 1.25
    assert len(part) == int(0.75 * RATE) + 1
    np.testing.assert_array_equal(part["System Tick Count"], np.arange(512, 1281))
    assert window(rec, t_to=0.25).time[-1] == 0.25 and window(rec, 1.9).time[0] == 1.900390625
    with pytest.raises(RecordingError, match="after --to"):
        window(rec, 1.0, 0.5)
    with pytest.raises(RecordingError, match=r"no samples between 5 and 6 s .*0 to 1\.99"):
        window(rec, 5.0, 6.0)
    fig = time_figure(part, ["Ch 1 Displacement", "HSM On"])
    assert fig.axes[-1].get_xlim() == (0.5, 1.25)
    for ax in fig.axes:
        for line in ax.get_lines():
            x = np.asarray(line.get_xdata())
            assert x.min() >= 0.5 and x.max() <= 1.25

    paths = plot_recording(station_recording, signals=["Ch 1 Displacement", "HSM On"],
                           xy=["Ch 1 Command,Ch 1 Displacement"], out_dir=tmp_path,
                           t_from=0.5, t_to=1.25)
    assert [p.name for p in paths] == ["station_time.png",
                                       "station_xy_ch-1-displacement_vs_ch-1-command.png"]
    for p in paths:
        png_size(p)


def test_cli_from_to_and_info(station_recording: Path, tmp_path: Path,
                              capsys: pytest.CaptureFixture[str]) -> None:
    parser = argparse.ArgumentParser(prog="vcontroller plot")
    add_arguments(parser)
    args = parser.parse_args([str(station_recording), "--from", "0.5", "--to", "1", "--out",
                              str(tmp_path)])
    assert (args.t_from, args.t_to) == (0.5, 1.0)
    assert run(args) == 0
    assert capsys.readouterr().out.strip() == str(tmp_path / "station_time.png")
    assert run(parser.parse_args([str(station_recording), "--from", "3"])) == 2
    assert "no samples between 3 and inf s" in capsys.readouterr().err
    # --info on a file not made by `vcontroller run`: what there is, and nothing plotted
    assert run(parser.parse_args([str(station_recording), "--info", "--out",
                                  str(tmp_path / "x")])) == 0
    out = capsys.readouterr().out
    assert "station:       Panels" in out and "overrides:     (none)" in out
    assert "state:         closed" in out and not (tmp_path / "x").exists()
