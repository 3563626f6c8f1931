"""The on-disk layout of a station recording, shared by the writer and the reader.

One HDF5 file per recording, everything at the root so plain ``h5py`` users find it at once:

``/time``
    float64, station time in s (``unit="s"``, ``dimension="Time"``).
``/<dataset name>``
    float64, one per recorded signal, same length as ``/time``, attributes ``name`` (the
    original signal name), ``unit`` and ``dimension``.

Signal names such as ``"Ch 1 Displacement"`` are used as dataset names unchanged, except that
HDF5 reserves ``/`` (the path separator) and cannot hold NUL, a name may not be ``.``, and
``time`` is taken.  Those are percent-escaped, as in URLs: ``%`` -> ``%25``, ``/`` -> ``%2F``,
control characters -> ``%XX``, a leading ``.`` -> ``%2E`` and a name that is exactly ``time``
-> ``%74ime``.  So ``"Ch 1 Force/Disp"`` is stored as ``"Ch 1 Force%2FDisp"``; the ``name``
attribute always holds the original, and ``unescape`` undoes ``escape`` exactly.

File attributes: ``format``/``format_version``, ``station`` (station name), ``system_rate``
(Hz), ``system_units``, ``station_file`` (the station file's text), ``decimation`` (every K-th
tick is recorded), ``sample_rate`` (``system_rate / decimation``), ``signal_names`` (original
names in column order), ``signal_datasets`` (their dataset names), ``started`` (ISO 8601),
``state`` and, once the writer finishes, ``rows``, ``dropped_rows`` and ``ended``.

A recording made by ``vcontroller run`` also holds its provenance (vcontroller.record.provenance,
docs/running.md): ``station_path``, ``station_effective`` (TOML text of the station as it ran,
after every override), ``overrides`` (a JSON list of the ``KEY=VALUE`` overrides in the order
applied), ``seed``, ``command_line`` and ``vcontroller_version``.
"""

from __future__ import annotations

import re

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "STATE_CLOSED",
    "STATE_RECORDING",
    "STATE_STATION_LOST",
    "STATE_TERMINATED",
    "TIME",
    "escape",
    "unescape",
]

FORMAT = "vcontroller-recording"
FORMAT_VERSION = 1
TIME = "time"

# ``state`` attribute: why the file stopped growing.
STATE_RECORDING = "recording"  # still open, or the writer itself was killed
STATE_CLOSED = "closed"  # the station called Recorder.close()
STATE_STATION_LOST = "station lost"  # the station process ended without close() (crash, kill -9)
STATE_TERMINATED = "writer terminated"  # the writer got SIGTERM and finished what it had

_ESCAPED = re.compile(r"%([0-9A-Fa-f]{2})")


def escape(name: str) -> str:
    """Turn a signal name into a legal HDF5 dataset name (see the module docstring)."""
    if not name:
        raise ValueError("a recorded signal needs a non-empty name")
    out = []
    for ch in name:
        if ch == "%" or ch == "/" or ord(ch) < 0x20 or ch == "\x7f":
            out.append(f"%{ord(ch):02X}")
        else:
            out.append(ch)
    if out[0] == ".":
        out[0] = "%2E"
    text = "".join(out)
    return "%74ime" if text == TIME else text


def unescape(dataset: str) -> str:
    """Invert ``escape``: decode every ``%XX``."""
    return _ESCAPED.sub(lambda m: chr(int(m.group(1), 16)), dataset)
