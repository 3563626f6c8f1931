"""Sweep tests: the helpers importable (sweep_helpers.py, tests/rehearse/doc_helpers.py)."""

from __future__ import annotations

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
for path in (HERE, HERE.parent / "rehearse"):  # doc_helpers.py
    if str(path) not in sys.path:
        sys.path.insert(0, str(path))
