"""Calculation parameters and signals documented in a script's comments (@param, @input,
@output).

The 793 keeps calculation parameters beside the expression; a file needs them written down,
so a script documents its parameters and their defaults in comments the 793 editor ignores
(docs/calc-language.md, Parameters in a script file).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

from vcontroller.calc.diagnostics import DiagnosticBag, LineIndex, Span

__all__ = ["ParamDoc", "Pragmas", "SignalDoc", "scan_pragmas"]

_PRAGMA = re.compile(r"@(param|input|output)\b[ \t]*(.*)")
_PARAM = re.compile(
    r'^(?P<name>"[^"\n]+"|[A-Za-z_][A-Za-z0-9_]*)\s*=?\s*'
    r"(?P<value>\[[^\]\n]*\]|[-+]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][-+]?[0-9]+)?)"
    r"\s*(?P<rest>.*)$"
)


@dataclass(slots=True)
class ParamDoc:
    name: str
    default: float | tuple[float, ...]
    unit: str
    description: str
    span: Span


@dataclass(slots=True)
class SignalDoc:
    name: str
    direction: str  # "input" or "output"
    unit: str
    description: str


@dataclass(slots=True)
class Pragmas:
    params: dict[str, ParamDoc] = field(default_factory=dict)
    signals: list[SignalDoc] = field(default_factory=list)


_COMMENT_SCAN = re.compile(r'"[^"\n]*"?|//|/\*')


def _comment_texts(text: str):
    """(offset, text) of each line inside comments (quoted names skipped)."""
    i, n = 0, len(text)
    search = _COMMENT_SCAN.search
    while i < n:
        m = search(text, i)
        if m is None:
            return
        tok, at = m.group(), m.start()
        if tok[0] == '"':
            i = m.end() if tok.endswith('"') and len(tok) > 1 else m.end() + 1
        elif tok == "//":
            end = text.find("\n", at)
            end = n if end < 0 else end
            yield at + 2, text[at + 2 : end]
            i = end
        else:
            end = text.find("*/", at + 2)
            end = n if end < 0 else end
            start = at + 2
            for part in text[start:end].split("\n"):
                yield start, part
                start += len(part) + 1
            i = end + 2


def scan_pragmas(text: str, bag: DiagnosticBag) -> Pragmas:
    """Read ``@param name = value unit description`` (and @input/@output) from comments.

    The 793 keeps calculation parameters beside the expression; a file needs them written down,
    so a script documents its parameters and their defaults in comments the 793 editor ignores.
    """
    out = Pragmas()
    where = LineIndex(text)
    for offset, line_text in _comment_texts(text):
        m = _PRAGMA.search(line_text)
        if not m:
            continue
        span = Span.at(*where.line_col(offset + m.start()), len(m.group(0)))
        kind, body = m.group(1), m.group(2).strip()
        if kind == "param":
            pm = _PARAM.match(body)
            if not pm:
                bag.error("malformed @param; expected '@param name = value unit description'", span)
                continue
            name = pm.group("name").strip('"')
            raw = pm.group("value")
            try:
                if raw.startswith("["):
                    inner = raw[1:-1].strip()
                    value: float | tuple[float, ...] = tuple(
                        float(v) for v in inner.split(",") if v.strip()
                    )
                    if not value:
                        raise ValueError
                else:
                    value = float(raw)
            except ValueError:
                bag.error(f"@param {name}: cannot read the value {raw!r}", span)
                continue
            rest = pm.group("rest").split(None, 1)
            unit = rest[0] if rest else ""
            desc = rest[1] if len(rest) > 1 else ""
            if name in out.params:
                bag.error(f"@param {name} is documented twice", span)
                continue
            out.params[name] = ParamDoc(name, value, unit, desc, span)
        else:
            sm = re.match(r'^("[^"\n]+"|[A-Za-z_][A-Za-z0-9_]*)\s*(.*)$', body)
            if not sm:
                bag.error(f"malformed @{kind}; expected '@{kind} \"Signal Name\" unit text'", span)
                continue
            rest = sm.group(2).split(None, 1)
            out.signals.append(
                SignalDoc(
                    sm.group(1).strip('"'),
                    kind,
                    rest[0] if rest else "",
                    rest[1] if len(rest) > 1 else "",
                )
            )
    return out
