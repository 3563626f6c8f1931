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
    block's name and bindings stay.  Refused when the station's rate is not the data's."""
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
    lines = text.splitlines(keepends=True)
    heads = [i for i, ln in enumerate(lines) if ln.strip().startswith("[")]
    blocks = [i for i in heads if lines[i].strip().replace(" ", "") == "[[calculated]]"]
    start = blocks[which[0]]
    stop = next((i for i in heads if i > start), len(lines))
    b, a, n, _ = station_filter(ident)
    params = ("params = { b = [" + ", ".join(_num(v) for v in b) + "], a = ["
              + ", ".join(_num(v) for v in a) + f"], n = {n} }}\n")
    note = (f"# params identified by `vcontroller identify` from {', '.join(ident.sources)}: "
            f"delay {ident.delay * 1e3:.4g} ms, order {ident.fit.nb},{ident.fit.na}\n")
    body = lines[start + 1:stop]
    at = [i for i, ln in enumerate(body) if ln.lstrip().startswith("params")]
    if at:
        body[at[0]] = params
        body.insert(at[0], note)
    else:
        body[0:0] = [note, params]
    out = lines[:start + 1] + body + lines[stop:]
    dest = station.with_name(f"{station.stem}.identified.toml")
    try:
        dest.write_text("".join(out), encoding="utf-8")
    except OSError as exc:
        raise IdentError(f"cannot write {dest}: {exc.strerror or exc}") from None
    return dest
