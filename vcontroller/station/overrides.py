"""``--set KEY=VALUE``: change any value of a station file before it is validated.

A key is a dotted path through the file's tables (docs/station-file.md, "Changing values"):
``station.seed``, ``channels[0].modes[1].P`` (an entry of an array by index, or
``channels.0.modes.1.P``), and an entry by its name: ``channels["Ch 1"].modes["Force"].P``,
``calculated["Swivel friction"].params.fc``, ``sensors["Ch 1 Force"].noise`` (sensors and
limits are named by their signal, port DOFs by their channel).  A table key with spaces is
quoted as in TOML: ``calculated["Servovalve"].bind."Valve Command"``.  The value is TOML.
Overrides are applied to the parsed file, so they get exactly the checks the file gets; an
unknown key or name is an error naming it, with the closest names suggested.
"""

from __future__ import annotations

import tomllib
from pathlib import PurePath
from typing import Any

from vcontroller.station.schema import IDENTITY, SCHEMA, shown_key
from vcontroller.text import did_you_mean, show, toml_key

__all__ = [
    "Name",
    "apply_overrides",
    "entry_name",
    "format_key",
    "get_value",
    "parse_key",
    "parse_override",
    "resolve_key",
    "split_assignment",
]


class Name(str):
    """An array entry addressed by its name (``["Ch 1"]``), not a table key."""

    __slots__ = ()


def _quoted(path: str, i: int) -> tuple[str, int]:
    """The string quoted at ``path[i]`` (" with \\ escapes, or ') and the index after it."""
    q = path[i]
    out = []
    j = i + 1
    while j < len(path):
        ch = path[j]
        if ch == q:
            return "".join(out), j + 1
        if ch == "\\" and q == '"' and j + 1 < len(path):
            j += 1
            ch = path[j]
        out.append(ch)
        j += 1
    raise ValueError(f"unclosed quote in {path!r}")


def parse_key(path: str) -> list[str | int]:
    """``channels["Ch 1"].modes[0].P`` -> ["channels", Name("Ch 1"), "modes", 0, "P"].

    ``channels.0.P`` is the dotted form of an index; ``bind."Valve Command"`` a quoted key.
    """
    parts: list[str | int] = []
    i, n = 0, len(path)
    cur = ""
    quoted = False

    def flush() -> None:
        nonlocal cur, quoted
        if cur or quoted:
            parts.append(int(cur) if cur.isdigit() and not quoted else cur)
        cur, quoted = "", False

    while i < n:
        ch = path[i]
        if ch in "\"'":
            text, i = _quoted(path, i)
            cur += text
            quoted = True
            continue
        if ch == ".":
            flush()
        elif ch == "[":
            flush()
            j = i + 1
            while j < n and path[j] == " ":
                j += 1
            if j < n and path[j] in "\"'":
                text, j = _quoted(path, j)
                while j < n and path[j] == " ":
                    j += 1
                if j >= n or path[j] != "]":
                    raise ValueError(f"expected ] after the name in {path!r}")
                parts.append(Name(text))
                i = j + 1
            else:
                k = path.index("]", i)
                parts.append(int(path[i + 1 : k].strip()))
                i = k + 1
            continue
        else:
            cur += ch
        i += 1
    flush()
    return parts


def format_key(parts: list[str | int]) -> str:
    """The text of a key: indices as ``[i]``, names as ``["name"]``, odd keys quoted."""
    out = ""
    for p in parts:
        if isinstance(p, int):
            out += f"[{p}]"
        elif isinstance(p, Name):
            out += "[" + _quote_name(p) + "]"
        else:  # a key of digits is quoted, or it would read as an index
            out += ("." if out else "") + (_quote_name(p) if p.isdigit() else toml_key(p))
    return out


def _quote_name(name: str) -> str:
    return '"' + name.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _index_key(parts: list[str | int]) -> str:
    """A resolved key as the validator names it: ``channels[0].modes[1].P``."""
    out = ""
    for p in parts:
        out += f"[{p}]" if isinstance(p, int) else ("." if out else "") + str(p)
    return out


