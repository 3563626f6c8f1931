"""Compiler diagnostics in GCC's format, so editors and CI logs can jump to FILE:LINE:COL.

Every problem found in a script becomes a Diagnostic; nothing in the calculation compiler is
allowed to escape as a Python traceback.
"""

from __future__ import annotations

from bisect import bisect_right
from dataclasses import dataclass, field

__all__ = ["CalcCompileError", "Diagnostic", "DiagnosticBag", "LineIndex", "Span"]


@dataclass(frozen=True, slots=True)
class Span:
    """1-based line and column of the first character, and of the character after the last."""

    line: int
    col: int
    end_line: int
    end_col: int

    @staticmethod
    def at(line: int, col: int, length: int = 1) -> Span:
        return Span(line, col, line, col + max(1, length))


class LineIndex:
    """Offset -> (line, column) by bisection over the line starts.

    Counting newlines from the start of the text for every diagnostic made a script with
    thousands of errors quadratic; this is O(log lines) per position.
    """

    __slots__ = ("starts",)

    def __init__(self, text: str):
        starts = [0]
        find = text.find
        i = find("\n")
        while i >= 0:
            starts.append(i + 1)
            i = find("\n", i + 1)
        self.starts = starts

    def line_col(self, offset: int) -> tuple[int, int]:
        i = bisect_right(self.starts, offset) - 1
        return i + 1, offset - self.starts[i] + 1


@dataclass(frozen=True, slots=True)
class Diagnostic:
    severity: str  # "error" or "warning"
    message: str
    span: Span
    filename: str

    def format(self, lines: list[str] | None) -> str:
        """``FILE:LINE:COL: error: message`` then the source line and a caret under the span."""
        head = f"{self.filename}:{self.span.line}:{self.span.col}: {self.severity}: {self.message}"
        if not lines or not 1 <= self.span.line <= len(lines):
            return head
        text = lines[self.span.line - 1].rstrip("\r\n")
        col = min(max(self.span.col, 1), len(text) + 1)
        if self.span.end_line == self.span.line:
            width = max(1, min(self.span.end_col, len(text) + 1) - col)
        else:
            width = max(1, len(text) + 1 - col)
        # Keep tabs from the source prefix so the caret lines up in any terminal.
        prefix = "".join(ch if ch == "\t" else " " for ch in text[: col - 1])
        gutter = f"{self.span.line:5d} | "
        caret = " " * (len(gutter) - 2) + "| " + prefix + "^" + "~" * (width - 1)
        return f"{head}\n{gutter}{text}\n{caret}"


@dataclass(slots=True)
class DiagnosticBag:
    """Collects the diagnostics of one file."""

    filename: str
    source: str = ""
    items: list[Diagnostic] = field(default_factory=list)

    def error(self, message: str, span: Span) -> None:
        self.items.append(Diagnostic("error", message, span, self.filename))

    def warning(self, message: str, span: Span) -> None:
        self.items.append(Diagnostic("warning", message, span, self.filename))

    @property
    def errors(self) -> list[Diagnostic]:
        return [d for d in self.items if d.severity == "error"]

    @property
    def warnings(self) -> list[Diagnostic]:
        return [d for d in self.items if d.severity == "warning"]

    def has_errors(self) -> bool:
        return any(d.severity == "error" for d in self.items)

    def sorted(self) -> list[Diagnostic]:
        return sorted(self.items, key=lambda d: (d.span.line, d.span.col))

    def render(self) -> str:
        lines = self.source.splitlines() if self.source else None
        return "\n".join(d.format(lines) for d in self.sorted())


class CalcCompileError(Exception):
    """Raised by the facade when a script has errors; carries the bag for printing."""

    def __init__(self, bag: DiagnosticBag):
        self.bag = bag
        first = bag.errors[0] if bag.errors else None
        super().__init__(
            f"{bag.filename}: {len(bag.errors)} error(s)"
            + (f"; first: {first.span.line}:{first.span.col}: {first.message}" if first else "")
        )
