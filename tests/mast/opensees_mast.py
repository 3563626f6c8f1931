#!/usr/bin/env python3
"""A 6-DOF openseespy genericClient model of the MAST crosshead, run as its own process.

openseespy holds the GIL while it waits on the socket, so the station must be another
process, already listening (wire-protocols.md §5.6-5.7).  3-D, node 1 fixed, node 2 the
crosshead's control point; ``element genericClient 1 -node 2 -dof 1 2 3 4 5 6 -server PORT``
in mm, kN, rad, as stations/mast-6dof.toml's port.  A static analysis (LoadControl, Linear
algorithm: one trial per step over the element's initial stiffness, which the station sends)
brings node 2 to ``--target`` in ``--steps`` load increments of P = K target, then ``--hold``
steps at the full load (each trial corrects the last one's tracking lag).

    python tests/mast/opensees_mast.py --port P --k-json '[[...]]' --target '[...]' --out r.json
"""

from __future__ import annotations

import argparse
import json


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--port", type=int, required=True)
    ap.add_argument("--k-json", required=True, help="6x6 stiffness for the load P = K target")
    ap.add_argument("--target", required=True, help="the pose X Y Z RX RY RZ (mm, rad), JSON")
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--hold", type=int, default=10, help="then steps at the full load")
    ap.add_argument("--out", required=True)
    args = ap.parse_args()
    import numpy as np
    import openseespy.opensees as ops

    k = np.array(json.loads(args.k_json))
    load = k @ np.array(json.loads(args.target))
    ops.wipe()
    ops.model("basic", "-ndm", 3, "-ndf", 6)
    ops.node(1, 0.0, 0.0, 0.0)
    ops.node(2, 0.0, 0.0, 0.0)
    ops.fix(1, 1, 1, 1, 1, 1, 1)
    ops.element("genericClient", 1, "-node", 2, "-dof", 1, 2, 3, 4, 5, 6,
                "-server", args.port, "127.0.0.1")
    ops.timeSeries("Linear", 1)
    ops.pattern("Plain", 1, 1)
    ops.load(2, *load.tolist())
    ops.constraints("Plain")
    ops.numberer("Plain")
    ops.system("FullGeneral")
    ops.integrator("LoadControl", 1.0 / args.steps)
    ops.algorithm("Linear")
    ops.analysis("Static")
    history = []
    for _ in range(args.steps):
        if ops.analyze(1) != 0:
            break
        history.append([ops.nodeDisp(2, j) for j in range(1, 7)])
    ops.integrator("LoadControl", 0.0)  # the full load held: the lag of the last trials settles
    for _ in range(args.hold):
        if ops.analyze(1) != 0:
            break
        history.append([ops.nodeDisp(2, j) for j in range(1, 7)])
    forces = ops.eleForce(1)
    ops.wipe()  # the genericClient's destructor tells the server the test is over
    with open(args.out, "w") as f:
        json.dump({"displacement": history, "load": load.tolist(), "forces": list(forces)}, f)


if __name__ == "__main__":
    main()
