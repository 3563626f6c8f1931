"""Small text helpers shared by the rooms that talk to users: suggestions and TOML literals.

``did_you_mean`` is the one "did you mean" of the project (a name with other letter case
first, then the closest by difflib); ``toml_value`` writes a value back as the TOML literal a
station file or ``--set KEY=VALUE`` accepts, so what the program prints can be pasted back.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Iterable, Mapping
from typing import Any

__all__ = ["close_matches", "did_you_mean", "show", "toml_document", "toml_key", "toml_value"]


def close_matches(word: str, choices: Iterable[str], n: int = 1,
                  cutoff: float = 0.6) -> list[str]:
    """Up to ``n`` choices close to ``word``: the same letters in another case first."""
    pool = list(dict.fromkeys(choices))
    lowered = word.lower()
    same = [c for c in pool if c.lower() == lowered and c != word]
    rest = difflib.get_close_matches(word, pool, n=n, cutoff=cutoff)
    return list(dict.fromkeys(same + rest))[:n]


def did_you_mean(word: str, choices: Iterable[str], n: int = 1, cutoff: float = 0.6,
                 quote: str = "'", sep: str = " or ") -> str:
    """``"did you mean 'x'?"`` (or ``'x' or 'y'`` for n > 1), or ``""`` when nothing is close.

    ``quote`` and ``sep`` keep each message's own style (``"x"``, or ``a, b, c`` unquoted).
    """
    found = close_matches(word, choices, n=n, cutoff=cutoff)
    if not found:
        return ""
    return "did you mean " + sep.join(f"{quote}{f}{quote}" for f in found) + "?"


def show(text: str, limit: int = 60) -> str:
    """A string for a message: quoted, control characters escaped, long ones shortened."""
    out = []
    for ch in text[:limit]:
        if ch == '"' or ch == "\\":
            out.append("\\" + ch)
        elif ord(ch) < 32 or ord(ch) == 127:
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    more = f"... ({len(text)} characters)" if len(text) > limit else ""
    return '"' + "".join(out) + '"' + more


def _toml_string(text: str) -> str:
    out = []
    for ch in text:
        if ch == '"' or ch == "\\":
            out.append("\\" + ch)
        elif ord(ch) < 32 or ord(ch) == 127:
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def toml_key(key: str) -> str:
    """A TOML key: bare when it can be, quoted otherwise (``P``, ``"Valve Command"``)."""
    if key and all(c.isascii() and (c.isalnum() or c in "_-") for c in key):
        return key
    return _toml_string(key)


def toml_value(value: Any) -> str:
    """The TOML literal of a value read from TOML (round-trips through ``tomllib``)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return _toml_string(value)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, Mapping):
        if not value:
            return "{}"
        return "{ " + ", ".join(f"{toml_key(str(k))} = {toml_value(v)}"
                                for k, v in value.items()) + " }"
    raise TypeError(f"cannot write {type(value).__name__} {value!r} as TOML")


def _is_table_array(value: Any) -> bool:
    return (isinstance(value, list | tuple) and bool(value)
            and all(isinstance(v, Mapping) for v in value))


def _toml_table(lines: list[str], path: str, table: Mapping[str, Any]) -> None:
    """``table``'s plain keys, then its tables and arrays of tables in their order."""
    subs = []
    for k, v in table.items():
        if isinstance(v, Mapping) or _is_table_array(v):
            subs.append((toml_key(str(k)), v))
        else:
            lines.append(f"{toml_key(str(k))} = {toml_value(v)}")
    for key, v in subs:
        name = f"{path}.{key}" if path else key
        if isinstance(v, Mapping):
            lines.extend(["", f"[{name}]"])
            _toml_table(lines, name, v)
        else:
            for item in v:
                lines.extend(["", f"[[{name}]]"])
                _toml_table(lines, name, item)


def toml_document(data: Mapping[str, Any]) -> str:
    """TOML text that ``tomllib.loads`` reads back to ``data`` (a parsed station file, say).

    The one TOML writer: a recording's effective station and ``Station.from_dict`` both
    store their station as this text.  A value TOML has no literal for raises ``TypeError``.
    """
    lines: list[str] = []
    _toml_table(lines, "", data)
    return "\n".join(lines).lstrip("\n") + "\n"
