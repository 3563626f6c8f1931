#!/usr/bin/env python3
"""The RTHS benchmark's delay margins, predicted and then found by rehearsals.

For each of the four cases (case1.toml ... case4.toml) with the benchmark's sample
controller (the lead before the PI, ``--set compensator.type=benchmark``) and with the PI
alone, ``vcontroller margin`` predicts the delay margin (docs/margin.md), and ``vcontroller
sweep --boundary actuator.delay=LO:HI`` bisects rehearsals for the added pure delay
(stations/rths-benchmark-2020.toml's ``actuator.delay``) at which the test turns unstable
(docs/sweeps.md).  The two are the same quantity: the margin is how much more pure delay
between command and achieved displacement the test takes than the station already has.

The rehearsals are free vibrations of the case's structure (``excitation.scale = 0``, every
floor released at 0.03 m/s, 6 s): the envelope of the commands then grows or decays at the
rate of the critical mode alone, which is what the sweep's growth test reads (docs/sweeps.md,
"Boundaries"); an earthquake's own envelope would hide a slow growth.  The margin is a
property of the loop, not of the excitation.  The bracket is 0.88 to 1.18 times the prediction
(widened once when both ends agree); a negative prediction (unstable as it is) is checked on
[0, 2 ms]: the sweep then says the test is unstable at no added delay.

    python examples/rths-benchmark/margins.py

prints a markdown table (the README's "The benchmark's delay margins") after a line per
search; a few minutes on two cores.  ``--out DIR`` keeps each sweep's folder, ``--jobs N``
runs N sweeps at once.
"""

from __future__ import annotations

import argparse
import csv
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent.parent
STATION = ROOT / "stations" / "rths-benchmark-2020.toml"
CASES = [HERE / f"case{i}.toml" for i in range(1, 5)]
CONTROLLERS = {"lead + PI": ["compensator.type=benchmark"], "PI alone": []}
KEY = "actuator.delay"
# the rehearsals: a free vibration of the case's structure, every floor released at 0.03 m/s
FREE = ["model.excitation.scale=0", "model.excitation.initial_velocity=[0.03, 0.03, 0.03]",
        "model.excitation.duration=6"]
TOL = 0.01  # the bisection's relative tolerance (sweep --tol): the final bracket's width
BRACKET = (0.88, 1.18)  # times the predicted margin (the prediction itself no bisection point)
NEGATIVE_HI = 0.002  # s: the bracket [0, this] of a test predicted unstable as it is
CASE_TIMEOUT = 300  # s, one rehearsal (sweep --timeout)


@dataclass
class Row:
    """One case and controller: the prediction and what the sweep found."""

    case: int
    controller: str
    predicted_s: float
    value_s: float | None = None  # the boundary: None when the bracket's ends agreed
    lo_s: float = 0.0
    hi_s: float = 0.0
    line: str = ""  # the sweep's own one-line answer

    def cells(self) -> list[str]:
        pred = _ms(self.predicted_s)
        if self.value_s is None:  # no boundary in the bracket: the test is on one side
            side = "unstable" if self.unstable_over else "stable"
            found = f"none: {side} over [{_ms(self.lo_s)}, {_ms(self.hi_s)}]"
            # a negative margin predicts a test unstable as it is, at no added delay
            agrees = (self.predicted_s <= 0) == self.unstable_over and self.lo_s == 0.0
            return [f"case {self.case}", self.controller, pred, found, "",
                    "agrees: unstable as it is" if agrees else "disagrees"]
        diff = 100.0 * (self.value_s - self.predicted_s) / self.predicted_s
        return [f"case {self.case}", self.controller, pred, _ms(self.value_s),
                f"{_ms(self.lo_s)} to {_ms(self.hi_s)}", f"{diff:+.1f} %".replace("-", "\u2212")]

    @property
    def unstable_over(self) -> bool:
        """The sweep's line says the whole bracket is unstable."""
        return "unstable over" in self.line


