"""Write new gains into a copy of a station file's text, comments kept.

Each value is replaced on its own line (vcontroller/station/toml_lines.py maps a key to its
line); a key the mode does not have yet (a lowpass, say) goes on a new line after the mode's
last key, indented like it.  The result is checked by loading it back.
"""

from __future__ import annotations

import re
import tomllib

from vcontroller.station.toml_lines import key_lines

__all__ = ["set_mode_values"]

_VALUE = re.compile(r"^(?P<head>\s*(?:\"[^\"]*\"|[A-Za-z0-9_-]+)\s*=\s*)(?P<value>[^#\n]*?)"
                    r"(?P<tail>\s*(?:#.*)?)$")


def _fmt(v: float) -> str:
    return "0.0" if v == 0 else f"{v:.6g}" if "." in f"{v:.6g}" or "e" in f"{v:.6g}" else (
        f"{v:.6g}.0")


def set_mode_values(text: str, channel: str, mode: str, values: dict[str, float]) -> str:
    """``text`` with ``values`` (P, I, D, F, lowpass) set in the control mode's table."""
    data = tomllib.loads(text)
    chans = data.get("channels", [])
    ci = next((i for i, c in enumerate(chans) if c.get("name") == channel), None)
    if ci is None:
        raise ValueError(f'the station file has no control channel "{channel}"')
    modes = chans[ci].get("modes", [])
    mi = next((j for j, m in enumerate(modes) if m.get("name") == mode), None)
    if mi is None:
        raise ValueError(f'control channel "{channel}" has no control mode "{mode}"')
    lines = text.splitlines(keepends=True)
    where = key_lines(text)
    base = f"channels[{ci}].modes[{mi}]"
    inserts: list[tuple[int, str]] = []
    for key, v in values.items():
        ln = where.get(f"{base}.{key}")
        if ln is not None:
            raw = lines[ln - 1]
            eol = raw[len(raw.rstrip("\r\n")):]
            m = _VALUE.match(raw.rstrip("\r\n"))
            if m is None:
                raise ValueError(f"line {ln} ({raw.strip()}) is not a plain key = value line")
            value = _fmt(v)
            tail = m.group("tail")
            # keep the comment in its column where the new value leaves room
            width = len(m.group("value")) + len(tail) - len(tail.lstrip())
            pad = " " * max(1, width - len(value)) if tail.strip() else ""
            lines[ln - 1] = m.group("head") + value + (pad + tail.lstrip() if tail.strip()
                                                       else "") + eol
        else:
            last = max((n for k, n in where.items() if k.startswith(base + ".")),
                       default=where.get(base))
            if last is None:
                raise ValueError(f"cannot find {base} in the text")
            ref = lines[last - 1]
            indent = ref[: len(ref) - len(ref.lstrip())]
            inserts.append((last, f"{indent}{key} = {_fmt(v)}\n"))
    for after, line in sorted(inserts, reverse=True):
        lines.insert(after, line)
    out = "".join(lines)
    got = tomllib.loads(out)["channels"][ci]["modes"][mi]
    for key, v in values.items():
        if abs(float(got[key]) - float(_fmt(v))) > 0:
            raise ValueError(f"{key} did not land in the text")
    return out
