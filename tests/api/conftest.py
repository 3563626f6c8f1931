"""Facade tests: the hybrid helpers (openseespy clients, watchdog) importable, and every test
under the process watchdog, as in tests/hybrid."""

from __future__ import annotations

import sys
from pathlib import Path

TESTS = Path(__file__).resolve().parents[1]
for path in (TESTS / "api", TESTS / "hybrid", TESTS / "ports", TESTS / "clients"):
    if str(path) not in sys.path:
        sys.path.insert(0, str(path))

from hybrid_helpers import watchdog  # noqa: E402, F401  (the autouse watchdog fixture)

