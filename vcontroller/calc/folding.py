"""Constant folding: compile-time values with exactly the run-time semantics.

A folded expression must give the bits the generated code would give at run time (32-bit
wrapping, C division and remainder, IEEE division by zero), so folding never changes what a
script computes, only when.
"""

from __future__ import annotations

from vcontroller.calc.runtime import div0, wrap32

__all__ = ["fold_binary"]


def fold_binary(op: str, a: float | int, b: float | int, typ: str) -> float | int | None:
    """Compile-time value of ``a op b`` with exactly the run-time semantics, or None."""
    if typ == "int":
        a, b = int(a), int(b)
        if op == "+":
            return wrap32(a + b)
        if op == "-":
            return wrap32(a - b)
        if op == "*":
            return wrap32(a * b)
        if op in ("/", "%"):
            if b == 0:
                return None  # leave it to run time, which faults with a position
            q = abs(a) // abs(b)
            if op == "/":
                return wrap32(q if (a < 0) == (b < 0) else -q)
            r = abs(a) % abs(b)
            return -r if a < 0 else r
        if op == "<<":
            return wrap32(a << (b & 31))
        if op == ">>":
            return a >> (b & 31)
        if op == "&":
            return a & b
        if op == "|":
            return a | b
        if op == "^":
            return a ^ b
    else:
        a, b = float(a), float(b)
        if op == "+":
            return a + b
        if op == "-":
            return a - b
        if op == "*":
            return a * b
        if op == "/":
            return a / b if b != 0.0 else div0(a, b)
    if op == "<":
        return int(a < b)
    if op == ">":
        return int(a > b)
    if op == "<=":
        return int(a <= b)
    if op == ">=":
        return int(a >= b)
    if op == "==":
        return int(a == b)
    if op == "!=":
        return int(a != b)
    return None
