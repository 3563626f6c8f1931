"""`vcontroller identify DATA... --input SIGNAL --output SIGNAL`: fit a filter plus a delay.

Only the argument definitions live here, so building the command line stays free of numpy;
the work is vcontroller.ident (docs/identification.md).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

__all__ = ["add_arguments", "run"]


def _order(text: str) -> tuple[int, int]:
    try:
        nb, na = (int(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected NB,NA, e.g. 2,2") from None
    return nb, na


def _delay(text: str) -> float | None:
    if text.strip().lower() == "auto":
        return None
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected auto or seconds") from None
    if not (math.isfinite(value) and value >= 0):
        raise argparse.ArgumentTypeError(f"{text!r}: the delay must be >= 0 s")
    return value


def _rate(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a rate in Hz") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"{text!r}: the rate must be > 0 Hz")
    return value


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``vcontroller identify``."""
    parser.add_argument("data", nargs="+", metavar="DATA",
                        help="recordings (.h5 from `vcontroller run --record`) or CSV/TSV "
                        "exports with a time column; several runs are fitted jointly and the "
                        "last is held out for the time-domain check")
    parser.add_argument("--input", required=True, metavar="SIGNAL",
                        help='the loop input, e.g. "Ch 1 Command" or "Ch 1 Output"')
    parser.add_argument("--output", required=True, metavar="SIGNAL",
                        help='the response, e.g. "Ch 1 Displacement"')
    parser.add_argument("--order", type=_order, metavar="NB,NA",
                        help="numerator and denominator orders in z^-1 (default: chosen by BIC)")
    parser.add_argument("--delay", type=_delay, default=None, metavar="auto|SECONDS",
                        help="the pure delay: fitted (auto, the default) or fixed")
    parser.add_argument("--rate", type=_rate, metavar="HZ",
                        help="sample rate; needed only without a time column (checked "
                        "against it otherwise)")
    parser.add_argument("--json", type=Path, metavar="FILE", help="write the result as JSON")
    parser.add_argument("--station-snippet", type=Path, metavar="FILE",
                        help="write the [[calculated]] block for calcs/plant/delay_filter.calc")
    parser.add_argument("--into", type=Path, metavar="STATION.toml",
                        help="write STATION.identified.toml beside it: the station with its "
                        "delay filter's params replaced by the identified ones")
    parser.add_argument("--plot", type=Path, metavar="FILE.png",
                        help="measured vs fitted FRF, coherence and step response")


def _report(ident, out) -> None:
    from vcontroller.ident.estimate import COHERENCE_MIN
    q = ident.quality
    lo, hi = ident.band_edges()
    bw = ident.bandwidth()
    w = out.write
    w(f"identified {ident.input_name!r} -> {ident.output_name!r} at {ident.rate:g} Hz "
      f"({ident.frf.method}, {ident.frf.averages} average(s))\n")
    w(f"  delay        {ident.delay * 1e3:.4g} ms  ({ident.delay * ident.rate:.3f} ticks; "
      f"cross-correlation peak {q['xcorr_delay_s'] * 1e3:.4g} ms incl. the lag)\n"
      if q.get("xcorr_delay_s") is not None else
      f"  delay        {ident.delay * 1e3:.4g} ms\n")
    if q.get("phase_slope_delay_s") is not None:
        w(f"  group delay  {q['phase_slope_delay_s'] * 1e3:.4g} ms below the bandwidth "
          "(phase slope, lag included)\n")
    chosen = "given" if ident.order_given else "by BIC"
    w(f"  order        NB,NA = {ident.fit.nb},{ident.fit.na} ({chosen})\n")
    w(f"  num          {', '.join(f'{v:.10g}' for v in ident.num)}\n")
    w(f"  den          {', '.join(f'{v:.10g}' for v in ident.den)}\n")
    unit = f" {ident.output_unit}/{ident.input_unit}" if ident.output_unit else ""
    w(f"  DC gain      {ident.dc_gain:.6g}{unit}\n")
    w(f"  bandwidth    {bw:.4g} Hz (-3 dB)\n" if bw is not None else
      "  bandwidth    none below Nyquist (-3 dB never reached)\n")
    step = ident.step_info()
    if step is not None:
        w(f"  step         overshoot {step['overshoot_pct']:.3g} %, rise "
          f"{step['rise_time_s'] * 1e3:.4g} ms (10-90 %), settling "
          f"{step['settling_time_s'] * 1e3:.4g} ms (2 %; python-control)\n")
    w(f"  usable band  {lo:.3g}-{hi:.3g} Hz ({int(ident.band.sum())} bin(s) with coherence "
      f">= {COHERENCE_MIN})\n")
    val = q["nrmse_heldout"]
    w(f"  held-out     NRMSE {val * 100:.3g} % over {q['nrmse_heldout_samples']} samples\n"
      if not math.isnan(val) else "  held-out     none long enough\n")
    w(f"  FRF error    {q['frf_rel_error_rms'] * 100:.3g} % rms, "
      f"{q['frf_rel_error_max'] * 100:.3g} % max over the usable band\n")


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from vcontroller.ident import IdentError, identify

    err = sys.stderr
    try:
        ident = identify(args.data, args.input, args.output, order=args.order,
                         delay=args.delay, rate=args.rate)
    except IdentError as exc:
        err.write(f"vcontroller identify: error: {exc}\n")
        return 1
    except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
        err.write(f"vcontroller identify: error: cannot identify from these data ({exc})\n")
        return 1
    for text in ident.warnings:
        err.write(f"vcontroller identify: warning: {text}\n")
    _report(ident, sys.stdout)
    doc = ident.to_json()
    try:
        if args.station_snippet:
            from vcontroller.ident.snippet import snippet_error, station_filter, station_snippet

            args.station_snippet.write_text(station_snippet(ident), encoding="utf-8")
            b, a, n, d = station_filter(ident)
            doc["station_snippet"] = {"file": str(args.station_snippet), "b": b, "a": a, "n": n,
                                      "allpass_ticks": d,
                                      "snippet_frf_error_max": snippet_error(ident)}
            sys.stdout.write(f"wrote {args.station_snippet}: paste it over the station's "
                             "delay filter block, then `vcontroller check STATION.toml`\n")
        if args.into:
            from vcontroller.ident.snippet import into_station

            dest = into_station(ident, args.into)
            doc["into"] = str(dest)
            sys.stdout.write(f"wrote {dest}: `vcontroller check {dest}`, then run it\n")
        if args.plot:
            from vcontroller.ident.plot import write_png

            write_png(ident, args.plot)
            sys.stdout.write(f"wrote {args.plot}\n")
        if args.json:
            args.json.write_text(json.dumps(_finite(doc), indent=2, allow_nan=False) + "\n",
                                 encoding="utf-8")
            sys.stdout.write(f"wrote {args.json}\n")
    except IdentError as exc:
        err.write(f"vcontroller identify: error: {exc}\n")
        return 1
    except OSError as exc:
        err.write(f"vcontroller identify: error: cannot write {exc.filename}: "
                  f"{exc.strerror or exc}\n")
        return 1
    return 0


def _finite(value):
    """NaN and inf become null: JSON has no such numbers."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value
