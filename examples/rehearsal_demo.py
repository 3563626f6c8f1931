#!/usr/bin/env python3
"""The main job: check everything, run the calculation examples, run a station, rehearse.

1. `vcontroller check` every calculation script in calcs/ and every station in stations/.
2. Run the 793 manual's example calculations with `vcontroller calc` and show their results.
3. Run stations/uniaxial.toml for 10 s in the fast clock, record it, and plot it.
4. Tune its displacement channel from its first, overshooting gains (vcontroller tune): the
   tune the station ships with.
5. Rehearse a hybrid simulation: the same OpenSees one-storey model (examples/hybrid_sdof.py,
   El Centro x 0.4) against an ideal virtual test system and against the uniaxial station
   before and after the tune, each compared with the elastic reference, so the station's
   delay, friction and noise show.
6. Rehearse the RTHS benchmark (vcontroller rehearse): its four structures with the sample
   controller, and case 1 with the PI alone and with the command driving the plant directly.

Everything goes to out/ (recording, plots, hybrid histories), or to the folder named by the
environment variable VCONTROLLER_OUT.  Exit status 0 when every step worked.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
OUT = Path(os.environ.get("VCONTROLLER_OUT") or ROOT / "out").resolve()
PY = sys.executable
VC = [PY, "-m", "vcontroller"]


def step(title: str) -> None:
    print(f"\n=== {title}", flush=True)


def sh(cmd: list[str], **kw) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, cwd=ROOT, text=True, **kw)


def check_all() -> None:
    step("check every calculation script and station file")
    files = sorted(str(p.relative_to(ROOT)) for p in (ROOT / "calcs").rglob("*.calc"))
    files += sorted(str(p.relative_to(ROOT)) for p in (ROOT / "stations").glob("*.toml"))
    proc = sh([*VC, "check", "-q", *files], capture_output=True)
    if proc.stdout or proc.stderr:
        print(proc.stdout + proc.stderr)
    if proc.returncode:
        raise SystemExit("check failed")
    print(f"{len(files)} files checked: no errors")


def run_calc(script: str, ticks: int, *extra: str, every: int = 1) -> list[list[str]]:
    proc = sh([*VC, "calc", script, "--ticks", str(ticks), "--every", str(every), *extra],
              capture_output=True)
    if proc.returncode:
        print(proc.stderr)
        raise SystemExit(f"vcontroller calc {script} failed")
    return [line.split(",") for line in proc.stdout.splitlines()]


def calc_examples() -> None:
    step("the 793 manual's example calculations (vcontroller calc)")
    rows = run_calc("calcs/examples/stress.calc", 1, "--input", "Axial Force=10")
    print(f"stress: 10 kN on 100 mm^2 -> Axial Stress = {rows[1][2]} kN/mm^2")
    rows = run_calc("calcs/examples/strain_average.calc", 1, "--input", "Strain1=0.0010",
                    "--input", "Strain2=0.0014")
    print(f"strain average of 0.0010 and 0.0014 -> {rows[1][2]}")
    step_csv = OUT / "step.csv"
    step_csv.write_text("Aux Input A\n0\n0\n1\n")
    rows = run_calc("calcs/examples/running_average.calc", 8, "--rate", "2048",
                    "--inputs", str(step_csv))
    print("running average of a unit step at tick 2: "
          + ", ".join(f"{float(r[2]):g}" for r in rows[1:]))
    spike = OUT / "spike.csv"
    spike.write_text("Aux Input A\n0\n0\n0\n5\n0\n0\n0\n")
    rows = run_calc("calcs/examples/spike_filter.calc", 7, "--inputs", str(spike))
    print("spike filter, input 0 0 0 5 0 0 0 -> " + " ".join(f"{float(r[2]):g}" for r in rows[1:]))
    count = OUT / "count.csv"
    count.write_text("Channel 1 Integer Count\n" + "0\n" * 20 + "1\n" * 60)
    rows = run_calc("calcs/examples/segment_pulse.calc", 80, "--rate", "1024",
                    "--inputs", str(count), "--param", "pulseTime=0.02")
    on = [int(r[0]) for r in rows[1:] if float(r[2]) == 1.0]
    print(f"segment pulse: the count changes at tick 20; Digital Output 2 is 1 on ticks "
          f"{on[0]}..{on[-1]} ({(on[-1] - on[0] + 1) / 1024 * 1000:.1f} ms)")
    rows = run_calc("calcs/reference.calc", 2048, every=256)
    print("reference benchmark script (a whole servo loop at 1024 Hz), every 0.25 s:")
    for r in rows[1:]:
        print(f"  t = {float(r[1]):5.2f} s  command {float(r[2]):+8.4f} mm  displacement "
              f"{float(r[4]):+8.4f} mm  force {float(r[5]):+8.4f} kN")


def station_run() -> None:
    step("stations/uniaxial.toml: 10 s in the fast clock, recorded and plotted")
    rec = OUT / "uniaxial.h5"
    proc = sh([*VC, "run", "stations/uniaxial.toml", "--clock", "fast", "--no-ports",
               "--duration", "10", "--record", str(rec), "-q", "--summary-json",
               str(OUT / "uniaxial-summary.json")], capture_output=True)
    print(proc.stderr.strip())
    if proc.returncode:
        raise SystemExit("vcontroller run failed")
    proc = sh([*VC, "plot", str(rec), "--signals", "Ch 1 Command", "Ch 1 Displacement",
               "Ch 1 Force", "Swivel Friction", "--xy", "Ch 1 Displacement,Ch 1 Force",
               "--out", str(OUT)], capture_output=True)
    print(proc.stdout.strip() or proc.stderr.strip())
    if proc.returncode:
        raise SystemExit("vcontroller plot failed")


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def hybrid(station: str, sets: list[str], name: str) -> dict:
    """Run the hybrid model against a station; stop it if the station holds the test."""
    import threading

    port = _free_port()
    overrides = [arg for s in sets for arg in ("--set", s)]
    server = subprocess.Popen([*VC, "run", station, "--clock", "fast", "-q", "--port",
                               str(port), *overrides],
                              cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True)
    log: list[str] = []
    reader = threading.Thread(target=lambda: log.extend(iter(server.stderr.readline, "")),
                              daemon=True)
    reader.start()
    try:
        line = server.stdout.readline()  # "listening genericclient PORT": ready for clients
        if not line.startswith("listening"):
            time.sleep(0.5)
            raise SystemExit(f"{station} did not start: {''.join(log)}")
        out = OUT / f"hybrid-{name}.json"
        t0 = time.perf_counter()
        client = subprocess.Popen([PY, "examples/hybrid_sdof.py", "--port", str(port), "--out",
                                   str(out)], cwd=ROOT, text=True, stdout=subprocess.PIPE,
                                  stderr=subprocess.PIPE)
        trip = None
        while client.poll() is None:  # a held station never answers: watch its log
            trip = next((m for m in log if "->" in m and "limit" in m), None)
            if trip is not None or time.perf_counter() - t0 > 600:
                client.kill()
                break
            time.sleep(0.05)
        client.wait()
        wall = time.perf_counter() - t0
        if trip is not None:
            return {"trip": trip.strip().removeprefix("vcontroller: "), "wall_s": wall}
        if client.returncode:
            raise SystemExit(f"hybrid model against {station} failed:\n"
                             f"{client.stderr.read()}")
        data = json.loads(out.read_text())
        data["wall_s"] = wall
        return data
    finally:
        server.terminate()
        try:
            server.wait(10)
        except subprocess.TimeoutExpired:
            server.kill()


# The displacement mode's first shipped gains (P alone): a 1 mm ramp overshoots 19 %.
UNTUNED = ['channels["Ch 1"].modes["Displacement"].P=1.5',
           'channels["Ch 1"].modes["Displacement"].D=0.0']
# The tuned station with its swivel friction taken out (LuGre Coulomb and static levels 0).
NO_FRICTION = ['calculated["Swivel friction"].params.fc=0',
               'calculated["Swivel friction"].params.fs=0']


def tune() -> None:
    step("tune the uniaxial station's displacement channel from its first gains "
         "(vcontroller tune)")
    sets = [arg for s in UNTUNED for arg in ("--set", s)]
    proc = sh([*VC, "tune", "stations/uniaxial.toml", "--channel", "Ch 1", *sets,
               "--json", str(OUT / "tune.json"), "--plot", str(OUT / "tune.png")],
              capture_output=True, timeout=600)
    print(proc.stdout.strip())
    if proc.returncode:
        raise SystemExit(f"vcontroller tune failed:\n{proc.stderr}")
    print("stations/uniaxial.toml ships with this tune (its comment says how it was obtained).")


def rehearsal() -> None:
    step("hybrid rehearsal: OpenSees one-storey model, El Centro x 0.4")
    ref_file = OUT / "hybrid-reference.json"
    proc = sh([PY, "examples/hybrid_sdof.py", "--reference", "--out", str(ref_file)],
              capture_output=True, timeout=600)
    if proc.returncode:
        raise SystemExit(f"reference model failed:\n{proc.stderr}")
    ref = json.loads(ref_file.read_text())
    runs = {
        "ideal": hybrid("stations/ideal.toml", ["specimen.stiffness=[[1.19]]"], "ideal"),
        "untuned": hybrid("stations/uniaxial.toml", UNTUNED, "uniaxial-untuned"),
        "tuned": hybrid("stations/uniaxial.toml", [], "uniaxial"),
        "frictionless": hybrid("stations/uniaxial.toml", NO_FRICTION, "uniaxial-frictionless"),
    }
    peak_ref = max(abs(v) for v in ref["disp"])
    print("uniaxial station: 'untuned' = its first gains (P 1.5 V/mm), 'tuned' = as shipped, "
          "'frictionless' = tuned, no swivel friction")
    print(f"{'':12s} {'peak disp mm':>11s} {'vs reference':>13s} {'peak force kN':>14s} "
          f"{'max |d - d_ref|':>16s} {'wall s':>7s}")
    print(f"{'reference':12s} {peak_ref:11.3f} {'':>13s} "
          f"{max(abs(v) for v in ref['force']):14.3f} {0.0:16.3e} {'':>7s}")
    change: dict[str, float] = {}
    for name, run in runs.items():
        if "trip" in run:
            print(f"{name:12s} the station stopped the test: {run['trip']}")
            continue
        n = len(run["disp"])
        err = max(abs(a - b) for a, b in zip(run["disp"], ref["disp"][:n], strict=True))
        peak = max(abs(v) for v in run["disp"])
        change[name] = (peak / peak_ref - 1) * 100
        print(f"{name:12s} {peak:11.3f} {change[name]:+12.1f}% "
              f"{max(abs(v) for v in run['force']):14.3f} {err:16.3e} {run['wall_s']:7.2f}")
    if "trip" in runs["ideal"]:
        raise SystemExit("the ideal station should never trip")
    ideal_err = max(abs(a - b) for a, b in zip(runs["ideal"]["disp"], ref["disp"], strict=True))
    if not ideal_err <= 1e-9 * peak_ref:
        raise SystemExit(f"the ideal station should reproduce the reference (error {ideal_err})")
    print("\nThe ideal station reproduces the elastic model exactly: the model and its "
          "communication are right.")
    if "untuned" in change:
        print(f"Untuned, each step's overshoot reverses the swivel friction before the force "
              f"is read: the friction feeds\nenergy into the model and the peak changes by "
              f"{change['untuned']:+.1f} %.")
    if "tuned" in change:
        damps = "frictionless" in change and change["tuned"] < change["frictionless"]
        how = ("the friction opposes the motion as on the rig and damps it" if damps else
               "its overshoot is small but the swivel friction still feeds some energy in")
        print(f"Tuned, {how}: the peak changes by {change['tuned']:+.1f} %.")
    if "frictionless" in change:
        print(f"Without the friction the tuned station changes it by "
              f"{change['frictionless']:+.1f} % (its lag and noise): the rest is the swivel "
              "friction's share,\nthe number to take to the real test (or to compensate).")


# The RTHS benchmark's configurations (stations/rths-benchmark-2020.toml's comment): the
# sample controller (lead + PI), the PI alone, and the command driving the plant directly.
BENCHMARK_RUNS = [
    ("case 1", "lead + PI", "case1", ["compensator.type=\"benchmark\""]),
    ("case 2", "lead + PI", "case2", ["compensator.type=\"benchmark\""]),
    ("case 3", "lead + PI", "case3", ["compensator.type=\"benchmark\""]),
    ("case 4", "lead + PI", "case4", ["compensator.type=\"benchmark\""]),
    ("case 1", "PI alone", "case1", []),
    ("case 1", "direct", "case1", ['channels[0].mode="Direct"']),
]


def _rehearse(case: str, sets: list[str], name: str) -> tuple[dict, str]:
    summary = OUT / f"benchmark-{name}.json"
    overrides = [arg for s in sets for arg in ("--set", s)]
    plots = ["--plots", str(OUT / f"benchmark-{name}")] if name in ("case1-lead-pi",
                                                                    "case1-direct") else []
    proc = sh([*VC, "rehearse", "stations/rths-benchmark-2020.toml", "--model",
               f"examples/rths-benchmark/{case}.toml", *overrides, "--summary", str(summary),
               *plots, "-q"], capture_output=True, timeout=1200)
    if proc.returncode:
        raise SystemExit(f"vcontroller rehearse {case} {' '.join(sets)} failed:\n"
                         f"{proc.stdout}{proc.stderr}")
    return json.loads(summary.read_text()), proc.stdout


def benchmark() -> None:
    step("the RTHS benchmark (Silva et al. 2020): El Centro x 0.4 on its four structures "
         "(vcontroller rehearse)")
    from concurrent.futures import ThreadPoolExecutor

    jobs = []
    with ThreadPoolExecutor(max_workers=max(1, min(len(BENCHMARK_RUNS), os.cpu_count() or 1))) \
            as pool:
        for label, config, case, sets in BENCHMARK_RUNS:
            name = f"{case}-{config.replace(' + ', '-').replace(' ', '-').lower()}"
            jobs.append((label, config, pool.submit(_rehearse, case, sets, name)))
    rows = [(label, config, job.result()[0]) for label, config, job in jobs]
    print(f"{'':7s} {'controller':10s} {'verdict':8s} {'J1 ms':>6s} "
          + " ".join(f"{'J' + str(i) + ' %':>7s}" for i in range(2, 10))
          + f" {'peak force kN':>13s}")

    def num(v, fmt: str) -> str:
        return format(v, fmt) if v is not None else "-"

    for label, config, s in rows:
        verdict = "stable" if s["stable"] else "UNSTABLE"
        print(f"{label:7s} {config:10s} {verdict:8s} {num(s['J1'], '6.2f')} "
              + " ".join(f"{num(s['J' + str(i)], '7.2f')}" for i in range(2, 10))
              + f" {s['peak_force']:13.3f}")
    by = {(label, config): s for label, config, s in rows}
    lead, pi, direct = (by[("case 1", c)] for c in ("lead + PI", "PI alone", "direct"))
    if not (lead["stable"] and pi["stable"]):
        raise SystemExit("the benchmark's controllers should keep case 1 stable")
    if direct["stable"]:
        raise SystemExit("the uncompensated benchmark case should diverge")
    print(f"\nThe sample controller tracks with a {lead['J1']:.2f} ms delay (J1), the PI alone "
          f"with {pi['J1']:.2f} ms; driven directly\nthe plant's own lag makes the test "
          f"diverge (onset {num(direct['onset_s'], '.2f')} s) and the actuator force pins "
          f"at {direct['peak_force']:.2f} kN, its capacity.")


def main() -> int:
    OUT.mkdir(exist_ok=True)
    os.environ.setdefault("MPLBACKEND", "Agg")
    t0 = time.perf_counter()
    check_all()
    calc_examples()
    station_run()
    tune()
    rehearsal()
    benchmark()
    print(f"\nAll done in {time.perf_counter() - t0:.1f} s; results in {OUT}/")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
