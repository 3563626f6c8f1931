"""Read a station recording back (plot, tests, identify/characterize).

``read_recording`` opens finished files, files still being written, and files whose writer was
killed: plain opening is refused for the last two (HDF5 marks a file open for SWMR writing), so
it falls back to SWMR-read mode, which HDF5 guarantees consistent.  Rows are cut to the shortest
dataset and trailing rows whose time is still the NaN fill value are dropped, so what comes back
is always whole rows.  ``repair_recording`` turns a killed writer's file into one that plain
``h5py.File(path)`` opens.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vcontroller.record import layout
from vcontroller.record.provenance import Provenance

__all__ = [
    "STATE_WRITER_LOST",
    "Recording",
    "RecordingError",
    "UnknownSignalError",
    "open_recording",
    "read_provenance",
    "read_recording",
    "recording_signals",
    "repair_recording",
]

STATE_WRITER_LOST = "writer lost"  # set by repair_recording on a file its writer never finished


class RecordingError(ValueError):
    """Not a recording, or a signal it does not hold."""


class UnknownSignalError(RecordingError, KeyError):
    """Asked for a signal the recording does not hold; the message lists the ones it does."""

    def __init__(self, unknown: Iterable[str], available: Iterable[str]) -> None:
        self.unknown = list(unknown)
        self.available = list(available)
        listed = ", ".join(repr(n) for n in self.available) or "(none)"
        super().__init__(
            f"not in the recording: {', '.join(repr(n) for n in self.unknown)}; "
            f"available signals: {listed}"
        )

    def __str__(self) -> str:  # KeyError would quote the whole message
        return str(self.args[0])


@dataclass
class Recording:
    """A recording in memory: station time, signals by original name, their units, file attrs."""

    path: Path
    time: np.ndarray
    signals: dict[str, np.ndarray]
    units: dict[str, str]
    dimensions: dict[str, str]
    attrs: dict[str, Any] = field(default_factory=dict)
    available: tuple[str, ...] = ()  # every signal in the file, also those not loaded

    @property
    def station(self) -> str:
        return str(self.attrs.get("station", ""))

    @property
    def system_rate(self) -> int:
        return int(self.attrs.get("system_rate", 0))

    @property
    def decimation(self) -> int:
        return int(self.attrs.get("decimation", 1))

    @property
    def sample_rate(self) -> float:
        return float(self.attrs.get("sample_rate", self.system_rate / self.decimation))

    @property
    def state(self) -> str:
        return str(self.attrs.get("state", ""))

    @property
    def provenance(self) -> Provenance:
        """The station as it ran, the overrides, version, seed and command line."""
        return Provenance.from_attrs(self.attrs)

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.signals[name]
        except KeyError:
            raise UnknownSignalError([name], self.signals) from None

    def __len__(self) -> int:
        return len(self.time)


@contextmanager
def open_recording(path: str | os.PathLike[str]) -> Iterator[Any]:
    """Open ``path`` read-only as an ``h5py.File``, in SWMR-read mode if HDF5 insists."""
    import h5py

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no recording {path}")
    try:
        f = h5py.File(path, "r")
    except OSError as plain:
        try:
            f = h5py.File(path, "r", swmr=True)
        except OSError:
            raise plain from None
    try:
        yield f
    finally:
        f.close()


def _attr(value: Any) -> Any:
    """Attribute values as plain Python: str, int, float, bool or lists of them."""
    if isinstance(value, bytes):
        return value.decode(errors="replace")
    if isinstance(value, np.ndarray):
        return [_attr(v) for v in value.tolist()]
    if isinstance(value, np.generic):
        return value.item()
    return value


def _catalogue(f: Any) -> tuple[list[str], list[str]]:
    """(original names, dataset names) in recording order."""
    if f.attrs.get("format") != layout.FORMAT or layout.TIME not in f:
        raise RecordingError(f"{f.filename} is not a vcontroller recording")
    if "signal_datasets" in f.attrs:
        datasets = [str(d) for d in _attr(f.attrs["signal_datasets"])]
    else:
        datasets = sorted(k for k in f if k != layout.TIME)
    names = [str(_attr(f[d].attrs.get("name", layout.unescape(d)))) for d in datasets]
    return names, datasets


def recording_signals(path: str | os.PathLike[str]) -> list[str]:
    """The original names of the signals in ``path``, in recording order, without loading."""
    with open_recording(path) as f:
        return _catalogue(f)[0]


def _whole_rows(f: Any, datasets: list[str]) -> int:
    """Rows present in every dataset and with a written time (NaN is the fill value)."""
    if f.swmr_mode:  # a live or killed writer's file: see the latest flushed extent
        for d in [layout.TIME, *datasets]:
            f[d].refresh()
    n = min(f[d].shape[0] for d in [layout.TIME, *datasets])
    tail = f[layout.TIME][max(0, n - 65536) : n]
    written = np.flatnonzero(~np.isnan(tail))
    return n - len(tail) + (int(written[-1]) + 1 if len(written) else 0)


def read_provenance(path: str | os.PathLike[str]) -> Provenance:
    """How ``path`` was made (its file attributes), without loading any signal."""
    with open_recording(path) as f:
        _catalogue(f)
        return Provenance.from_attrs({k: _attr(v) for k, v in f.attrs.items()})


def read_recording(path: str | os.PathLike[str], signals: Iterable[str] | None = None) -> Recording:
    """Load ``path``; ``signals`` limits which signals are read (default: all)."""
    with open_recording(path) as f:
        names, datasets = _catalogue(f)
        by_name = dict(zip(names, datasets, strict=True))
        wanted = names if signals is None else list(dict.fromkeys(signals))
        unknown = [n for n in wanted if n not in by_name]
        if unknown:
            raise UnknownSignalError(unknown, names)
        n = _whole_rows(f, datasets)
        out: dict[str, np.ndarray] = {}
        units: dict[str, str] = {}
        dims: dict[str, str] = {}
        for name in wanted:
            ds = f[by_name[name]]
            out[name] = ds[:n]
        for name in names:
            ds_attrs = f[by_name[name]].attrs
            units[name] = str(_attr(ds_attrs.get("unit", "")))
            dims[name] = str(_attr(ds_attrs.get("dimension", "")))
        return Recording(
            path=Path(path),
            time=f[layout.TIME][:n],
            signals=out,
            units=units,
            dimensions=dims,
            attrs={k: _attr(v) for k, v in f.attrs.items()},
            available=tuple(names),
        )


def repair_recording(
    path: str | os.PathLike[str], out: str | os.PathLike[str] | None = None
) -> Path:
    """Copy a recording whose writer was killed into a clean file plain h5py opens.

    The copy holds the whole rows ``read_recording`` sees; ``state`` becomes ``"writer lost"``
    if the writer never finished.  ``out`` defaults to ``NAME.repaired.h5`` beside ``path``; it
    is written under a temporary name first, so a crash never leaves a half copy behind.
    """
    import h5py

    path = Path(path)
    dest = Path(out) if out is not None else path.with_name(f"{path.stem}.repaired{path.suffix}")
    tmp = dest.with_name(f".{dest.name}.tmp")
    with open_recording(path) as src:
        _, datasets = _catalogue(src)
        n = _whole_rows(src, datasets)
        step = 1 << 20
        with h5py.File(tmp, "w") as dst:
            for key, value in src.attrs.items():
                dst.attrs[key] = value
            if dst.attrs.get("state") == layout.STATE_RECORDING:
                dst.attrs["state"] = STATE_WRITER_LOST
            dst.attrs["rows"] = np.int64(n)
            for d in [*datasets, layout.TIME]:
                s = src[d]
                c = dst.create_dataset(
                    d,
                    shape=(n,),
                    maxshape=(None,),
                    chunks=s.chunks,
                    dtype=s.dtype,
                    fillvalue=np.nan,
                    track_times=False,
                )
                for key, value in s.attrs.items():
                    c.attrs[key] = value
                for i in range(0, n, step):
                    c[i : i + step] = s[i : min(n, i + step)]
    os.replace(tmp, dest)
    return dest
