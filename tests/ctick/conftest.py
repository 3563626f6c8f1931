"""Compiled-tick tests: make the lockstep helpers importable."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

STATION_TESTS = HERE.parent / "station"
if str(STATION_TESTS) not in sys.path:
    sys.path.insert(0, str(STATION_TESTS))


@pytest.fixture(scope="session")
def scripts(tmp_path_factory) -> dict[str, Path]:
    """The tiny plant scripts of tests/station (station_helpers), written once."""
    from station_helpers import write_scripts

    return write_scripts(tmp_path_factory.mktemp("scripts"))
