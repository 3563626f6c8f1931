#!/usr/bin/env python3
"""A one-storey hybrid model: the storey's spring is the specimen on the (virtual) rig.

The numerical part (mass, damping, El Centro ground motion, Newmark integration) runs in
OpenSees; the storey stiffness is an ``element genericClient`` that sends trial displacements
to a controller port and gets the measured restoring force back, exactly as against a real
FlexTest station through OpenFresco's SimAppElemServer.  ``--reference`` replaces the
genericClient by an ordinary elastic element, giving the answer a perfect test would give.

Units mm, kN, s (those of stations/uniaxial.toml and stations/ideal.toml with unit factors).

    vcontroller run stations/uniaxial.toml --clock fast --port 8090 &
    python examples/hybrid_sdof.py --port 8090 --out hybrid.json
    python examples/hybrid_sdof.py --reference --out reference.json

Run this in its own process: openseespy holds the GIL while it waits for the station, and a
genericClient waits forever if the station goes away (stop it with Ctrl-C or a timeout).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
RECORD = HERE / "data" / "elcentro-1940-ns.csv"


def wait_for_station(host: str, port: int, timeout: float) -> None:
    """Wait until the station's port accepts a connection (a station started a moment ago
    in the background may not listen yet, and a genericClient that cannot connect crashes
    the interpreter).  The probe closes at once without a message, so a station run with
    --until-done does not take it for a client."""
    import socket
    import time

    end = time.monotonic() + timeout
    while True:
        try:
            socket.create_connection((host, port), timeout=1.0).close()
            return
        except OSError:
            if time.monotonic() > end:
                why = f"no station listening on {host}:{port} after {timeout:g} s"
                raise SystemExit(why) from None
            time.sleep(0.1)


def ground_motion(scale: float) -> tuple[float, list[float]]:
    """El Centro 1940 NS in mm/s², with the record's time step."""
    times, accel = [], []
    for line in RECORD.read_text().splitlines():
        if not line or line.startswith("#"):
            continue
        t, a = line.split(",")
        times.append(float(t))
        accel.append(float(a) * 1000.0 * scale)  # m/s² -> mm/s²
    return times[1] - times[0], accel


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--port", type=int, default=8090, help="the station's genericClient port")
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--wait", type=float, default=30.0,
                    help="seconds to wait for the station to listen (default 30)")
    ap.add_argument("--reference", action="store_true", help="elastic element, no station")
    ap.add_argument("--stiffness", type=float, default=1.19, help="storey stiffness, kN/mm")
    ap.add_argument("--period", type=float, default=0.5, help="natural period, s")
    ap.add_argument("--damping", type=float, default=0.05, help="damping ratio")
    ap.add_argument("--damping-kind", choices=("mass", "stiffness"), default="mass",
                    help="Rayleigh damping proportional to the mass (default) or to the "
                    "current stiffness")
    ap.add_argument("--no-do-rayleigh", action="store_true",
                    help="--reference without zeroLength's -doRayleigh 1: the element then "
                    "gets no stiffness-proportional damping (the pitfall docs/hybrid.md shows)")
    ap.add_argument("--scale", type=float, default=0.4, help="ground motion scale (benchmark 0.4)")
    ap.add_argument("--duration", type=float, default=10.0, help="seconds of the record to run")
    ap.add_argument("--newton", action="store_true",
                    help="Newton iterations to 1e-9 (only against an ideal, noise-free station); "
                    "default: the Linear algorithm, one trial per step, as hybrid tests run")
    ap.add_argument("--out", type=Path, help="write time, displacement and force as JSON")
    args = ap.parse_args(argv)

    import openseespy.opensees as ops

    k = args.stiffness
    omega = 2.0 * math.pi / args.period
    mass = k / omega**2  # kN s²/mm
    dt, accel = ground_motion(args.scale)

    ops.wipe()
    ops.model("basic", "-ndm", 1, "-ndf", 1)
    ops.node(1, 0.0)
    ops.node(2, 0.0)
    ops.fix(1, 1)
    ops.mass(2, mass)
    if args.reference:
        ops.uniaxialMaterial("Elastic", 1, k)
        # zeroLength takes no Rayleigh damping unless asked; genericClient takes it by default,
        # so a reference that compares with it needs -doRayleigh 1 (docs/hybrid.md)
        rayleigh = [] if args.no_do_rayleigh else ["-doRayleigh", 1]
        ops.element("zeroLength", 1, 1, 2, "-mat", 1, "-dir", 1, *rayleigh)
    else:  # the element connects right here: the station must be listening first
        wait_for_station(args.host, args.port, args.wait)
        ops.element("genericClient", 1, "-node", 2, "-dof", 1, "-server", args.port, args.host)
    ops.timeSeries("Path", 1, "-dt", dt, "-values", *accel)
    ops.pattern("UniformExcitation", 1, 1, "-accel", 1)
    if args.damping_kind == "mass":
        ops.rayleigh(2.0 * args.damping * omega, 0.0, 0.0, 0.0)
    else:  # beta_K on the current tangent: genericClient asks the station for it
        ops.rayleigh(0.0, 2.0 * args.damping / omega, 0.0, 0.0)
    ops.constraints("Plain")
    ops.numberer("Plain")
    ops.system("BandGeneral")
    if args.newton:
        ops.test("NormDispIncr", 1.0e-9, 20)
        ops.algorithm("Newton")
    else:  # measured forces carry noise: iterating to a tolerance would never converge
        ops.algorithm("Linear")
    ops.integrator("Newmark", 0.5, 0.25)
    ops.analysis("Transient")

    out = {"time": [], "disp": [], "force": []}
    steps = round(args.duration / dt)
    for _ in range(steps):
        if ops.analyze(1, dt) != 0:
            print(f"analysis failed at t = {ops.getTime():.3f} s", file=sys.stderr)
            break
        out["time"].append(ops.getTime())
        out["disp"].append(ops.nodeDisp(2, 1))
        out["force"].append(ops.eleResponse(1, "forces")[-1])
    peak_d = max(map(abs, out["disp"]), default=0.0)
    peak_f = max(map(abs, out["force"]), default=0.0)
    kind = "reference" if args.reference else f"station port {args.port}"
    print(f"{kind}: {len(out['time'])} steps, peak displacement {peak_d:.3f} mm, "
          f"peak force {peak_f:.3f} kN")
    if args.out:
        args.out.write_text(json.dumps(out))
    ops.wipe()  # sends DIE to the station
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
