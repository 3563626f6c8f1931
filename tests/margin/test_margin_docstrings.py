"""numpydoc docstrings of the margin API (vcontroller.hybrid.margin) match their signatures
(the checker of tests/docstring_check.py)."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import docstring_check as dc

from vcontroller.hybrid import margin

ITEMS = dc.api_items(margin)


@pytest.mark.parametrize(("name", "obj"), ITEMS, ids=[name for name, _ in ITEMS])
def test_margin_docstrings(name: str, obj: Any) -> None:
    assert dc.problems(name, obj) == []
