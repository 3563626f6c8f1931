#!/usr/bin/env python3
"""A one-storey openseespy model on a genericClient with an explicit integrator, for the
predictor-corrector tests (docs/methods/predictor-corrector.md).

NewmarkExplicit with the Linear algorithm sends one trial per step, the predictor-corrector's
one target per model step.  ``--sleep S`` (or the VCONTROLLER_TEST_SLEEP environment variable)
sleeps S s after every step: a model that cannot keep up with real time.

    python tests/predcorr/sdof_explicit.py --port P --steps 200 --out result.json
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time

DT = 0.01  # s, the model step
PERIOD = 0.5  # s, the storey's natural period
K = 1.0  # kN/mm, the ideal station's default specimen stiffness


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--port", type=int, required=True)
    p.add_argument("--steps", type=int, default=200)
    p.add_argument("--sleep", type=float,
                   default=float(os.environ.get("VCONTROLLER_TEST_SLEEP", "0") or 0))
    p.add_argument("--out", required=True)
    args = p.parse_args(argv)
    import openseespy.opensees as ops

    mass = K / (2 * math.pi / PERIOD) ** 2  # kN s^2/mm
    ops.wipe()
    ops.model("basic", "-ndm", 1, "-ndf", 1)
    ops.node(1, 0.0)
    ops.node(2, 0.0)
    ops.fix(1, 1)
    ops.mass(2, mass)
    ops.element("genericClient", 1, "-node", 2, "-dof", 1, "-server", args.port, "127.0.0.1")
    ops.timeSeries("Trig", 1, 0.0, 10.0, 0.8, "-factor", 0.05 * 9810.0)  # mm/s^2
    ops.pattern("UniformExcitation", 1, 1, "-accel", 1)
    ops.rayleigh(0.5, 0.0, 0.0, 0.0)
    ops.constraints("Plain")
    ops.numberer("Plain")
    ops.system("FullGeneral")
    ops.algorithm("Linear")
    ops.integrator("NewmarkExplicit", 0.5)
    ops.analysis("Transient")
    disp, force = [], []
    t0 = time.perf_counter()
    for _ in range(args.steps):
        if ops.analyze(1, DT) != 0:
            break
        disp.append(ops.nodeDisp(2, 1))
        force.append(ops.eleResponse(1, "forces")[0])
        if args.sleep:
            time.sleep(args.sleep)
    wall = time.perf_counter() - t0
    with open(args.out, "w") as f:
        json.dump({"disp": disp, "force": force, "wall_s": wall}, f)
    ops.wipe()  # DIE to the station
    print(f"{len(disp)} steps, peak displacement {max(map(abs, disp)):.3f} mm")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
