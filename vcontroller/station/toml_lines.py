"""Find the line of a key in a TOML text, so station-file errors can say where they are.

tomllib gives values but no positions.  This scanner follows table headers (``[a.b]``,
``[[a.b]]`` with their running array index) and ``key = value`` lines, which is all a station
file uses, and maps each dotted path such as ``channels[0].modes[1].P`` to its line number.
Inline tables and arrays map their inner keys to the line where the value starts.
"""

from __future__ import annotations

import re

__all__ = ["key_lines", "line_of"]

_HEADER = re.compile(r"^\s*(\[\[?)\s*([^\]]+?)\s*(\]\]?)\s*(#.*)?$")
_KEY = re.compile(
    r'^\s*("(?:[^"\\]|\\.)*"|\'[^\']*\'|[A-Za-z0-9_-]+'
    r'(?:\s*\.\s*(?:"[^"]*"|[A-Za-z0-9_-]+))*)\s*='
)


def _split_dotted(text: str) -> list[str]:
    parts, cur, quote = [], "", ""
    for ch in text:
        if quote:
            if ch == quote:
                quote = ""
            else:
                cur += ch
        elif ch in "\"'":
            quote = ch
        elif ch == ".":
            parts.append(cur.strip())
            cur = ""
        else:
            cur += ch
    parts.append(cur.strip())
    return parts


def key_lines(text: str) -> dict[str, int]:
    """Map dotted paths (with [i] for arrays of tables) to 1-based line numbers."""
    lines: dict[str, int] = {}
    counters: dict[str, int] = {}
    current: list[str] = []
    depth = 0  # bracket depth of a multi-line value; keys inside it are not top-level keys
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0] if '"' not in raw and "'" not in raw else raw
        if depth == 0:
            m = _HEADER.match(line)
            if m and not _KEY.match(line):
                names = _split_dotted(m.group(2))
                resolved: list[str] = []
                # earlier parts refer to the latest element of any array of tables
                for i, name in enumerate(names):
                    base = ".".join([*resolved, name])
                    if i == len(names) - 1 and m.group(1) == "[[":
                        idx = counters.get(base, -1) + 1  # sub-arrays are keyed by the
                        counters[base] = idx  # parent's index, so they restart by themselves
                        resolved.append(f"{name}[{idx}]")
                    elif base in counters:
                        resolved.append(f"{name}[{counters[base]}]")
                    else:
                        resolved.append(name)
                current = resolved
                lines.setdefault(".".join(current), lineno)
                continue
            m = _KEY.match(line)
            if m:
                path = ".".join(current + _split_dotted(m.group(1)))
                lines.setdefault(path, lineno)
                value = line[m.end():]
                _inline_keys(value, path, lineno, lines)
                depth += _bracket_balance(value)
        else:
            depth += _bracket_balance(line)
        depth = max(depth, 0)
    return lines


def _bracket_balance(text: str) -> int:
    depth, quote = 0, ""
    for ch in text:
        if quote:
            if ch == quote:
                quote = ""
        elif ch in "\"'":
            quote = ch
        elif ch == "#":
            break
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
    return depth


def _inline_keys(value: str, path: str, lineno: int, lines: dict[str, int]) -> None:
    """Record keys of an inline table on the same line: ``params = { wn = 314 }``."""
    for m in re.finditer(r'[{,]\s*("(?:[^"\\]|\\.)*"|[A-Za-z0-9_-]+)\s*=', value):
        lines.setdefault(f"{path}.{m.group(1).strip(chr(34))}", lineno)


def line_of(lines: dict[str, int], path: str) -> int | None:
    """The line of ``path`` or of its nearest recorded parent."""
    while path:
        if path in lines:
            return lines[path]
        cut = max(path.rfind("."), path.rfind("["))
        if cut <= 0:
            break
        path = path[:cut]
    return lines.get(path)
