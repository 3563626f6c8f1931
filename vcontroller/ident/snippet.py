"""The identified filter as a station's `[[calculated]]` block for calcs/plant/delay_filter.calc.

The script computes ``y = delay(filter(x, b, a), n)``: an IIR filter and a whole number of
ticks.  A fitted delay of D ticks is written as n = max(0, ⌊D − ½⌋) ticks plus a first-order
Thiran all-pass (η + z⁻¹)/(1 + η z⁻¹), η = (1 − d)/(1 + d), for the rest d = D − n ∈ [½, 3⁄2)
(Thiran 1971: maximally flat group delay d, magnitude exactly 1), folded into b and a.  So the
block holds the fitted order plus one, and its FRF departs from the fit only by the all-pass's
phase error, reported as ``snippet_frf_error_max`` (docs/identification.md).
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np

from vcontroller.ident.estimate import model_frf
from vcontroller.ident.study import Identification

__all__ = [
    "BIND_INPUT",
    "BIND_OUTPUT",
    "NAME",
    "SCRIPT",
    "into_station",
    "snippet_error",
    "station_filter",
    "station_snippet",
]

SCRIPT = "../calcs/plant/delay_filter.calc"  # as seen from a file in stations/
NAME = "Loading train delay"
BIND_INPUT = "Piston Displacement"  # what stations/uniaxial.toml wires into the script
BIND_OUTPUT = "Actuator Displacement"


def station_filter(ident: Identification) -> tuple[list[float], list[float], int, float]:
    """(b, a, n, d): the script's parameters and the fractional ticks the all-pass holds."""
    ticks = ident.delay * ident.rate
    n = max(0, math.floor(ticks - 0.5))
    d = ticks - n
    num, den = np.asarray(ident.num, float), np.asarray(ident.den, float)
    if d > 1e-9:
        eta = (1.0 - d) / (1.0 + d)
        num, den = np.convolve(num, [eta, 1.0]), np.convolve(den, [1.0, eta])
    return [float(v) for v in num], [float(v) for v in den], n, float(d)


def snippet_error(ident: Identification) -> float:
    """Largest relative difference of the block's FRF from the fit over the usable band."""
    b, a, n, _ = station_filter(ident)
    f = ident.frf.f[ident.band]
    Hs = model_frf(b, a, n / ident.rate, f, ident.rate)
    Hf = ident.response(f)
    return float(np.max(np.abs(Hs - Hf) / np.abs(Hf)))


def _num(v: float) -> str:
    return repr(float(v))


def station_snippet(ident: Identification, *, name: str = NAME, script: str = SCRIPT,
                    bind_input: str = BIND_INPUT, bind_output: str = BIND_OUTPUT) -> str:
    """The TOML block, ready to paste over the station's delay filter."""
    b, a, n, d = station_filter(ident)
    lo, hi = ident.band_edges()
    sources = ", ".join(ident.sources)
    q = ident.quality
    lines = [
        f"# identified by `vcontroller identify` from {sources}",
        f"# {ident.input_name!r} -> {ident.output_name!r} at {ident.rate:g} Hz (the station's "
        "system rate must be the same): delay",
        f"# {ident.delay * 1e3:.4g} ms = {n} tick(s) + a {d:.3f}-tick Thiran all-pass folded "
        f"into b, a; order {ident.fit.nb},{ident.fit.na}; DC gain {ident.dc_gain:.5g};",
        f"# usable band {lo:.3g}-{hi:.3g} Hz; held-out NRMSE "
        f"{q.get('nrmse_heldout', math.nan) * 100:.2f} %; this block's FRF is within "
        f"{snippet_error(ident) * 100:.2f} % of the fit there",
        "[[calculated]]",
        f"name = {_toml_str(name)}",
        f"script = {_toml_str(script)}",
        "params = { b = [" + ", ".join(_num(v) for v in b) + "], a = ["
        + ", ".join(_num(v) for v in a) + f"], n = {n} }}",
        f"bind = {{ \"Command\" = {_toml_str(bind_input)}, \"Displacement\" = "
        f"{_toml_str(bind_output)} }}",
        "",
    ]
    return "\n".join(lines)


