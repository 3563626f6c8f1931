#!/usr/bin/env python3
"""The MAST example as an OpenSees model: examples/mast/model.toml's numerical substructure in
openseespy, the column a 6-DOF ``element genericClient`` at the crosshead's control point,
served by stations/mast-6dof.toml.

3-D, node 1 the ground (fixed), node 2 the column's top with the file's floor mass and
rotational inertia (``mass 2 m m m Jx Jy Jz``); the file's diagonal damping is a zeroLength
element with six viscous materials (``uniaxialMaterial Elastic 0 eta``) between them; the
ground motion loads node 2 with the file's -M·influence·ag (a Plain pattern on one Path
series).  NewmarkExplicit (central difference) with the Linear algorithm, one trial per step,
as the model file's integrator.  Units mm, kN, rad, s: the station's, so its port's factors
are 1.  The station's time runs dt x time_scale a step (10x slowed).

    vcontroller rehearse stations/mast-6dof.toml --set friction.level=0 -q \\
        --client 'python examples/mast/opensees_mast.py --port {port}'

Run it in its own process (openseespy holds the GIL while it waits for the station).
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def wait_for_station(port: int, timeout: float = 30.0) -> None:
    """A genericClient that cannot connect crashes the interpreter: wait for the port."""
    end = time.monotonic() + timeout
    while True:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=1.0).close()
            return
        except OSError:
            if time.monotonic() > end:
                raise SystemExit(f"no station listening on 127.0.0.1:{port}") from None
            time.sleep(0.1)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--port", type=int, default=int(os.environ.get("VCONTROLLER_PORT", 8090)))
    ap.add_argument("--model", type=Path, default=HERE / "model.toml", help="the model file")
    ap.add_argument("--out", type=Path, help="write the six DOFs' peak displacements as JSON")
    args = ap.parse_args(argv)

    from vcontroller.hybrid.model import load_model

    model = load_model(args.model)
    dt, m, c = model.integrator.dt, model.mass, model.damping
    ag = model.excitation.accel
    steps = model.nsteps

    import openseespy.opensees as ops

    ops.wipe()
    ops.model("basic", "-ndm", 3, "-ndf", 6)
    ops.node(1, 0.0, 0.0, 0.0)
    ops.fix(1, 1, 1, 1, 1, 1, 1)
    ops.node(2, 0.0, 0.0, 0.0)
    ops.mass(2, *(float(m[i, i]) for i in range(6)))
    for i in range(6):
        ops.uniaxialMaterial("Elastic", i + 1, 0.0, float(c[i, i]))
    ops.element("zeroLength", 1, 1, 2, "-mat", 1, 2, 3, 4, 5, 6, "-dir", 1, 2, 3, 4, 5, 6,
                "-doRayleigh", 0)
    wait_for_station(args.port)
    ops.element("genericClient", 2, "-node", 2, "-dof", 1, 2, 3, 4, 5, 6, "-server",
                args.port, "127.0.0.1")
    ops.timeSeries("Path", 1, "-dt", dt, "-values", *map(float, ag[: steps + 1]))
    ops.pattern("Plain", 1, 1)
    load = -(m @ model.excitation.influence)
    ops.load(2, *map(float, load))
    ops.constraints("Plain")
    ops.numberer("Plain")
    ops.system("FullGeneral")
    ops.algorithm("Linear")
    ops.integrator("NewmarkExplicit", 0.5)
    ops.analysis("Transient")
    peaks = [0.0] * 6
    for _ in range(steps):
        if ops.analyze(1, dt) != 0:
            print(f"analysis failed at t = {ops.getTime():.4f} s")
            break
        for j in range(6):
            peaks[j] = max(peaks[j], abs(ops.nodeDisp(2, j + 1)))
    print(f"{args.model.name}: {steps} steps, peak X {peaks[0]:.3f} mm, Y {peaks[1]:.3f} mm, "
          f"RX {peaks[3]:.3g} rad, RY {peaks[4]:.3g} rad")
    if args.out:
        args.out.write_text(json.dumps({"peaks": peaks}))
    ops.wipe()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
