"""Build a station: collect its signals and calculations, then generate its tick function.

Two rooms do the work: station/signals.py collects and checks every signal and calculation
(``SignalCollector``), station/codegen.py generates the tick function and its state layout
(``TickGenerator``); station/layout.py names the state slots and codes both sides share.  This
module is the door the rest of the package uses, ``build_station``, and keeps the names it
always had.
"""

from __future__ import annotations

from pathlib import Path

from vcontroller.station.codegen import StationProgram, TickGenerator
from vcontroller.station.config import StationConfig
from vcontroller.station.layout import (
    EV_FAULT,
    EV_HSM,
    EV_INVALID,
    EV_LIMIT,
    HOLD,
    RUN,
    SRC_CYCLIC,
    SRC_EXTERNAL,
    SRC_HOLD,
    SRC_RAMP,
    SRC_TABLE,
    STATION_SIGNALS,
    STOP,
    WAVE,
)
from vcontroller.station.signals import (
    ChannelInfo,
    Signal,
    SignalCollector,
    StationBuildError,
    UnitInfo,
    dimension_of,
    resolve_reference,
)

__all__ = [
    "EV_FAULT",
    "EV_HSM",
    "EV_INVALID",
    "EV_LIMIT",
    "HOLD",
    "RUN",
    "SRC_CYCLIC",
    "SRC_EXTERNAL",
    "SRC_HOLD",
    "SRC_RAMP",
    "SRC_TABLE",
    "STATION_SIGNALS",
    "STOP",
    "WAVE",
    "ChannelInfo",
    "Signal",
    "StationBuildError",
    "StationProgram",
    "UnitInfo",
    "build_station",
    "dimension_of",
    "resolve_reference",
    "script_path_display",
]


def build_station(cfg: StationConfig) -> StationProgram:
    """Compile every calculation of the station and generate its tick function.

    Parameters
    ----------
    cfg : StationConfig
        A validated station (``vcontroller.station.config.load_station``).

    Returns
    -------
    StationProgram
        The generated source, its state layout and what the runtime needs.

    Raises
    ------
    StationBuildError
        Every problem found, each with its ``file:line: key``.
    """
    return TickGenerator(SignalCollector(cfg).collect()).program()


def script_path_display(path: Path) -> str:
    try:
        return str(path.relative_to(Path.cwd()))
    except ValueError:
        return str(path)
