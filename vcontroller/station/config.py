"""Station files (TOML): load, apply --set overrides, validate, and turn into typed objects.

Every problem is reported with the file, the line and the dotted key it concerns
(``stations/uniaxial.toml:23: channels[0].modes[0].P: expected a number, got "fast"``), and all
problems are reported at once.  ``--set KEY=VALUE`` changes any value by its key (TOML syntax
for the value) before validation, so an override gets exactly the same checks; an unknown key
is an error naming it.  The rooms: ``schema`` (the key tree and its validation),
``overrides`` (``--set``, by index or by name) and ``typed`` (the dataclasses); this module
puts them in order and keeps their public names in one place.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

from vcontroller.station.overrides import apply_overrides, parse_key, parse_override
from vcontroller.station.schema import (
    ACTIONS,
    COMMAND_TYPES,
    HSM_STATES,
    PROTOCOLS,
    WAVEFORMS,
    StationConfigError,
    Validator,
)
from vcontroller.station.toml_lines import key_lines
from vcontroller.station.typed import (
    CalcCfg,
    ChannelCfg,
    CommandCfg,
    ConsoleCfg,
    DofCfg,
    HydraulicsCfg,
    LimitCfg,
    ModeCfg,
    PortCfg,
    RecordCfg,
    SensorCfg,
    SignalCfg,
    SpecimenCfg,
    StationConfig,
    build_config,
)

__all__ = [
    "ACTIONS",
    "COMMAND_TYPES",
    "HSM_STATES",
    "PROTOCOLS",
    "WAVEFORMS",
    "CalcCfg",
    "ChannelCfg",
    "CommandCfg",
    "ConsoleCfg",
    "DofCfg",
    "HydraulicsCfg",
    "LimitCfg",
    "ModeCfg",
    "PortCfg",
    "RecordCfg",
    "SensorCfg",
    "SignalCfg",
    "SpecimenCfg",
    "StationConfig",
    "StationConfigError",
    "apply_overrides",
    "load_station",
    "load_station_text",
    "parse_override",
]

_parse_path = parse_key  # the name station/build.py resolves "@specimen..." references with


def load_station(path: str | Path, overrides: list[str] | None = None) -> StationConfig:
    """Read, override, validate; raises StationConfigError listing every problem."""
    path = Path(path)
    name = str(path)
    try:
        data = path.read_bytes()
    except (OSError, ValueError) as exc:  # ValueError: a NUL in the path
        why = getattr(exc, "strerror", None) or str(exc)
        raise StationConfigError([f"{name}: cannot read the station file: {why}"]) from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise StationConfigError([f"{name}: not UTF-8 text (byte {exc.start})"]) from None
    return load_station_text(text, path, overrides)


def load_station_text(text: str, path: str | Path,
                      overrides: list[str] | None = None) -> StationConfig:
    """``load_station`` for text already in hand: ``path`` names it in messages, and relative
    scripts and profiles start at its folder.  Raises StationConfigError."""
    path = Path(path)
    name = str(path)
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise StationConfigError([f"{name}: invalid TOML: {exc}"]) from None
    origins, problems = apply_overrides(raw, list(overrides or []))
    lines = key_lines(text)
    v = Validator(name, lines, origins)
    v.problems.extend(problems)
    v.table("root", raw, "")
    if v.problems:
        raise StationConfigError(v.problems)
    cfg = build_config(raw, path, text, v)
    if v.problems:
        raise StationConfigError(v.problems)
    return cfg
