"""Values of the calculation compiler: a piece of generated Python with its C type.

``Val`` carries what the code generator knows about an expression (int or real, whether an
int is already wrapped to 32 bits, a compile-time constant); ``lit`` prints a constant.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

__all__ = ["Abort", "Val", "lit", "py_literal", "quote", "safe_comment"]


class Abort(Exception):
    """An expression could not be typed; its error is already reported."""


@dataclass(slots=True)
class Val:
    """A typed piece of generated code, with what is known about it at compile time."""

    code: str
    type: str  # "int" or "real"
    wrapped: bool = True  # int only: value already in [-2**31, 2**31)
    boolean: bool = False  # Python bool (result of a comparison or logical operator)
    const: float | int | None = None  # known at compile time
    simple: bool = False  # a name or literal: safe to repeat without a temporary

    @property
    def is_const(self) -> bool:
        return self.const is not None


def py_literal(value: float | int | bool) -> str:
    """A constant as generated Python: negatives in parentheses, inf and NaN as the helpers'
    names (``_inf``, ``_nan``), floats by ``repr`` so they read back bit for bit.

    The one literal writer of generated code: the calculation compiler (``lit``) and the
    station's code generator (station/codegen.py) both print constants with it.
    """
    if isinstance(value, bool):
        return "True" if value else "False"
    if isinstance(value, int):
        return str(value) if value >= 0 else f"({value})"
    value = float(value)
    if value != value:
        return "_nan"
    if value in (math.inf, -math.inf):
        return "_inf" if value > 0 else "(-_inf)"
    return repr(value) if math.copysign(1.0, value) > 0 else f"({value!r})"


def lit(value: float | int, typ: str) -> Val:
    """The literal of ``value`` in generated code; inf and NaN as the helpers' names."""
    if typ == "int":
        value = int(value)
        return Val(py_literal(value), "int", True, False, value, True)
    value = float(value)
    return Val(py_literal(value), "real", True, False, value, True)


def quote(name: str) -> str:
    """A script name for a comment: quoted, every non-printable or non-ASCII character escaped."""
    return json.dumps(name)


def safe_comment(text: str) -> str:
    """Text that stays inside a Python comment whatever it holds (no line breaks)."""
    return "".join(ch if " " <= ch <= "~" else f"\\x{ord(ch):02x}" if ord(ch) < 256
                   else f"\\u{ord(ch):04x}" for ch in text)
