"""What a sweep varies: ``--vary KEY=SPEC`` read and expanded into a case table (docs/sweeps.md).

A SPEC is a list of TOML values ``a,b,c`` (a bare word is a string, as ``--set`` takes it), a
range ``a:b:n`` (n values from a to b, linear) or ``a:b:n:log`` (geometric), or a distribution
``normal(mu,sigma)`` / ``uniform(a,b)`` drawn ``--samples`` times.  The design is the full
grid of the lists and ranges, or a Latin hypercube (``lhs``, seeded) of ``--samples`` cases in
which a list is drawn by index, a range over its interval (log-uniform for ``:log``) and a
distribution through its quantile function.  Every problem is a ``SpecError`` naming the key.
"""

from __future__ import annotations

import itertools
import math
import re
import tomllib
from dataclasses import dataclass
from typing import Any

from vcontroller.station.overrides import split_assignment
from vcontroller.text import toml_value

__all__ = ["MODEL_PREFIX", "SpecError", "Vary", "case_overrides", "case_table", "parse_vary",
           "split_key_value"]

MODEL_PREFIX = "model."  # a model-file key (docs/model-file.md), not a station key
MAX_CASES = 1_000_000  # a grid beyond this is a typo, not a study

_NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_RANGE = re.compile(rf"^\s*({_NUM})\s*:\s*({_NUM})\s*:\s*(\d+)\s*(?::\s*(log)\s*)?$")
_DIST = re.compile(rf"^\s*(normal|uniform)\s*\(\s*({_NUM})\s*,\s*({_NUM})\s*\)\s*$")


class SpecError(ValueError):
    """A --vary (or --boundary) that cannot be read: the message names the key."""


@dataclass(frozen=True)
class Vary:
    """One varied key: its values (list, range) or its distribution."""

    key: str
    spec: str                      # as given
    kind: str                      # "list", "range", "log", "normal", "uniform"
    values: tuple[Any, ...] = ()   # list and range kinds
    a: float = 0.0                 # range ends, or the distribution's parameters
    b: float = 0.0

    @property
    def numeric(self) -> bool:
        return self.kind != "list" or all(
            isinstance(v, int | float) and not isinstance(v, bool) for v in self.values)


def split_key_value(text: str, option: str = "--vary") -> tuple[str, str]:
    """KEY=SPEC at the first ``=`` outside quotes, as ``--set`` splits KEY=VALUE."""
    split = split_assignment(text)
    if split is not None:
        key, spec = split[0].strip(), split[1].strip()
        if key:
            if not spec:
                raise SpecError(f"{option} {key}: no values after '='")
            return key, spec
    raise SpecError(f"{option} {text!r}: expected KEY=SPEC")


def _split_list(spec: str) -> list[str]:
    """Split at commas outside quotes, brackets and braces."""
    items, cur, depth, quote = [], "", 0, ""
    i = 0
    while i < len(spec):
        ch = spec[i]
        if quote:
            if ch == "\\" and quote == '"' and i + 1 < len(spec):
                cur += ch
                i += 1
                ch = spec[i]
            elif ch == quote:
                quote = ""
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            items.append(cur)
            cur = ""
            i += 1
            continue
        cur += ch
        i += 1
    items.append(cur)
    return [s.strip() for s in items]


def _value(key: str, text: str) -> Any:
    if not text:
        raise SpecError(f"--vary {key}: an empty value in the list")
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        if all(c not in text for c in "[]{}\"'=\n:()"):
            return text  # a bare word: a string, as --set takes it
        raise SpecError(f"--vary {key}: {text!r} is not a TOML value (quote strings: "
                        f"'\"{text}\"')") from None


