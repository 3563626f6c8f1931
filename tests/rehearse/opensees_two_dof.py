"""The identity tests' two-storey model in openseespy, its second storey a genericClient.

Nodes 1 (fixed), 2 and 3 (the floors, mass 1 each) in 1-D; the first storey a numerical
zeroLength spring of 200, the second storey ``genericClient -node 2 3 -dof 1 -dof 1`` (the
station's 2x2 specimen).  Mass-proportional damping ``rayleigh(alphaM, 0, 0, 0)``, the
ground motion of rehearse_helpers.ground_motion as a uniform excitation, NewmarkExplicit 0.5
with the Linear algorithm.  Writes the floors' displacement after every step (and at t = 0)
to a JSON file, as repr-exact floats.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import openseespy.opensees as ops


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--port", type=int, required=True)
    p.add_argument("--dt", type=float, required=True)
    p.add_argument("--steps", type=int, required=True)
    p.add_argument("--alpha-m", type=float, required=True)
    p.add_argument("--out", type=Path, required=True)
    a = p.parse_args()
    accel = [3000.0 * math.sin(2 * math.pi * 1.25 * t) if t <= 2.0 else 0.0
             for t in (i * a.dt for i in range(a.steps + 1))]
    ops.wipe()
    ops.model("basic", "-ndm", 1, "-ndf", 1)
    ops.node(1, 0.0)
    ops.node(2, 0.0)
    ops.node(3, 0.0)
    ops.fix(1, 1)
    ops.mass(2, 1.0)
    ops.mass(3, 1.0)
    ops.uniaxialMaterial("Elastic", 1, 200.0)
    ops.element("zeroLength", 1, 1, 2, "-mat", 1, "-dir", 1)
    ops.element("genericClient", 2, "-node", 2, 3, "-dof", 1, "-dof", 1, "-server", a.port,
                "127.0.0.1")
    ops.rayleigh(a.alpha_m, 0.0, 0.0, 0.0)
    ops.timeSeries("Path", 1, "-dt", a.dt, "-values", *accel)
    ops.pattern("UniformExcitation", 1, 1, "-accel", 1)
    ops.constraints("Plain")
    ops.numberer("Plain")
    ops.system("FullGeneral")
    ops.algorithm("Linear")
    ops.integrator("NewmarkExplicit", 0.5)
    ops.analysis("Transient")
    disp = [[ops.nodeDisp(2, 1), ops.nodeDisp(3, 1)]]
    for _ in range(a.steps):
        if ops.analyze(1, a.dt) != 0:
            return 2
        disp.append([ops.nodeDisp(2, 1), ops.nodeDisp(3, 1)])
    ops.wipe()
    a.out.write_text(json.dumps({"displacement": disp}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
