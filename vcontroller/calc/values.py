"""Values of the calculation compiler: a piece of generated Python with its C type.

``Val`` carries what the code generator knows about an expression (int or real, whether an
int is already wrapped to 32 bits, a compile-time constant); ``lit`` prints a constant.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

__all__ = ["Abort", "Val", "lit", "quote", "safe_comment"]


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


def lit(value: float | int, typ: str) -> Val:
    """The literal of ``value`` in generated code; inf and NaN as the helpers' names."""
    if typ == "int":
        value = int(value)
        code = str(value) if value >= 0 else f"({value})"
        return Val(code, "int", True, False, value, True)
    value = float(value)
    if value != value:
        code = "_nan"
    elif value in (math.inf, -math.inf):
        code = "_inf" if value > 0 else "(-_inf)"
    else:
        code = repr(value) if math.copysign(1.0, value) > 0 else f"({value!r})"
    return Val(code, "real", True, False, value, True)


def quote(name: str) -> str:
    """A script name for a comment: quoted, every non-printable or non-ASCII character escaped."""
    return json.dumps(name)


def safe_comment(text: str) -> str:
    """Text that stays inside a Python comment whatever it holds (no line breaks)."""
    return "".join(ch if " " <= ch <= "~" else f"\\x{ord(ch):02x}" if ord(ch) < 256
                   else f"\\u{ord(ch):04x}" for ch in text)