def parse_vary(text: str) -> Vary:
    """``KEY=SPEC`` -> Vary; SpecError naming the key when the SPEC cannot be read."""
    key, spec = split_key_value(text)
    m = _RANGE.match(spec)
    if m:
        a, b, n = float(m[1]), float(m[2]), int(m[3])
        log = m[4] is not None
        if n < 1:
            raise SpecError(f"--vary {key}={spec}: a range needs n >= 1 values")
        if n == 1 and a != b:
            raise SpecError(f"--vary {key}={spec}: one value from {a} to {b}: give n >= 2")
        if log and (a <= 0 or b <= 0):
            raise SpecError(f"--vary {key}={spec}: a log range needs positive ends")
        if not all(map(math.isfinite, (a, b))):
            raise SpecError(f"--vary {key}={spec}: the ends must be finite")
        if n == 1:
            values: tuple[Any, ...] = (a,)
        elif log:
            la, lb = math.log(a), math.log(b)
            values = tuple(math.exp(la + (lb - la) * i / (n - 1)) for i in range(n))
            values = (a, *values[1:-1], b)  # the ends exactly as given
        else:
            values = tuple(a + (b - a) * i / (n - 1) for i in range(n))
            values = (*values[:-1], b)
        return Vary(key, spec, "log" if log else "range", values, a, b)
    m = _DIST.match(spec)
    if m:
        kind, p, q = m[1], float(m[2]), float(m[3])
        if kind == "normal" and not q > 0:
            raise SpecError(f"--vary {key}={spec}: normal(mu, sigma) needs sigma > 0")
        if kind == "uniform" and not q > p:
            raise SpecError(f"--vary {key}={spec}: uniform(a, b) needs a < b")
        return Vary(key, spec, kind, (), p, q)
    if re.match(r"^\s*\w+\s*\(", spec):
        raise SpecError(f"--vary {key}={spec}: unknown distribution; use normal(mu,sigma) "
                        "or uniform(a,b)")
    if re.fullmatch(r"[^\"'\[\]{}]*:[^\"'\[\]{}]*", spec):
        raise SpecError(f"--vary {key}={spec}: a range is a:b:n or a:b:n:log (numbers, n an "
                        "integer)")
    values = tuple(_value(key, item) for item in _split_list(spec))
    return Vary(key, spec, "list", values)


def case_table(varies: list[Vary], design: str, samples: int | None, seed: int
               ) -> list[tuple[Any, ...]]:
    """Every case's values, one per varied key in their order (docs/sweeps.md "Designs")."""
    keys = [v.key for v in varies]
    twice = sorted({k for k in keys if keys.count(k) > 1})
    if twice:
        raise SpecError(f"--vary {twice[0]}: given twice")
    if design == "grid":
        for v in varies:
            if v.kind in ("normal", "uniform"):
                raise SpecError(f"--vary {v.key}={v.spec}: a distribution needs --design lhs "
                                "and --samples N")
        if samples is not None:
            raise SpecError("--samples: only with --design lhs (a grid has every combination)")
        count = math.prod(len(v.values) for v in varies)
        if count > MAX_CASES:
            raise SpecError(f"--vary: the grid has {count} cases (at most {MAX_CASES})")
        return list(itertools.product(*(v.values for v in varies)))
    if design != "lhs":
        raise SpecError(f"--design {design}: grid or lhs")
    if samples is None or not 1 <= samples <= MAX_CASES:
        raise SpecError(f"--design lhs needs --samples N (1 to {MAX_CASES})")
    from scipy.stats import norm, qmc

    u = qmc.LatinHypercube(d=len(varies), seed=seed).random(samples)
    columns = []
    for j, v in enumerate(varies):
        col = u[:, j]
        if v.kind == "list":
            out = [v.values[min(int(x * len(v.values)), len(v.values) - 1)] for x in col]
        elif v.kind == "range":
            out = [v.a + (v.b - v.a) * float(x) for x in col]
        elif v.kind == "log":
            la, lb = math.log(v.a), math.log(v.b)
            out = [math.exp(la + (lb - la) * float(x)) for x in col]
        elif v.kind == "uniform":
            out = [v.a + (v.b - v.a) * float(x) for x in col]
        else:
            out = [float(x) for x in norm.ppf(col, loc=v.a, scale=v.b)]
        columns.append(out)
    return list(zip(*columns, strict=True))


def case_overrides(keys: list[str], values: tuple[Any, ...]) -> tuple[list[str], list[str]]:
    """(station --set texts, model-file override texts) of one case."""
    station, model = [], []
    for key, value in zip(keys, values, strict=True):
        if key.startswith(MODEL_PREFIX):
            model.append(f"{key[len(MODEL_PREFIX):]}={toml_value(value)}")
        else:
            station.append(f"{key}={toml_value(value)}")
    return station, model
