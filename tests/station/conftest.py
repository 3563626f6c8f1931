"""Station tests: make the shared helpers in tests/station importable; the scripts fixture."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))


@pytest.fixture(scope="session")
def scripts(tmp_path_factory) -> dict[str, Path]:
    """The tiny plant scripts of station_helpers, written once: {name: absolute path}."""
    from station_helpers import write_scripts

    return write_scripts(tmp_path_factory.mktemp("scripts"))