def _toml_str(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def into_station(ident: Identification, station: str | Path) -> Path:
    """Write ``<station>.identified.toml`` beside ``station`` (so its relative script paths
    still resolve) with the delay filter's params replaced by the identified ones; the
    block's name and output binding stay.  When the fit's input is not the filter's own input
    (the usual case: the channel's command, a closed-loop fit), the filter stands in for the
    whole path from that input: its input is rebound to it, the blocks that computed its old
    input are dropped and what only they produced reads 0 (docs/identification.md, "The
    filter in a station").  Refused when the station's rate is not the data's."""
    import tomllib

    from vcontroller.ident.data import IdentError

    station = Path(station)
    try:
        text = station.read_text(encoding="utf-8")
        cfg = tomllib.loads(text)
    except (OSError, UnicodeDecodeError) as exc:
        raise IdentError(f"--into {station}: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise IdentError(f"--into {station}: not valid TOML ({exc})") from None
    rate = cfg.get("station", {}).get("system_rate", 1024)
    if not isinstance(rate, int | float) or abs(rate - ident.rate) > 1e-9 * ident.rate:
        raise IdentError(f"--into {station}: the station runs at {rate} Hz, the data at "
                         f"{ident.rate:g} Hz; b, a and n hold for one rate only")
    calcs = cfg.get("calculated", [])
    which = [i for i, c in enumerate(calcs)
             if str(c.get("script", "")).replace("\\", "/").endswith("delay_filter.calc")]
    if not which:
        raise IdentError(f"--into {station}: no [[calculated]] block runs delay_filter.calc; "
                         "paste the --station-snippet block instead")
    k = which[0]
    old_input = calcs[k].get("bind", {}).get("Command")
    new_input = _station_signal(cfg, ident.input_name)
    if new_input is None:
        raise IdentError(f"--into {station}: the fit's input {ident.input_name!r} is no signal "
                         "of this station; give --input as the station names it, or paste the "
                         "--station-snippet block and bind it by hand")
    drop: set[int] = set()
    dangling: set[str] = set()
    if isinstance(old_input, str) and old_input != new_input:
        drop, dangling = _upstream(station, calcs, k, old_input, new_input)
    lines = text.splitlines(keepends=True)
    heads = [i for i, ln in enumerate(lines) if ln.strip().startswith("[")]
    blocks = [i for i in heads if lines[i].strip().replace(" ", "") == "[[calculated]]"]
    spans = [(s0, next((i for i in heads if i > s0), len(lines))) for s0 in blocks]
    b, a, n, _ = station_filter(ident)
    params = ("params = { b = [" + ", ".join(_num(v) for v in b) + "], a = ["
              + ", ".join(_num(v) for v in a) + f"], n = {n} }}\n")
    note = (f"# params identified by `vcontroller identify` from {', '.join(ident.sources)}: "
            f"{ident.input_name!r} -> {ident.output_name!r}, delay {ident.delay * 1e3:.4g} ms, "
            f"order {ident.fit.nb},{ident.fit.na}\n")
    if drop:
        names = ", ".join(repr(calcs[i].get("name", f"calculated[{i}]")) for i in sorted(drop))
        note += (f"# it stands for the whole path from {new_input!r}: {names} dropped"
                 + (f"; {', '.join(repr(s) for s in sorted(dangling))} read 0" if dangling
                    else "") + "\n")
    out = lines[:spans[0][0]] if spans else lines
    for i, (s0, s1) in enumerate(spans):
        if i in drop:
            out += lines[s1:spans[i + 1][0] if i + 1 < len(spans) else len(lines)]
            continue
        body = lines[s0 + 1:s1]
        if i == k:
            at = [j for j, ln in enumerate(body) if ln.lstrip().startswith("params")]
            if at:
                body[at[0]] = params
                body.insert(at[0], note)
            else:
                body[0:0] = [note, params]
            if drop:
                body = [re.sub(r'("Command"\s*=\s*)"(?:[^"\\]|\\.)*"',
                               lambda m: m.group(1) + _toml_str(new_input), ln)
                        if ln.lstrip().startswith("bind") else ln for ln in body]
        elif dangling:
            body = [_unbind(ln, dangling) if ln.lstrip().startswith("bind") else ln
                    for ln in body]
        after = spans[i + 1][0] if i + 1 < len(spans) else len(lines)
        out = [*out, lines[s0], *body, *lines[s1:after]]
    dest = station.with_name(f"{station.stem}.identified.toml")
    try:
        dest.write_text("".join(out), encoding="utf-8")
    except OSError as exc:
        raise IdentError(f"cannot write {dest}: {exc.strerror or exc}") from None
    return dest


def _station_signal(cfg: dict, name: str) -> str | None:
    """The station's spelling of the fit's input (a text export may write it in any case or
    with its unit, e.g. "ch 1 command (mm)")."""
    base = re.sub(r"\s*[\(\[][^\)\]]*[\)\]]\s*$", "", name).strip()
    known = [f"{c.get('name')} {s}" for c in cfg.get("channels", [])
             for s in ("Command", "Output", "Error")]
    known += [str(s.get("name")) for s in cfg.get("signals", [])]
    for c in cfg.get("calculated", []):
        known += [v for v in c.get("bind", {}).values() if isinstance(v, str)]
    return next((k for k in known if k.lower() == base.lower()), None)


def _outputs(station: Path, script: str) -> set[str]:
    """The script's @output names (the calculation language's pragmas)."""
    try:
        src = (station.parent / script).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        return set()
    return set(re.findall(r'^\s*//\s*@output\s+"([^"]+)"', src, flags=re.M))


def _upstream(station: Path, calcs: list[dict], k: int, old: str,
              new: str) -> tuple[set[int], set[str]]:
    """The blocks that compute ``old`` (and what they need, back to ``new`` or the channels),
    and the signals only they produced that the kept blocks read."""
    produced: dict[str, int] = {}
    for i, c in enumerate(calcs):
        bind = c.get("bind", {})
        for key in _outputs(station, str(c.get("script", ""))):
            sig = bind.get(key, key)
            if isinstance(sig, str):
                produced.setdefault(sig, i)
    drop: set[int] = set()
    todo = [old]
    while todo:
        sig = todo.pop()
        i = produced.get(sig)
        if sig == new or i is None or i == k or i in drop or produced.get(new) == i:
            continue
        drop.add(i)
        outs = {calcs[i].get("bind", {}).get(o, o)
                for o in _outputs(station, str(calcs[i].get("script", "")))}
        todo += [v for v in calcs[i].get("bind", {}).values()
                 if isinstance(v, str) and v not in outs]
    gone = {s for s, i in produced.items() if i in drop}
    read = {v for i, c in enumerate(calcs) if i not in drop and i != k
            for v in c.get("bind", {}).values() if isinstance(v, str)}
    keep_out = {s for s, i in produced.items() if i not in drop}
    return drop, (gone & read) - keep_out - {new}


def _unbind(line: str, signals: set[str]) -> str:
    """A bind line with the given signals read as the constant 0."""
    for sig in signals:
        line = line.replace(f"= {_toml_str(sig)}", "= 0.0")
    return line
