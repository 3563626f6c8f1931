#!/usr/bin/env python3
"""Wall time of `vcontroller identify` on 60 s at 4096 Hz; prints JSON.

The data: band-limited noise (4th-order Butterworth, 400 Hz) through K·wn²/(s² + 2ζwn s +
wn²)·e^{−sτ} (fn = 40 Hz, ζ = 0.7, τ = 3.9 ms, a fractional number of ticks), 1 % output
noise: the loading train of stations/uniaxial.toml at a 4096 Hz system rate.  Timed, in one
process after a warm-up: the whole identification (read, clean, Welch, order search by BIC,
held-out check) from a CSV export and from an HDF5 recording, and from the recording with
--order given.  The generation and the file writing are not timed.

Target: <= 2 s wall for the identification of 60 s at 4096 Hz.
The machine is shared: trust the minimum over the repeats.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from vcontroller.ident import identify  # noqa: E402

RATE, SECONDS, FN, ZETA, TAU = 4096, 60.0, 40.0, 0.7, 3.9e-3


def make_data(seed: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    from scipy.signal import butter, cont2discrete, lfilter, sosfilt

    rng = np.random.default_rng(seed)
    n = int(RATE * SECONDS)
    u = sosfilt(butter(4, 400.0, fs=RATE, output="sos"), rng.standard_normal(n + 4096))[4096:]
    m = 1 << int(np.ceil(np.log2(2 * n)))
    f = np.fft.rfftfreq(m, 1.0 / RATE)
    ud = np.fft.irfft(np.fft.rfft(u, m) * np.exp(-2j * np.pi * f * TAU), m)[:n]
    wn = 2 * np.pi * FN
    b, a, _ = cont2discrete(([wn**2], [1.0, 2 * ZETA * wn, wn**2]), 1.0 / RATE, "foh")
    y = lfilter(np.ravel(b), a, ud)
    y = y + 0.01 * np.std(y) * rng.standard_normal(n)
    return np.arange(n) / RATE, u, y


def write_files(tmp: Path, t, u, y) -> tuple[Path, Path]:
    from vcontroller.record.recorder import Recorder

    csv = tmp / "bench.csv"
    with open(csv, "w") as fh:
        fh.write("Time (s),Ch 1 Command (mm),Ch 1 Displacement (mm)\n")
        np.savetxt(fh, np.column_stack([t, u, y]), delimiter=",", fmt="%.10g")
    h5 = tmp / "bench.h5"
    rec = Recorder(h5, [("Ch 1 Command", "mm", "Length"), ("Ch 1 Displacement", "mm", "Length")],
                   RATE, on_full="wait", overwrite=True)
    rec.start()
    data = np.column_stack([t, u, y])
    for i in range(0, len(data), rec.block_rows):
        block = np.ascontiguousarray(data[i:i + rec.block_rows])
        rec.write(block, len(block))
    rec.close()
    return csv, h5


def timed(repeats: int, fn) -> tuple[list[float], object]:
    out = None
    walls = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        walls.append(time.perf_counter() - t0)
    return walls, out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    t, u, y = make_data()
    results = {}
    with tempfile.TemporaryDirectory() as d:
        csv, h5 = write_files(Path(d), t, u, y)
        names = ("Ch 1 Command", "Ch 1 Displacement")
        identify([h5], *names)  # warm-up: imports, caches
        cases = {
            "csv": lambda: identify([csv], *names),
            "hdf5": lambda: identify([h5], *names),
            "hdf5_order_given": lambda: identify([h5], *names, order=(2, 2)),
        }
        for key, fn in cases.items():
            walls, ident = timed(args.repeats, fn)
            f = np.linspace(0.5, ident.bandwidth() or 40.0, 50)
            s = 2j * np.pi * f
            wn = 2 * np.pi * FN
            true = wn**2 / (s**2 + 2 * ZETA * wn * s + wn**2) * np.exp(-s * TAU)
            H = ident.response(f)
            results[key] = {
                "wall_s_min": min(walls),
                "wall_s_median": statistics.median(walls),
                "order": [ident.fit.nb, ident.fit.na],
                "delay_error_ms": (ident.delay - TAU) * 1e3,
                "frf_mag_error_max_below_bw": float(np.max(np.abs(np.abs(H / true) - 1))),
                "frf_phase_error_deg_max_below_bw": float(np.max(np.abs(np.degrees(
                    np.angle(H / true))))),
                "nrmse_heldout": ident.quality["nrmse_heldout"],
            }
    report = {
        "benchmark": "identify",
        "samples": len(u),
        "rate_hz": RATE,
        "seconds": SECONDS,
        "target_wall_s": 2.0,
        "meets_target": all(r["wall_s_min"] <= 2.0 for r in results.values()),
        "results": results,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "machine": platform.machine(),
    }
    json.dump(report, sys.stdout, indent=2)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
