"""Station files that are not files: TOML text in hand, or a dict shaped like the parsed file.

``load_station`` (station/config.py) reads a path; ``config_from_text`` takes the text itself
(``Station.from_toml``), and ``toml_text`` writes a dict back as TOML (``Station.from_dict``
builds from that text, so a recording stores a station file for it too).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from vcontroller.station.config import StationConfig, StationConfigError

__all__ = ["config_from_text", "toml_text"]


def config_from_text(text: str, path: Path, overrides: Sequence[str]) -> StationConfig:
    """``load_station`` for text already in hand (station/config.py's steps after reading).

    Parameters
    ----------
    text : str
        The station file's text.
    path : Path
        The name messages give the file; relative scripts and profiles start at its folder.
    overrides : sequence of str
        ``"KEY=VALUE"`` changes by dotted path, as ``vcontroller run --set``.

    Returns
    -------
    StationConfig
        The validated station.

    Raises
    ------
    StationConfigError
        Every problem found, one per line.
    """
    from vcontroller.station.config import load_station_text

    return load_station_text(text, path, list(overrides))


def toml_text(d: Mapping[str, Any]) -> str:
    """A station dict as TOML text (what a recording stores as its station file).

    Parameters
    ----------
    d : mapping
        Tables, arrays of tables and values, as ``tomllib.loads`` gives them.

    Returns
    -------
    str
        TOML that ``tomllib.loads`` reads back to ``d``.
    """
    from vcontroller.text import toml_document

    try:
        return toml_document(d)
    except TypeError as exc:
        raise StationConfigError([f"<dict>: {exc}"]) from None