def entry_name(kind: str, entry: dict) -> str | None:
    """The name an array entry is addressed by (a calculated signal's defaults to its script)."""
    key = IDENTITY.get(kind)
    if key is None or not isinstance(entry, dict):
        return None
    value = entry.get(key)
    if value is None and kind == "calculated" and isinstance(entry.get("script"), str):
        try:
            value = PurePath(entry["script"]).stem
        except (TypeError, ValueError):
            return None
    return value if isinstance(value, str) else None


def split_assignment(text: str) -> tuple[str, str] | None:
    """KEY=VALUE at the first ``=`` outside quotes (a name may hold one)."""
    quote = ""
    i = 0
    while i < len(text):
        ch = text[i]
        if quote:
            if ch == "\\" and quote == '"':
                i += 1
            elif ch == quote:
                quote = ""
        elif ch in "\"'":
            quote = ch
        elif ch == "=":
            return text[:i], text[i + 1 :]
        i += 1
    return None


def parse_override(text: str) -> tuple[list[str | int], Any]:
    split = split_assignment(text)
    if split is None or not split[0].strip():
        raise ValueError(f"--set {text!r}: expected KEY=VALUE")
    key, value = split
    try:
        parts = parse_key(key.strip())
    except (ValueError, IndexError):
        raise ValueError(f"--set {text!r}: cannot read the key {key.strip()!r}") from None
    if not parts or not isinstance(parts[0], str) or isinstance(parts[0], Name):
        raise ValueError(f"--set {text!r}: the key must start with a table name")
    value = value.strip()
    try:
        parsed = tomllib.loads(f"v = {value}")["v"]
    except tomllib.TOMLDecodeError:
        if value and all(c not in value for c in "[]{}\"'=\n"):
            parsed = value  # a bare word: take it as a string
        else:
            raise ValueError(f"--set {key.strip()}: {value!r} is not a TOML value") from None
    return parts, parsed


def _child_kind(kind: str, key: str) -> str:
    spec = SCHEMA.get(kind, {}).get(key)
    if spec is None:
        return ""
    return spec.type.split(":", 1)[1] if ":" in spec.type else spec.type


def _find(node: list, kind: str, name: str, here: str) -> int | str:
    """The index of the entry called ``name``, or the problem."""
    names = [entry_name(kind, e) for e in node]
    hits = [i for i, n in enumerate(names) if n == name]
    if len(hits) == 1:
        return hits[0]
    if hits:
        return (f"{here}[{_quote_name(name)}] names {len(hits)} entries "
                f"({', '.join(f'[{i}]' for i in hits)}); use the index")
    known = [n for n in names if n is not None]
    hint = did_you_mean(name, known, n=3, quote='"')
    listing = ", ".join(_quote_name(n) for n in known[:10])
    listing += f" and {len(known) - 10} more" if len(known) > 10 else ""
    what = f"; {hint}" if hint else ""
    key = IDENTITY.get(kind, "name")
    return (f"no {here}[{_quote_name(name)}] (no entry with {key} = {show(name)}){what}"
            + (f"; there are: {listing}" if listing else f"; {here} is empty"))


