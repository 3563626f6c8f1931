#!/usr/bin/env python3
"""The slave of an FE-adapter co-simulation: the specimen as an OpenSees model.

A one-DOF specimen -- a zeroLength spring from a fixed node 1 to node 2, elastic (``--stiffness``)
or hysteretic (``--steel01 FY B``: an elastic-plastic Steel01 with initial stiffness
``--stiffness``, yield force FY and hardening ratio B) -- with an ``adapter`` element on node 2
(wire-protocols.md §3): a penalty spring of stiffness ``--penalty`` that pulls node 2 to the
displacement the station sends and reports the specimen's resisting force back.  The
specimen is rate-independent, so the analysis is static (LoadControl 1.0, one step per
exchange); docs/methods/fe-adapter.md says how a dynamic slave would differ.

Units: those of the station (stations/ideal.toml: mm, kN).

    python examples/adapter/slave.py --port 44000 --stiffness 1.0 --penalty 1000

``element adapter`` waits for the station to connect; the loop then runs one ``analyze(1)``
per exchange until the station sends DIE, on which the adapter element ends the process
with status 255 (Adapter.cpp's ``exit(-1)``, wire-protocols.md §5.9).  If the station goes
away without DIE, the adapter spins (§5.8): stop it with a signal or a timeout.
"""

from __future__ import annotations

import argparse
import sys


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--port", type=int, required=True, help="the adapter element's ipPort")
    p.add_argument("--stiffness", type=float, default=1.0, help="specimen stiffness (kN/mm)")
    p.add_argument("--penalty", type=float, default=1000.0,
                   help="the adapter's penalty stiffness -stif (kN/mm)")
    p.add_argument("--steel01", type=float, nargs=2, metavar=("FY", "B"),
                   help="a hysteretic spring: Steel01 with yield force FY (kN) and "
                   "hardening ratio B")
    args = p.parse_args(argv)

    import openseespy.opensees as ops

    ops.wipe()
    ops.model("basic", "-ndm", 1, "-ndf", 1)
    ops.node(1, 0.0)
    ops.node(2, 0.0)
    ops.fix(1, 1)
    if args.steel01:
        fy, b = args.steel01
        ops.uniaxialMaterial("Steel01", 1, fy, args.stiffness, b)
    else:
        ops.uniaxialMaterial("Elastic", 1, args.stiffness)
    ops.element("zeroLength", 1, 1, 2, "-mat", 1, "-dir", 1)
    ops.timeSeries("Constant", 1)
    ops.pattern("Plain", 1, 1)  # no loads: the adapter element moves node 2
    print(f"slave: element adapter on port {args.port}, waiting for the station", flush=True)
    ops.element("adapter", 2, "-node", 2, "-dof", 1, "-stif", args.penalty, args.port)
    ops.constraints("Plain")
    ops.numberer("Plain")
    ops.system("BandGeneral")
    ops.test("NormDispIncr", 1e-12, 50)
    ops.algorithm("Newton")
    ops.integrator("LoadControl", 1.0)  # time must advance: the adapter talks once per step
    ops.analysis("Static")
    while True:  # DIE from the station ends the process inside analyze
        if ops.analyze(1) != 0:
            print("slave: analyze failed", file=sys.stderr, flush=True)
            return 2


if __name__ == "__main__":
    sys.exit(main())
