"""Facade tests: the hybrid helpers (openseespy clients, watchdog) importable, and every test
under the process watchdog, as in tests/hybrid."""

from __future__ import annotations

import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

TESTS = Path(__file__).resolve().parents[1]
for path in (TESTS / "api", TESTS / "hybrid", TESTS / "ports", TESTS / "clients"):
    if str(path) not in sys.path:
        sys.path.insert(0, str(path))

from hybrid_helpers import TEST_BUDGET, WATCHDOG  # noqa: E402


@pytest.fixture(autouse=True)
def watchdog(request: pytest.FixtureRequest) -> Iterator[None]:
    """Kill every process the test started if it runs past TEST_BUDGET, and fail it."""
    WATCHDOG.fired = ""
    WATCHDOG.arm(TEST_BUDGET, request.node.nodeid)
    yield
    WATCHDOG.disarm()
    if WATCHDOG.fired:
        pytest.fail(f"watchdog: {WATCHDOG.fired}; every process it started was killed")
