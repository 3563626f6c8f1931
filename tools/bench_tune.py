#!/usr/bin/env python3
"""Wall time of tuning each closed-loop control channel of the shipped stations; prints JSON.

Timed, in one process after python-control and scipy are imported (their import is reported
apart: it is paid once per command): the whole tune of a channel (station builds, square
wave, sweep, plant fit, design, verification on the station, iterations).

Target: <= 5 s wall per channel.  The machine is shared: trust the minimum over the repeats.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

CASES = [("stations/uniaxial.toml", "Ch 1", "Displacement"),
         ("stations/uniaxial.toml", "Ch 1", "Force"),
         ("stations/rths-benchmark-2020.toml", "Actuator", "Displacement")]
TARGET_S = 5.0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=1)
    args = ap.parse_args()
    t0 = time.perf_counter()
    import control  # noqa: F401
    import scipy.signal  # noqa: F401
    imports = time.perf_counter() - t0
    from vcontroller.tune.core import tune

    rows = []
    for path, channel, mode in CASES:
        times = []
        res = None
        for _ in range(max(1, args.repeats)):
            t = time.perf_counter()
            res = tune(ROOT / path, channel, mode=mode)
            times.append(time.perf_counter() - t)
        rows.append({"station": path, "channel": channel, "mode": mode,
                     "wall_s_min": round(min(times), 3), "wall_s": [round(x, 3) for x in times],
                     "iterations": res.iterations,
                     "overshoot_pct": round(res.measured_after.overshoot_pct, 2),
                     "meets_target": min(times) <= TARGET_S})
    print(json.dumps({"benchmark": "tune", "target_s": TARGET_S, "import_s": round(imports, 3),
                      "python": platform.python_version(), "machine": platform.machine(),
                      "channels": rows}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
