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
