"""numpydoc docstrings of the facade (``vcontroller.Station``, ``Server``, the errors) match
their signatures, with the checker the CSI client's API test uses (tests/docstring_check.py)."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import docstring_check as dc

import vcontroller

ITEMS = dc.api_items(vcontroller, list(vcontroller.__all__))


def test_the_facade_is_all_there() -> None:
    names = {name for name, _ in ITEMS}
    for expected in ("Station", "Station.from_file", "Station.from_toml", "Station.from_dict",
                     "Station.run", "Station.value", "Station.read", "Station.ramp",
                     "Station.record", "Station.serve", "Station.set_gains",
                     "Station.set_limit", "Server.stop"):
        assert expected in names


@pytest.mark.parametrize(("name", "obj"), ITEMS, ids=[name for name, _ in ITEMS])
def test_docstring(name: str, obj: Any) -> None:
    assert dc.problems(name, obj) == []
