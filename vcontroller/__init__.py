"""vcontroller: a virtual MTS FlexTest/793-style controller for rehearsing hybrid tests.

``vcontroller.Station`` is the door from Python (docs/python-api.md); the names below are
imported on first use, so ``import vcontroller`` stays cheap for the CLI.
"""

from __future__ import annotations

TYPE_CHECKING = False  # not typing's: importing typing would double this module's import time
__version__ = "0.1.0"

__all__ = [
    "Server",
    "Station",
    "StationBuildError",
    "StationConfigError",
    "StationError",
    "__version__",
]

_LAZY = {
    "Server": "vcontroller.api",
    "Station": "vcontroller.api",
    "StationBuildError": "vcontroller.station.signals",
    "StationConfigError": "vcontroller.station.config",
    "StationError": "vcontroller.station.control",
}

if TYPE_CHECKING:
    from typing import Any

    from vcontroller.api import Server, Station
    from vcontroller.station.config import StationConfigError
    from vcontroller.station.control import StationError
    from vcontroller.station.signals import StationBuildError


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'vcontroller' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
