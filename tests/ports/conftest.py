"""Port tests: make tests/ports (helpers) and tests/clients (replay clients) importable."""

from __future__ import annotations

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
for path in (HERE, HERE.parent / "clients"):
    if str(path) not in sys.path:
        sys.path.insert(0, str(path))
