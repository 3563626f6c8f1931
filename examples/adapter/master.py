#!/usr/bin/env python3
"""The master of an FE-adapter co-simulation: the numerical part, with the specimen as a
genericClient element.

A one-storey model (mass ``--mass`` on node 2, a sine ground motion) whose storey spring is an
``element genericClient`` on the station's port; the station holds an adapter specimen
(examples/adapter/slave.py), so each trial displacement goes on to the slave's model and its
resisting force comes back.  Explicit integration (NewmarkExplicit, gamma 0.5, Linear: one
trial per step), as real-time co-simulation needs (docs/methods/fe-adapter.md).
``--reference K`` replaces the genericClient by a zeroLength Elastic spring of stiffness K
(with ``--steel01 FY B`` a Steel01 one): the same structure analysed as one model.

Units mm, kN, s (stations/ideal.toml).  Each step appends one JSON line
``{"step", "time", "disp", "force"}`` to ``--out`` (flushed), so a run that a failing slave
stops keeps what it received.

    python examples/adapter/master.py --port 8090 --out master.jsonl
    python examples/adapter/master.py --reference 1.0 --out reference.jsonl
    python examples/adapter/master.py --reference 1.0 --steel01 2.0 0.05 --out steel.jsonl

Run it in its own process (openseespy holds the GIL while it waits for the station), and
with a timeout: a genericClient waits forever for a reply the station does not send.
"""

from __future__ import annotations

import argparse
import json
import socket
import sys
import time
from pathlib import Path

DT = 0.01


def wait_for_station(port: int, timeout: float) -> None:
    """A genericClient that cannot connect crashes the interpreter: wait for the port."""
    end = time.monotonic() + timeout
    while True:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=1.0).close()
            return
        except OSError:
            if time.monotonic() > end:
                raise SystemExit(f"no station listening on 127.0.0.1:{port}") from None
            time.sleep(0.05)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--port", type=int, help="the station's genericclient port")
    p.add_argument("--reference", type=float, metavar="K",
                   help="one model: a zeroLength Elastic spring of stiffness K instead")
    p.add_argument("--steel01", type=float, nargs=2, metavar=("FY", "B"),
                   help="with --reference: the spring is Steel01 (initial stiffness K, yield "
                   "force FY, hardening ratio B), as examples/adapter/slave.py --steel01")
    p.add_argument("--mass", type=float, default=0.01, help="kN s^2/mm (0.01: 10 rad/s at "
                   "1 kN/mm)")
    p.add_argument("--accel", type=float, default=1000.0, help="ground acceleration "
                   "amplitude, mm/s^2")
    p.add_argument("--period", type=float, default=0.8, help="of the ground motion, s")
    p.add_argument("--steps", type=int, default=300)
    p.add_argument("--out", type=Path, required=True)
    args = p.parse_args(argv)
    if (args.port is None) == (args.reference is None):
        p.error("give --port (against the station) or --reference K")

    import openseespy.opensees as ops

    ops.wipe()
    ops.model("basic", "-ndm", 1, "-ndf", 1)
    ops.node(1, 0.0)
    ops.node(2, 0.0)
    ops.fix(1, 1)
    ops.mass(2, args.mass)
    if args.reference is not None:
        if args.steel01:
            ops.uniaxialMaterial("Steel01", 1, args.steel01[0], args.reference, args.steel01[1])
        else:
            ops.uniaxialMaterial("Elastic", 1, args.reference)
        ops.element("zeroLength", 1, 1, 2, "-mat", 1, "-dir", 1)
    else:
        wait_for_station(args.port, 10.0)
        ops.element("genericClient", 1, "-node", 2, "-dof", 1, "-server", args.port,
                    "127.0.0.1")
    ops.timeSeries("Trig", 1, 0.0, 100.0, args.period, "-factor", args.accel)
    ops.pattern("UniformExcitation", 1, 1, "-accel", 1)
    ops.constraints("Plain")
    ops.numberer("Plain")
    ops.system("FullGeneral")
    ops.algorithm("Linear")
    ops.integrator("NewmarkExplicit", 0.5)
    ops.analysis("Transient")
    with args.out.open("w") as out:
        for step in range(1, args.steps + 1):
            if ops.analyze(1, DT) != 0:
                return 2
            line = {"step": step, "time": ops.getTime(), "disp": ops.nodeDisp(2, 1),
                    "force": list(ops.eleResponse(1, "forces"))[-1]}
            out.write(json.dumps(line) + "\n")
            out.flush()
    ops.wipe()  # the genericClient sends DIE: the station's --until-done ends it
    return 0


if __name__ == "__main__":
    sys.exit(main())
