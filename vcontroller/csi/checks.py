"""Argument checks shared by the CSI client's objects: a clear CsiException, not a TypeError."""

from __future__ import annotations

import math

from vcontroller.csi.errors import CsiException

__all__ = ["count", "finite"]


def finite(value: object, what: str) -> float:
    """``value`` as a finite float, else a CsiException naming ``what``."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise CsiException(f"{what} must be a number, not {type(value).__name__}")
    result = float(value)
    if not math.isfinite(result):
        raise CsiException(f"{what} must be finite (got {result!r})")
    return result


def count(value: object, what: str) -> int:
    """``value`` as a non-negative int, else a CsiException naming ``what``."""
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise CsiException(f"{what} must be a non-negative int (got {value!r})")
    return value

