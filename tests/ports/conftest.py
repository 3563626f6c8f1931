"""Port tests: make tests/ports (helpers), tests/clients (replay clients) and tests/hybrid (the
station process helpers, for the port-server tests) importable."""

from __future__ import annotations

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
for path in (HERE, HERE.parent / "clients", HERE.parent / "hybrid"):
    if str(path) not in sys.path:
        sys.path.insert(0, str(path))
