"""The C++ CSI library's tests: the hybrid helpers (real stations under the process watchdog)
on the path, and the library and driver built once per session by the commands
docs/mtscsi.md shows (``mtscsi_helpers.build``)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
for path in (HERE, HERE.parent / "hybrid", HERE.parent / "ports", HERE.parent / "clients"):
    if str(path) not in sys.path:
        sys.path.insert(0, str(path))

from hybrid_helpers import watchdog  # noqa: E402, F401  (the autouse watchdog fixture)
from mtscsi_helpers import Build, build  # noqa: E402


@pytest.fixture(scope="session")
def built(tmp_path_factory: pytest.TempPathFactory) -> Build:
    """libMtsCsiCom.so, MtsCsi.h and the driver, built into a temporary folder."""
    return build(tmp_path_factory.mktemp("mtscsi"))
