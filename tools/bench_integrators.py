#!/usr/bin/env python3
"""Hybrid integrator benchmark; prints JSON.

- CPU µs per model step of each integrator on the RTHS benchmark's case 1 (3 DOFs, one
  experimental, El Centro at 1/4096 s) with a linear spring as the "station" callback, beside
  the bare cost of calling that callback (``callback_us``): what the rehearsal's ~164k steps
  cost in the integrator alone (``case1_steps`` of them at the case's CR integrator, ``_s``);
- the reference response (with scipy's first import, about 2 s of it here) and J1-J9 + FEI of
  the whole case (s).

Target: a few µs per step (the whole 40 s rehearsal, station included, in about 2 s).  The
machine is shared: compare the step cost with ``callback_us``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from vcontroller.hybrid.integrators import INTEGRATOR_TYPES, make_integrator  # noqa: E402
from vcontroller.hybrid.metrics import benchmark_j, fei  # noqa: E402
from vcontroller.hybrid.model import load_model  # noqa: E402
from vcontroller.hybrid.reference import reference_response  # noqa: E402

CASE = ROOT / "examples" / "rths-benchmark" / "case1.toml"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=40000, help="steps per integrator")
    args = parser.parse_args()
    model = load_model(CASE)
    n = model.n
    k_e = np.zeros((n, n))
    k_e[0, 0] = model.reference.stiffness[0, 0]
    out = np.zeros(n)

    def spring(u: np.ndarray) -> np.ndarray:
        out[0] = 1.19e6 * u[0]
        return out

    result: dict[str, float | int] = {}
    steps = min(args.steps, model.nsteps)
    start = time.process_time()
    u = np.zeros(n)
    for _ in range(steps):
        spring(u)
    result["callback_us"] = round((time.process_time() - start) / steps * 1e6, 3)
    for kind in INTEGRATOR_TYPES:
        spec = [f'integrator.type="{kind}"'] + (["integrator.iterations=2"]
                                                if kind == "newmark" else [])
        integ = make_integrator(load_model(CASE, spec), k_e)
        integ.start(spring)
        start = time.process_time()
        for _ in range(steps):
            integ.step(spring)
        result[f"{kind}_us"] = round((time.process_time() - start) / steps * 1e6, 3)
    integ = make_integrator(model, k_e)
    integ.start(spring)
    disp = np.empty((model.nsteps + 1, n))
    disp[0] = integ.d
    start = time.process_time()
    for k in range(model.nsteps):
        integ.step(spring)
        disp[k + 1] = integ.d
    result["case1_steps"] = model.nsteps
    result["case1_s"] = round(time.process_time() - start, 3)
    start = time.process_time()
    ref = reference_response(model)
    result["reference_s"] = round(time.process_time() - start, 3)
    start = time.process_time()
    dt = model.integrator.dt
    benchmark_j(dt, disp[:, 0], disp[:, 0], ref["displacement"][:, 0], disp[:, 1:],
                ref["displacement"][:, 1:])
    fei(dt, disp[:, 0], disp[:, 0])
    result["metrics_s"] = round(time.process_time() - start, 3)
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
