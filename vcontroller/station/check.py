"""`vcontroller check station.toml`: the station file and every script it uses."""

from __future__ import annotations

from vcontroller.station.build import StationBuildError, build_station
from vcontroller.station.config import StationConfigError, load_station

__all__ = ["check_station"]


def check_station(path: str, overrides: list[str] | None = None) -> tuple[int, int, str]:
    """(errors, warnings, text to print) for one station file."""
    try:
        cfg = load_station(path, overrides)
    except StationConfigError as exc:
        return len(exc.problems), 0, "\n".join(f"{p}" if ": " in p else f"{path}: {p}"
                                               for p in exc.problems)
    try:
        program = build_station(cfg)
    except StationBuildError as exc:
        script_text = exc.rendered
        errors = sum(len(b.errors) for b in _bags(exc)) or len(exc.problems)
        lines = [script_text] if script_text else []
        lines += [p for p in exc.problems if not p.endswith("has errors")]
        warnings = sum(len(b.warnings) for b in _bags(exc))
        return max(errors, 1), warnings, "\n".join(x for x in lines if x)
    rendered = "\n".join(b.render() for b in program.bags if b.items)
    warnings = sum(len(b.warnings) for b in program.bags)
    return 0, warnings, rendered


def _bags(exc: StationBuildError):
    return getattr(exc, "bags", [])
