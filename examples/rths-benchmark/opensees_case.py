#!/usr/bin/env python3
"""An RTHS benchmark case as an OpenSees model: the numerical substructure in openseespy, the
first storey an ``element genericClient`` served by the station.

The model file (examples/rths-benchmark/case1.toml ... case4.toml, docs/model-file.md) gives
the numerical substructure's M, C and K; here they become nodal masses and a network of
zeroLength spring-dashpots (``uniaxialMaterial Elastic E eta``: one between every pair of
floors with -K_ij and -C_ij, one to the ground with the row sums), so OpenSees assembles
exactly the file's K and C.  The ground motion loads each floor with the file's
-M·influence·ag (a Plain pattern on one Path series).  NewmarkExplicit (central difference)
with the Linear algorithm, one trial per step, as real-time hybrid tests run.  Units m, N,
kg, s; the station's port converts (stations/rths-benchmark-2020.toml).

    vcontroller rehearse stations/rths-benchmark-2020.toml \\
        --client 'python examples/rths-benchmark/opensees_case.py --port {port} --duration 2'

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
    ap.add_argument("--case", type=Path, default=HERE / "case1.toml", help="the model file")
    ap.add_argument("--duration", type=float, help="model seconds (default: the file's)")
    ap.add_argument("--out", type=Path, help="write the floors' peak displacements as JSON")
    args = ap.parse_args(argv)

    from vcontroller.hybrid.model import load_model

    sets = [f"excitation.duration={args.duration}"] if args.duration else []
    model = load_model(args.case, sets)
    (exp,) = model.experimental
    n, dt = model.n, model.integrator.dt
    M, C, K = model.mass, model.damping, model.stiffness
    ag = model.excitation.accel

    import openseespy.opensees as ops

    ops.wipe()
    ops.model("basic", "-ndm", 1, "-ndf", 1)
    ground = n + 1
    ops.node(ground, 0.0)
    ops.fix(ground, 1)
    for i in range(n):
        ops.node(i + 1, 0.0)
        ops.mass(i + 1, float(M[i, i]))
    tag = 0
    for i in range(n):  # ground springs: the row sums; floor-to-floor: -K_ij, -C_ij
        for j in range(i, n):
            k = float(K[i].sum()) if i == j else -float(K[i, j])
            c = float(C[i].sum()) if i == j else -float(C[i, j])
            if k == 0.0 and c == 0.0:
                continue
            tag += 1
            ops.uniaxialMaterial("Elastic", tag, k, c)
            ops.element("zeroLength", tag, ground if i == j else i + 1, j + 1, "-mat", tag,
                        "-dir", 1, "-doRayleigh", 0)
    wait_for_station(args.port)
    ops.element("genericClient", tag + 1, "-node", exp.dof + 1, "-dof", 1, "-server",
                args.port, "127.0.0.1")
    steps = model.nsteps
    if ag is not None:
        ops.timeSeries("Path", 1, "-dt", dt, "-values", *map(float, ag[: steps + 1]))
        ops.pattern("Plain", 1, 1)
        mi = M @ model.excitation.influence
        for i in range(n):
            ops.load(i + 1, -float(mi[i]))
    ops.constraints("Plain")
    ops.numberer("Plain")
    ops.system("FullGeneral")
    ops.algorithm("Linear")
    ops.integrator("NewmarkExplicit", 0.5)
    ops.analysis("Transient")
    peaks = [0.0] * n
    for _ in range(steps):
        if ops.analyze(1, dt) != 0:
            print(f"analysis failed at t = {ops.getTime():.4f} s")
            break
        for i in range(n):
            peaks[i] = max(peaks[i], abs(ops.nodeDisp(i + 1, 1)))
    print(f"{args.case.name}: {steps} steps, peak floor displacements "
          + ", ".join(f"{1000 * p:.3f}" for p in peaks) + " mm")
    if args.out:
        args.out.write_text(json.dumps({"peaks_m": peaks}))
    ops.wipe()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
