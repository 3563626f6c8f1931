"""MAST tests: the shared helpers here and tests/hybrid's (stations in their own process, the
process watchdog) importable; every test runs under that watchdog."""

from __future__ import annotations

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
for path in (HERE, HERE.parent / "hybrid", HERE.parent / "ports", HERE.parent / "station"):
    if str(path) not in sys.path:
        sys.path.insert(0, str(path))

from hybrid_helpers import watchdog  # noqa: E402, F401  (the autouse watchdog fixture)
