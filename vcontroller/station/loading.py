"""Station files that are not files: TOML text in hand, or a dict shaped like the parsed file.

``load_station`` (station/config.py) reads a path; ``config_from_text`` takes the text itself
(``Station.from_toml``), and ``toml_text`` writes a dict back as TOML (``Station.from_dict``
builds from that text, so a recording stores a station file for it too).
"""

from __future__ import annotations

import json
import math
import re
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


_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def _toml_key(key: str) -> str:
    return key if _BARE_KEY.match(key) else _toml_string(key)


def _toml_string(s: str) -> str:
    return json.dumps(s, ensure_ascii=False).replace("\x7f", "\\u007f")


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if v != v:
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return _toml_string(v)
    if isinstance(v, Mapping):
        return "{ " + ", ".join(f"{_toml_key(str(k))} = {_toml_value(x)}"
                                for k, x in v.items()) + " }"
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise StationConfigError([f"<dict>: cannot write {type(v).__name__} {v!r} as TOML"])


def _toml_table(d: Mapping, prefix: str, out: list[str]) -> None:
    """``d`` as TOML: plain keys, then sub-tables, then arrays of tables."""
    subs, arrays = [], []
    for k, v in d.items():
        key = _toml_key(str(k))
        if isinstance(v, Mapping):
            subs.append((key, v))
        elif isinstance(v, list) and v and all(isinstance(x, Mapping) for x in v):
            arrays.append((key, v))
        else:
            out.append(f"{key} = {_toml_value(v)}")
    for key, v in subs:
        out.append(f"\n[{prefix}{key}]")
        _toml_table(v, f"{prefix}{key}.", out)
    for key, items in arrays:
        for item in items:
            out.append(f"\n[[{prefix}{key}]]")
            _toml_table(item, f"{prefix}{key}.", out)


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
    out: list[str] = []
    _toml_table(d, "", out)
    return "\n".join(out).lstrip("\n") + "\n"
