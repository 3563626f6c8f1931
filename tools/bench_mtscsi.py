#!/usr/bin/env python3
"""CSI client benchmark: the C++ library (libMtsCsiCom) against vcontroller.csi; prints JSON.

The same loop through both against one ``vcontroller run stations/ideal.toml --clock fast
--protocol csi`` station: load tests/mtscsi/ideal_1dof.mtscs, startHardware, startTest, then
``--steps`` times a waited ramp of ``--ramp-time`` s (ECMtsCsi's control()) and
acquireFeedback of that ramp (its acquire()).  The C++ side is tests/mtscsi/driver.cpp's
``bench`` mode, built with tools/build_mtscsi.sh (docs/mtscsi.md) unless ``--prebuilt DIR``
names a folder holding ``driver`` already built against the library.  Each side gets
``--rounds`` runs, interleaved; steps per second are the best round's (the machine may be
shared: trust the best, compare within one run).  The ratio is C++ over Python.

    python tools/bench_mtscsi.py [--steps 1000] [--rounds 3] [--ramp-time 0.01] [--prebuilt DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
IDEAL = ROOT / "stations" / "ideal.toml"
CFG = ROOT / "tests" / "mtscsi" / "ideal_1dof.mtscs"
DRIVER = ROOT / "tests" / "mtscsi" / "driver.cpp"
TIMEOUT = 300.0


def build(out: Path) -> Path:
    """The library and the driver, as docs/mtscsi.md builds them."""
    subprocess.run(["sh", str(ROOT / "tools" / "build_mtscsi.sh"), str(out)], check=True,
                   timeout=TIMEOUT, stdout=subprocess.DEVNULL)
    driver = out / "driver"
    subprocess.run(["g++", "-std=c++17", "-O2", "-I", str(out / "include"), str(DRIVER),
                    "-L", str(out / "lib"), "-lMtsCsiCom", f"-Wl,-rpath,{out / 'lib'}",
                    "-o", str(driver)], check=True, timeout=TIMEOUT)
    return driver


def start_station() -> tuple[subprocess.Popen[str], int]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "vcontroller", "run", str(IDEAL), "--clock", "fast", "-q",
         "--protocol", "csi", "--port", "0"],
        cwd=ROOT, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL, text=True)
    assert proc.stdout is not None
    line = proc.stdout.readline().split()
    if len(line) != 3 or line[:2] != ["listening", "csi"]:
        proc.kill()
        raise SystemExit(f"the station did not start: {line!r}")
    return proc, int(line[2])


def cpp_round(driver: Path, port: int, steps: int, ramp_time: float) -> float:
    env = dict(os.environ, VCONTROLLER_CSI=f"127.0.0.1:{port}")
    out = subprocess.run([str(driver), "bench", str(CFG), "--steps", str(steps),
                          "--ramp-time", repr(ramp_time)], env=env, capture_output=True,
                         text=True, timeout=TIMEOUT, check=True)
    return float(json.loads(out.stdout)["seconds"])


def python_round(port: int, steps: int, ramp_time: float) -> float:
    from vcontroller.csi import CsiFactory

    ctl = CsiFactory.newController(port=port, timeout=30.0)
    try:
        ctl.loadConfiguration(str(CFG))
        ctl.startHardware()
        ctl.startTest()
        daq = [0.0, 0.0]
        ctl.acquireFeedback(-1, daq)
        t0 = time.perf_counter()
        for k in range(steps):
            ramp = CsiFactory.newRamp()
            ramp.setWaitUntilCompletion(True)
            ramp.setChannelCount(1)
            ramp.setRampTime(ramp_time)
            ramp[0] = 0.001 * (k % 100)
            rid = ctl.runRamp(ramp)
            ctl.acquireFeedback(rid, daq)
        secs = time.perf_counter() - t0
        ctl.reset()
        return secs
    finally:
        ctl.close()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--ramp-time", type=float, default=0.01)
    ap.add_argument("--prebuilt", type=Path, default=None,
                    help="a folder with the driver already built against libMtsCsiCom")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench_mtscsi_") as tmp:
        driver = args.prebuilt / "driver" if args.prebuilt else build(Path(tmp))
        station, port = start_station()
        try:
            cpp, py = [], []
            for _ in range(args.rounds):
                cpp.append(cpp_round(driver, port, args.steps, args.ramp_time))
                py.append(python_round(port, args.steps, args.ramp_time))
        finally:
            station.terminate()
            station.wait(timeout=30)
    cpp_rate = args.steps / min(cpp)
    py_rate = args.steps / min(py)
    print(json.dumps({
        "benchmark": "mtscsi",
        "station": "stations/ideal.toml --clock fast --protocol csi",
        "steps": args.steps,
        "rounds": args.rounds,
        "ramp_time_s": args.ramp_time,
        "cpp_steps_per_s": round(cpp_rate, 1),
        "python_steps_per_s": round(py_rate, 1),
        "ratio_cpp_over_python": round(cpp_rate / py_rate, 3),
        "cpp_seconds": [round(s, 4) for s in cpp],
        "python_seconds": [round(s, 4) for s in py],
        "machine": platform.machine(),
        "cpus": os.cpu_count(),
    }, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
