"""The typed syntax tree the checker and code generator work on.

lark's parse tree is turned into these nodes once, so the later passes deal with named fields
and spans instead of positional children.  Names and numbers keep their parsed *values*; the
code generator emits only internal identifiers and literal values built from them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from vcontroller.calc.diagnostics import Span

__all__ = [
    "Assign",
    "Binary",
    "Block",
    "Break",
    "Call",
    "CallStmt",
    "Cast",
    "Continue",
    "Declaration",
    "Declarator",
    "Empty",
    "Expr",
    "For",
    "If",
    "Index",
    "Name",
    "Node",
    "Num",
    "Program",
    "Stmt",
    "Ternary",
    "Unary",
    "While",
]


@dataclass(slots=True, eq=False)
class Node:
    span: Span


# ---------- expressions ----------
@dataclass(slots=True, eq=False)
class Expr(Node):
    """An expression; its type is found by the checker."""


@dataclass(slots=True, eq=False)
class Num(Expr):
    value: int | float
    is_int: bool


@dataclass(slots=True, eq=False)
class Name(Expr):
    name: str
    quoted: bool


@dataclass(slots=True, eq=False)
class Index(Expr):
    target: Name
    index: Expr


@dataclass(slots=True, eq=False)
class Call(Expr):
    func: str
    func_span: Span
    args: list[Expr]


@dataclass(slots=True, eq=False)
class Cast(Expr):
    type: str  # "int" | "real"
    operand: Expr


@dataclass(slots=True, eq=False)
class Unary(Expr):
    op: str  # "-", "+", "!", "~"
    operand: Expr


@dataclass(slots=True, eq=False)
class Binary(Expr):
    op: str
    op_span: Span
    left: Expr
    right: Expr


@dataclass(slots=True, eq=False)
class Ternary(Expr):
    cond: Expr
    then: Expr
    other: Expr


# ---------- statements ----------
@dataclass(slots=True, eq=False)
class Stmt(Node):
    """A statement or declaration."""


@dataclass(slots=True, eq=False)
class Declarator(Node):
    name: str
    size: Expr | None
    init: Expr | list[Expr] | None


@dataclass(slots=True, eq=False)
class Declaration(Stmt):
    type: str
    declarators: list[Declarator]


@dataclass(slots=True, eq=False)
class Assign(Stmt):
    target: Name | Index
    op: str  # "=", "+=", "-=", "*=", "/="
    op_span: Span
    value: Expr


@dataclass(slots=True, eq=False)
class CallStmt(Stmt):
    call: Call


@dataclass(slots=True, eq=False)
class Block(Stmt):
    body: list[Stmt] = field(default_factory=list)


@dataclass(slots=True, eq=False)
class If(Stmt):
    cond: Expr
    then: Stmt
    other: Stmt | None


@dataclass(slots=True, eq=False)
class While(Stmt):
    cond: Expr
    body: Stmt


@dataclass(slots=True, eq=False)
class For(Stmt):
    init: Assign | None
    cond: Expr | None
    step: Assign | None
    body: Stmt


@dataclass(slots=True, eq=False)
class Break(Stmt):
    """``break;``"""


@dataclass(slots=True, eq=False)
class Continue(Stmt):
    """``continue;``"""


@dataclass(slots=True, eq=False)
class Empty(Stmt):
    """A lone ``;``."""


@dataclass(slots=True, eq=False)
class Program(Node):
    body: list[Stmt]