def _ms(seconds: float) -> str:
    return f"{seconds * 1e3:.2f}".replace("-", "\u2212")


def predict(case: Path, sets: list[str]) -> float:
    """The predicted delay margin (s) of the case on the station as it is."""
    from vcontroller import Station
    from vcontroller.hybrid.margin import predict_margin
    from vcontroller.hybrid.model import load_model

    station = Station.from_file(STATION, list(sets), log=lambda line: None)
    margin = predict_margin(station, load_model(case)).critical.delay_margin_s
    if margin is None:
        raise SystemExit(f"{case.name}: no crossing, no margin to confirm")
    return margin


def sweep(case: Path, sets: list[str], lo: float, hi: float, out: Path) -> tuple[str, dict]:
    """One ``vcontroller sweep --boundary`` run: its line and its boundary.csv row."""
    cmd = [sys.executable, "-m", "vcontroller", "sweep", str(STATION), "--model", str(case),
           *(a for s in [*sets, *FREE] for a in ("--set", s)),
           "--boundary", f"{KEY}={lo:.6g}:{hi:.6g}", "--tol", f"{TOL:g}", "--jobs", "2",
           "--timeout", str(CASE_TIMEOUT), "--out", str(out)]
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True,
                          timeout=40 * CASE_TIMEOUT)
    if done.returncode:
        raise SystemExit(f"$ {' '.join(cmd)}\n{done.stdout}{done.stderr}")
    line = done.stdout.strip().splitlines()[-1]
    with open(out / "boundary.csv", newline="") as fh:
        (row,) = list(csv.DictReader(fh))
    return line, row


def search(row: Row, out: Path) -> Row:
    """The bracket around the prediction, widened once when both of its ends agree."""
    case = CASES[row.case - 1]
    sets = CONTROLLERS[row.controller]
    p = row.predicted_s
    if p <= 0:
        brackets = [(0.0, NEGATIVE_HI)]
    else:
        brackets = [(BRACKET[0] * p, BRACKET[1] * p)]
    for attempt in range(2):
        lo, hi = brackets[-1]
        tag = "lead" if row.controller == "lead + PI" else "pi"
        folder = out / f"case{row.case}-{tag}-{attempt}"
        line, got = sweep(case, sets, lo, hi, folder)
        row.line, row.lo_s, row.hi_s = line, float(got["lo"]), float(got["hi"])
        row.value_s = float(got["value"]) if got["value"] else None
        if row.value_s is not None or p <= 0 or attempt:
            break
        # both ends on one side: look beyond the end that agreed with the other
        brackets.append((0.0, lo) if "unstable over" in line else (hi, 3.0 * hi))
    return row


def table(rows: list[Row]) -> str:
    head = ["structure", "controller", "predicted margin, ms", "boundary by sweep, ms",
            "final bracket, ms", "difference"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(r.cells()) + " |" for r in rows]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, help="keep every sweep's folder here")
    ap.add_argument("--jobs", type=int, default=2, help="sweeps run at once (default 2)")
    args = ap.parse_args(argv)

    wall0 = time.perf_counter()
    rows = [Row(i + 1, name, predict(case, sets))
            for i, case in enumerate(CASES) for name, sets in CONTROLLERS.items()]
    print(f"predicted: {len(rows)} margins in {time.perf_counter() - wall0:.0f} s", flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        out = args.out or Path(tmp)
        out.mkdir(parents=True, exist_ok=True)
        with ThreadPoolExecutor(max(1, args.jobs)) as pool:
            for row in pool.map(lambda r: search(r, out), rows):
                print(f"case {row.case}, {row.controller}: predicted {_ms(row.predicted_s)} ms;"
                      f" {row.line}", flush=True)
    print(f"\n{table(rows)}\n")
    print(f"{len(rows)} predictions and boundary searches in "
          f"{time.perf_counter() - wall0:.0f} s wall")
    return 0


if __name__ == "__main__":
    sys.exit(main())
