#!/usr/bin/env python3
"""openseespy client models for end-to-end tests of a genericClient server.

Run it as its own process: openseespy holds the GIL while it waits on the socket, so a server
in the same process deadlocks (wire-protocols.md §5.7).  The server must already be
listening when the ``element genericClient`` command runs (§5.6), and a genericClient spins
forever if its server dies (§5.8), so callers need a watchdog (e.g. ``subprocess`` timeout).

    python tests/clients/opensees_models.py --port P [--udp] --ndof 2 --analysis newmark \\
        --steps 300 --k-json '[[100,-100],[-100,100]]' --out result.json
    python tests/clients/opensees_models.py --reference --ndof 2 ... --out reference.json

``--reference`` builds the same model with ordinary elastic elements of the same stiffness:

* ndof 2 (the §2.6 model): 2-D, node 1 fixed, node 2 (mass 1) free in x; genericClient
  ``-node 1 2 -dof 1 -dof 1``, K = k·[[1,-1],[-1,1]]; reference ``truss`` with Elastic E = k.
* ndof 1: 1-D, genericClient ``-node 2 -dof 1``; reference ``zeroLength`` (Elastic k).
* ndof 6: 3-D, genericClient ``-node 2 -dof 1 2 3 4 5 6``; reference ``zeroLength`` with six
  Elastic materials if K is diagonal, else ``linearElasticSpring -stif K`` (any full K).

Analyses: ``newmark`` (Newmark ½ ¼ + Newton, Trig ground motion, mass-proportional damping,
as §2.6), ``explicit`` (NewmarkExplicit 0.5 + Linear), ``static`` (LoadControl with a sine
load pattern, Newton), ``newmark-linear`` (Newmark ½ ¼ with the Linear algorithm: one solve
per step with the tangent, no iterations, so noisy forces need no convergence test; the
recorded force is read right after the trial that moves to the new step), ``static-linear``
(the static load with the Linear algorithm: one trial per step, each a load increment over
the initial stiffness, so the first trial already moves the specimen by load/k).  Every step
records node 2's displacements and the element's global resisting forces (``eleResponse
'forces'``, one extra getForce per step, as in §2.6).

Options for a model in other units or against a real plant (defaults give the §2.6 model):
``--mass`` scales the nodal masses, ``--scale`` the ground motion (or the static load), e.g.
``--scale 1000`` for a model in mm (the motion is 0.3 g with g = 9.81); ``--alpha-m`` is the
Rayleigh mass-proportional factor; ``--tol``/``--max-iter`` set the Newton convergence test
(NormDispIncr), which must allow for measurement noise against a station with sensors.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

G = 9.81
DT = 0.01
ALPHA_M = 0.4  # 2·ζ·ω with ζ = 2 %, ω = 10 rad/s (§2.6)
DEFAULT_K: dict[int, list[list[float]]] = {
    1: [[100.0]],
    2: [[100.0, -100.0], [-100.0, 100.0]],
    6: [
        [400.0, 20.0, 0.0, 0.0, 5.0, 0.0],
        [-10.0, 300.0, 15.0, 0.0, 0.0, 0.0],
        [0.0, 25.0, 500.0, 0.0, 0.0, 0.0],
        [0.0, 0.0, 0.0, 200.0, 0.0, 3.0],
        [2.0, 0.0, 0.0, 0.0, 250.0, 0.0],
        [0.0, 0.0, 0.0, -4.0, 0.0, 150.0],
    ],  # not symmetric on purpose: a row-major mix-up changes the answer
}


def build_model(ops: Any, args: argparse.Namespace, k: list[list[float]]) -> dict[str, Any]:
    """Nodes, masses and element 1 (genericClient or its elastic twin); returns model facts."""
    ndof = args.ndof
    if ndof == 2:
        if not (k[0][0] == k[1][1] == -k[0][1] == -k[1][0]):
            raise SystemExit("ndof 2 is the §2.6 truss model: K must be k*[[1,-1],[-1,1]]")
        ops.model("basic", "-ndm", 2, "-ndf", 2)
        ops.node(1, 0.0, 0.0)
        ops.node(2, 1.0, 0.0)
        ops.fix(1, 1, 1)
        ops.fix(2, 0, 1)
        ops.mass(2, args.mass, 0.0)
        free, ndf = [1], 2
        gc_nodes: list[Any] = ["-node", 1, 2, "-dof", 1, "-dof", 1]
    elif ndof == 1:
        ops.model("basic", "-ndm", 1, "-ndf", 1)
        ops.node(1, 0.0)
        ops.node(2, 0.0)
        ops.fix(1, 1)
        ops.mass(2, args.mass)
        free, ndf = [1], 1
        gc_nodes = ["-node", 2, "-dof", 1]
    elif ndof == 6:
        ops.model("basic", "-ndm", 3, "-ndf", 6)
        ops.node(1, 0.0, 0.0, 0.0)
        ops.node(2, 0.0, 0.0, 0.0)
        ops.fix(1, 1, 1, 1, 1, 1, 1)
        ops.mass(2, *(args.mass * m for m in (1.0, 1.0, 1.0, 0.5, 0.5, 0.5)))
        free, ndf = [1, 2, 3, 4, 5, 6], 6
        gc_nodes = ["-node", 2, "-dof", 1, 2, 3, 4, 5, 6]
    else:
        raise SystemExit(f"unsupported --ndof {ndof}")
    if len(k) != ndof or any(len(row) != ndof for row in k):
        raise SystemExit(f"--k-json must be {ndof}x{ndof}")

    if not args.reference:
        extra: list[Any] = []
        if args.udp:
            extra.append("-udp")
        if args.data_size:
            extra += ["-dataSize", args.data_size]
        ops.element("genericClient", 1, *gc_nodes, "-server", args.port, args.host, *extra)
        kind = "genericClient"
    elif ndof == 2:
        ops.uniaxialMaterial("Elastic", 1, k[1][1])
        ops.element("truss", 1, 1, 2, 1.0, 1)
        kind = "truss"
    elif all(k[i][j] == 0.0 for i in range(ndof) for j in range(ndof) if i != j):
        for i in range(ndof):
            ops.uniaxialMaterial("Elastic", i + 1, k[i][i])
        mats = list(range(1, ndof + 1))
        ops.element("zeroLength", 1, 1, 2, "-mat", *mats, "-dir", *range(1, ndof + 1))
        kind = "zeroLength"
    else:
        flat = [k[i][j] for i in range(ndof) for j in range(ndof)]  # row by row
        ops.element("linearElasticSpring", 1, 1, 2, "-dir", *range(1, ndof + 1), "-stif", *flat)
        kind = "linearElasticSpring"
    # the element's global force vector covers both nodes for every element but the 1-node
    # genericClients (ndof 1 and 6); node 2's part is what the two runs share
    node2_slice = (ndf, 2 * ndf) if (args.reference or ndof == 2) else (0, ndf)
    return {"free": free, "ndf": ndf, "element": kind, "node2_slice": node2_slice}


def define_loading(ops: Any, args: argparse.Namespace) -> None:
    """Ground motion for the transient analyses, a sine nodal load for the static one."""
    period = 0.8  # 1.25 Hz
    if args.analysis.startswith("static"):
        ops.timeSeries("Trig", 1, 0.0, 1.0e6, period, "-factor", args.scale)
        ops.pattern("Plain", 1, 1)
        loads = {1: [1.0], 2: [1.0, 0.0], 6: [1.0, -0.5, 0.8, 0.2, -0.1, 0.3]}[args.ndof]
        ops.load(2, *loads)
        return
    dirs = {1: [(1, 0.3)], 2: [(1, 0.3)], 6: [(1, 0.3), (2, 0.2), (3, -0.1)]}[args.ndof]
    for tag, (direction, amp) in enumerate(dirs, start=1):
        ops.timeSeries("Trig", tag, 0.0, 2.0, period, "-factor", amp * G * args.scale)
        ops.pattern("UniformExcitation", tag, direction, "-accel", tag)
    ops.rayleigh(args.alpha_m, 0.0, 0.0, 0.0)


def define_analysis(ops: Any, args: argparse.Namespace) -> None:
    ops.constraints("Plain")
    ops.numberer("Plain")
    ops.system("FullGeneral")  # K may be non-symmetric
    if args.analysis == "newmark":
        ops.test("NormDispIncr", args.tol, args.max_iter)
        ops.algorithm("Newton")
        ops.integrator("Newmark", 0.5, 0.25)
        ops.analysis("Transient")
    elif args.analysis == "newmark-linear":
        ops.algorithm("Linear")
        ops.integrator("Newmark", 0.5, 0.25)
        ops.analysis("Transient")
    elif args.analysis == "explicit":
        ops.algorithm("Linear")
        ops.integrator("NewmarkExplicit", 0.5)
        ops.analysis("Transient")
    elif args.analysis == "static":
        ops.test("NormDispIncr", args.tol, args.max_iter)
        ops.algorithm("Newton")
        ops.integrator("LoadControl", DT)
        ops.analysis("Static")
    elif args.analysis == "static-linear":
        ops.algorithm("Linear")
        ops.integrator("LoadControl", DT)
        ops.analysis("Static")
    else:
        raise SystemExit(f"unknown --analysis {args.analysis}")


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Build, analyse, record; the result is written before ``wipe`` sends DIE."""
    import openseespy.opensees as ops

    k = json.loads(args.k_json) if args.k_json else DEFAULT_K[args.ndof]
    k = [[float(v) for v in row] for row in k]
    ops.wipe()
    t0 = time.perf_counter()
    facts = build_model(ops, args, k)
    define_loading(ops, args)
    define_analysis(ops, args)
    lo, hi = facts["node2_slice"]
    times: list[float] = []
    disp: list[list[float]] = []
    force: list[list[float]] = []
    status = 0
    for _ in range(args.steps):
        status = ops.analyze(1) if args.analysis.startswith("static") else ops.analyze(1, DT)
        if status != 0:
            break
        times.append(ops.getTime())
        disp.append([ops.nodeDisp(2, d) for d in range(1, facts["ndf"] + 1)])
        force.append(list(ops.eleResponse(1, "forces"))[lo:hi])
    wall = time.perf_counter() - t0
    return {
        "mode": "reference" if args.reference else "genericClient",
        "element": facts["element"],
        "ndof": args.ndof,
        "analysis": args.analysis,
        "udp": bool(args.udp),
        "steps": len(times),
        "status": status,
        "k": k,
        "time": times,
        "disp": disp,
        "force": force,
        "wall_s": wall,
        "mass": args.mass,
        "scale": args.scale,
    }


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--port", type=int, help="genericClient server port")
    parser.add_argument("--host", default="127.0.0.1")
    parser.add_argument("--udp", action="store_true", help="genericClient -udp")
    parser.add_argument("--data-size", type=int, default=0, help="genericClient -dataSize")
    parser.add_argument("--ndof", type=int, choices=(1, 2, 6), default=2)
    parser.add_argument(
        "--analysis",
        choices=("newmark", "explicit", "static", "static-linear", "newmark-linear"),
        default="newmark",
    )
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--k-json", default="", help="n×n stiffness, list of rows")
    parser.add_argument("--reference", action="store_true", help="elastic elements, no server")
    parser.add_argument("--mass", type=float, default=1.0, help="nodal mass factor (default 1)")
    parser.add_argument(
        "--scale",
        type=float,
        default=1.0,
        help="ground motion (static: load) factor, e.g. 1000 for mm (default 1)",
    )
    parser.add_argument(
        "--alpha-m",
        type=float,
        default=ALPHA_M,
        help=f"Rayleigh mass-proportional damping factor (default {ALPHA_M})",
    )
    parser.add_argument(
        "--tol",
        type=float,
        default=1.0e-10,
        help="Newton test NormDispIncr tolerance (default 1e-10)",
    )
    parser.add_argument("--max-iter", type=int, default=20, help="Newton iterations (default 20)")
    parser.add_argument("--out", type=Path, required=True, help="result JSON file")
    args = parser.parse_args(argv)
    if not args.reference and args.port is None:
        parser.error("--port is required unless --reference")
    if args.steps < 1:
        parser.error("--steps must be positive")
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    result = run(args)
    args.out.write_text(json.dumps(result))
    import openseespy.opensees as ops

    ops.wipe()  # genericClient sends DIE (99) here
    return 0 if result["status"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
