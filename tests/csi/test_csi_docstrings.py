"""numpydoc docstrings of ``vcontroller.csi``: documented parameters match the signatures.

The checker (tests/docstring_check.py) is shared with other rooms' API tests; its own
behaviour is tested first, on small examples, so a checker that accepts everything cannot
pass unnoticed.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import docstring_check as dc

import vcontroller.csi
from vcontroller.csi import config, objects, protocol

_EXPORTED = set(vcontroller.csi.__all__)
ITEMS = dc.api_items(vcontroller.csi) + [
    (f"{module.__name__.rsplit('.', 1)[1]}.{name}", obj)
    for module in (protocol, config, objects)
    for name, obj in dc.api_items(module)
    if name.split(".")[0] not in _EXPORTED  # checked once, under the package's name
]


def test_the_api_is_all_there() -> None:
    names = {name for name, _ in ITEMS}
    assert len(ITEMS) > 150
    for expected in ("CsiController.acquireFeedback", "CsiFactory.newController",
                     "Ramp.setRampTime", "Profile.load", "Configuration.fromDict",
                     "CsiList.add", "protocol.encode_request", "protocol.LineBuffer.feed",
                     "Mts793Dimension.getUnits", "CsiControllerState.fromWire",
                     "config.load", "config.from_dict", "objects.ControlChannelList",
                     "protocol.ProtocolError"):
        assert expected in names, expected


@pytest.mark.parametrize(("name", "obj"), ITEMS, ids=[name for name, _ in ITEMS])
def test_docstring(name: str, obj: Any) -> None:
    assert dc.problems(name, obj) == []


# ------------------------------------------------------------------ the checker itself


def good(a: int, *rest: float, key: str = "", **extra: Any) -> int:
    """Sum things.

    Parameters
    ----------
    a : int
        First.
    *rest : float
        More.
    key : str, optional
        A key,
        on two lines.
    **extra
        Anything else.

    Returns
    -------
    int
        The sum.
    """
    return a


def undocumented(a: int, b: int) -> None:
    """Does something.

    Parameters
    ----------
    a : int
        Only a.
    c : int
        Not a parameter.
    """


def grouped(x: float, y: float) -> float:
    """Adds.

    Parameters
    ----------
    x, y : float
        The operands.
    """
    return x + y


def no_doc(a: int) -> None:
    pass


def getter() -> float:
    """The value (a getter needs no Returns section)."""
    return 0.0


class Point:
    """A point.

    Parameters
    ----------
    x : float
        Abscissa.
    """

    def __init__(self, x: float, y: float) -> None:
        self.x, self.y = x, y

    def scaled(self, k: float) -> Point:
        """Scaled copy.

        Parameters
        ----------
        k : float
            Factor.

        Returns
        -------
        Point
            The copy.
        """
        return Point(self.x * k, self.y * k)

    @property
    def norm(self) -> float:
        return abs(self.x)


def test_checker_accepts_a_complete_docstring() -> None:
    assert dc.documented_parameters(good.__doc__ or "") == ["a", "*rest", "key", "**extra"]
    assert dc.signature_parameters(good) == ["a", "*rest", "key", "**extra"]
    assert dc.problems("good", good) == []
    assert dc.problems("getter", getter) == []
    assert dc.problems("Point.scaled", Point.scaled) == []


def test_checker_reports_what_is_wrong() -> None:
    assert dc.problems("undocumented", undocumented) == [
        "undocumented: Parameters section: undocumented ['b']; documented but not in the "
        "signature ['c']"
    ]
    assert dc.problems("grouped", grouped) == [
        "grouped: returns a value but has no Returns section"
    ]
    assert dc.problems("no_doc", no_doc) == ["no_doc: no docstring"]
    assert dc.problems("Point", Point) == ["Point: Parameters section: undocumented ['y']"]
    assert dc.problems("Point.norm", Point.__dict__["norm"]) == ["Point.norm: no docstring"]


def test_checker_lists_class_members_once() -> None:
    module = type(sys)("example")
    module.__all__ = ["Point", "good"]  # type: ignore[attr-defined]
    module.Point, module.good = Point, good  # type: ignore[attr-defined]
    assert [name for name, _ in dc.api_items(module)] == [
        "Point", "Point.scaled", "Point.norm", "good"
    ]