def resolve_key(raw: dict, parts: list[str | int], create: bool = False
                ) -> tuple[Any, list[str | int], str] | str:
    """(parent node, resolved parts, kind of the parent) of a key, or the problem.

    Names become indices.  With ``create``, missing tables on the way are made (a table the
    file leaves out, such as ``[record]`` or an entry's ``params``).
    """
    node: Any = raw
    kind = "root"
    resolved: list[str | int] = []
    for depth, part in enumerate(parts[:-1]):
        here = format_key(parts[:depth])  # as the user wrote it
        if isinstance(node, list):
            if isinstance(part, Name):
                found = _find(node, kind, part, here)
                if isinstance(found, str):
                    return found
                part = found
            if not isinstance(part, int):
                return f"{here} is an array: give an index or a name, not .{part}"
            if not -len(node) <= part < len(node):
                return f"no {here}[{part}] (there are {len(node)})"
            resolved.append(part if part >= 0 else len(node) + part)
            node = node[part]
            continue
        if not isinstance(node, dict):
            return f"{here} is not a table"
        if isinstance(part, int):
            return f"{here} is a table, not an array: no [{part}] in it"
        spec = SCHEMA.get(kind, {}).get(part) if kind else None
        if part not in node:
            if kind and spec is None:
                allowed = ", ".join(SCHEMA.get(kind, {}))
                where = kind if kind != "root" else "the station file"
                return f"unknown key '{part}' in {where}; allowed: {allowed}"
            if spec is not None and spec.type.startswith("tables:"):
                return f"there is no {format_key(parts[: depth + 1])}[0] to set"
            if spec is not None and not (spec.type.startswith("table:")
                                         or spec.type in ("params", "bind")):
                return f"{format_key(parts[: depth + 1])} is not a table"
            if not create:
                return f"no {format_key(parts[: depth + 1])} in the station file"
            node[part] = {}
        resolved.append(str(part))
        kind = _child_kind(kind, part) if kind else ""
        if kind in ("params", "bind"):
            kind = ""  # free keys below: any name
        node = node[part]
    return node, resolved, kind


def get_value(raw: dict, key: str) -> Any:
    """The value at a key (``KeyError`` naming the problem)."""
    parts = parse_key(key)
    found = resolve_key(raw, parts)
    if isinstance(found, str):
        raise KeyError(found)
    node, _, kind = found
    last = parts[-1]
    if isinstance(node, list):
        if isinstance(last, Name):
            idx = _find(node, kind, last, "")
            if isinstance(idx, str):
                raise KeyError(idx)
            last = idx
        return node[last]
    if isinstance(node, dict) and not isinstance(last, int) and last in node:
        return node[last]
    raise KeyError(f"no {key} in the station file")


def apply_overrides(raw: dict, overrides: list[str]) -> tuple[dict[str, str], list[str]]:
    """Apply --set values in place; returns (resolved path -> origin text, problems)."""
    origins: dict[str, str] = {}
    problems: list[str] = []
    for given in overrides:
        text = shown_key(given, 400)  # as messages show it
        try:
            parts, value = parse_override(given)
        except ValueError as exc:
            problems.append(shown_key(str(exc), 400))
            continue
        found = resolve_key(raw, parts, create=True)
        if isinstance(found, str):
            problems.append(f"--set {text}: {found}")
            continue
        node, resolved, kind = found
        last = parts[-1]
        here = format_key(parts[:-1])
        if isinstance(node, list):
            if isinstance(last, Name):
                idx = _find(node, kind, last, here)
                if isinstance(idx, str):
                    problems.append(f"--set {text}: {idx}")
                    continue
                last = idx
            if not isinstance(last, int) or not -len(node) <= last < len(node):
                problems.append(f"--set {text}: no such index {last} (there are {len(node)})")
                continue
            node[last] = value
            resolved.append(last if last >= 0 else len(node) + last)
        elif isinstance(node, dict):
            if isinstance(last, int):
                problems.append(f"--set {text}: {here} is a table, not an array")
                continue
            schema = SCHEMA.get(kind) if kind else None
            if schema is not None and last not in schema:
                hint = did_you_mean(last, schema)
                hint = f" ({hint})" if hint else ""
                problems.append(f"--set {text}: unknown key '{last}'{hint}; allowed here: "
                                f"{', '.join(schema)}")
                continue
            node[str(last)] = value
            resolved.append(str(last))
        else:
            problems.append(f"--set {text}: {here} is not a table")
            continue
        origins[_index_key(resolved)] = f"--set {given}"  # the validator shortens it
    return origins, [shown_key(p, 600) for p in problems]
