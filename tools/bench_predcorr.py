#!/usr/bin/env python3
"""Predictor-corrector benchmark (docs/methods/predictor-corrector.md); prints JSON.

At 1024 Hz on stations/uniaxial.toml (an actuator with lag: the tracking error is the
plant's) and on stations/ideal.toml, under ``--clock realtime``, with the one-storey
openseespy model tests/predcorr/sdof_explicit.py (NewmarkExplicit, dt = 0.01 s) as a
fast client (no sleep) and a slow one (``--sleep``, 30 ms a step by default), on
``--substeps`` (default 20: 19.5 ms a step): per run the deadline-miss fraction (misses per
step), the held time, the tracking error (rms and peak, mm), the largest command change per
tick and the real-time loop's late-tick fraction.  About 20 s with the defaults.  The machine
is shared: the fast client's misses measure the machine as much as the station.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CLIENT = ROOT / "tests" / "predcorr" / "sdof_explicit.py"
PY = sys.executable


def one(station: str, substeps: int, steps: int, sleep: float, tmp: Path) -> dict:
    summary = tmp / "summary.json"
    cmd = [PY, "-m", "vcontroller", "run", str(ROOT / "stations" / station), "--clock",
           "realtime", "--port", "0", "--until-done", "-q", "--summary-json", str(summary),
           "--set", 'ports[0].command="predictor-corrector"',
           "--set", f"ports[0].substeps={substeps}"]
    st = subprocess.Popen(cmd, cwd=ROOT, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                          stderr=subprocess.PIPE, text=True)
    try:
        line = st.stdout.readline()  # type: ignore[union-attr]
        if not line.startswith("listening genericclient"):
            raise SystemExit(f"station did not start: {line!r} {st.stderr.read()[-2000:]}")
        port = line.split()[2]
        subprocess.run([PY, str(CLIENT), "--port", port, "--steps", str(steps), "--sleep",
                        str(sleep), "--out", str(tmp / "model.json")], cwd=ROOT, check=True,
                       capture_output=True, timeout=120)
        st.communicate(timeout=60)
    finally:
        if st.poll() is None:
            st.kill()
            st.wait()
    s = json.loads(summary.read_text())
    pc = s["predictor_corrector"][0]
    return {
        "station": station, "client_sleep_s": sleep, "substeps": pc["substeps"],
        "steps": pc["steps"],
        "deadline_miss_fraction": round(pc["deadline_misses"] / max(1, pc["steps"]), 4),
        "held_s": round(pc["held_ticks"] / s["lateness"]["system_rate"], 4),
        "extrapolated_substeps": pc["extrapolated_substeps"],
        "interpolated_substeps": pc["interpolated_substeps"],
        "tracking_error_rms_mm": round(pc["tracking_error_rms"], 5),
        "tracking_error_peak_mm": round(pc["tracking_error_peak"], 5),
        "max_command_change_mm_per_tick": round(pc["max_command_change"], 5),
        "late_tick_fraction": s["lateness"]["late_fraction"],
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=150)
    p.add_argument("--substeps", type=int, default=20)
    p.add_argument("--slow-sleep", type=float, default=0.03)
    args = p.parse_args(argv)
    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        for station in ("uniaxial.toml", "ideal.toml"):
            for sleep in (0.0, args.slow_sleep):
                runs.append(one(station, args.substeps, args.steps, sleep, Path(tmp)))
    print(json.dumps({"system_rate_hz": 1024, "runs": runs}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
