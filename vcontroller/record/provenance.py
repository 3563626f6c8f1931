"""Where a recording came from: the effective station, the overrides, version, seed, command.

A recording must let its reader rerun it: ``vcontroller run --record`` stores the station as
it ran (after every ``--set``) as TOML text, the overrides in the order given, the package
version, the noise seed and the command line (file attributes, see vcontroller.record.layout).
``to_toml`` writes the effective station; ``Provenance`` is what ``Recording.provenance``
gives back and ``vcontroller plot FILE.h5 --info`` prints.  Script paths in the effective
station stay as written: relative ones are relative to ``station_path``'s directory.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from vcontroller.text import toml_document

__all__ = ["Provenance", "to_toml"]


def to_toml(data: Mapping[str, Any]) -> str:
    """TOML text that ``tomllib.loads`` reads back to ``data`` (a parsed station file)."""
    return toml_document(data)


@dataclass(frozen=True)
class Provenance:
    """How a recording was made (empty fields: an older file, or not recorded by ``run``)."""

    station: str = ""
    station_path: str = ""
    station_file: str = ""  # the station file's text as it was on disk
    effective_station: str = ""  # TOML text of the station as it ran, after every --set
    overrides: list[str] = field(default_factory=list)
    seed: int | None = None
    version: str = ""
    command_line: str = ""
    started: str = ""
    ended: str = ""
    state: str = ""

    @classmethod
    def from_attrs(cls, attrs: Mapping[str, Any]) -> Provenance:
        raw = attrs.get("overrides", "[]")
        try:
            overrides = json.loads(raw) if isinstance(raw, str) else list(raw)
        except ValueError:
            overrides = [str(raw)]
        seed = attrs.get("seed")
        return cls(
            station=str(attrs.get("station", "")),
            station_path=str(attrs.get("station_path", "")),
            station_file=str(attrs.get("station_file", "")),
            effective_station=str(attrs.get("station_effective", "")),
            overrides=[str(o) for o in overrides],
            seed=int(seed) if isinstance(seed, int | float) else None,
            version=str(attrs.get("vcontroller_version", "")),
            command_line=str(attrs.get("command_line", "")),
            started=str(attrs.get("started", "")),
            ended=str(attrs.get("ended", "")),
            state=str(attrs.get("state", "")),
        )

    def describe(self, with_station: bool = True) -> str:
        """The text ``vcontroller plot --info`` prints."""
        rows = [
            ("station", self.station),
            ("station file", self.station_path),
            ("command line", self.command_line),
            ("overrides", " ".join(f"--set {o}" for o in self.overrides) or "(none)"),
            ("seed", "" if self.seed is None else str(self.seed)),
            ("vcontroller", self.version),
            ("started", self.started),
            ("ended", self.ended),
            ("state", self.state),
        ]
        out = [f"{k + ':':14} {v}" for k, v in rows if v]
        if with_station and self.effective_station:
            out += ["", "# the station as it ran (after every --set):", self.effective_station]
        return "\n".join(out).rstrip("\n") + "\n"
