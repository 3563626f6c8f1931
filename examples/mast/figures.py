"""The figures of docs/mast.md, drawn from rehearsals of this example (and a sweep's results).

    python examples/mast/figures.py --out figures
    python examples/mast/figures.py --map mast-map/results.csv --out figures

The first runs ``vcontroller rehearse`` four times (friction off, nominal, nominal with the
force-rate compensation, and the nominal's first 0.5 s recorded tick by tick) and draws
``mast-moments.png`` (the measured RX and RY moments and the RX trial, step by step) and
``mast-reversals.png`` (the vertical actuators' piston velocity and friction against the RX
moment, tick by tick); the second draws ``mast-map.png`` from a ``vcontroller sweep`` over
friction.level x compensator.gain.  Every command docs/mast.md shows is run by tests/mast.
"""

from __future__ import annotations

import argparse
import csv
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
REHEARSE = [sys.executable, "-m", "vcontroller", "rehearse", str(ROOT / "stations" /
            "mast-6dof.toml"), "--model", str(ROOT / "examples" / "mast" / "model.toml"), "-q"]
FORCE_RATE = ["--set", "compensator.type=force-rate", "--set", "compensator.gain=-3e-11"]
CASES = {"friction off": ["--set", "friction.level=0"],
         "friction.level=1": ["--set", "friction.level=1"],
         "friction.level=1, force-rate": ["--set", "friction.level=1", *FORCE_RATE]}
COLOURS = {"friction off": "0.5", "friction.level=1": "tab:red",
           "friction.level=1, force-rate": "tab:blue"}


def rehearse(args: list[str], work: Path, tag: str, record: bool = False) -> Path:
    """One rehearsal; its history CSV (and ``tag``.h5 beside it with ``record``)."""
    history = work / f"{tag}.csv"
    extra = ["--record", str(work / f"{tag}.h5")] if record else []
    proc = subprocess.run([*REHEARSE, *args, "--history", str(history), *extra],
                          capture_output=True, text=True, timeout=600)
    if proc.returncode != 0:  # 0 whatever the verdict (docs/rehearsal.md)
        sys.exit(f"figures: the rehearsal {' '.join(args)} failed:\n{proc.stderr}")
    return history


def moments(work: Path, out: Path) -> None:
    """RX and RY moments and the RX trial per model step, the three cases."""
    import matplotlib.pyplot as plt
    import numpy as np

    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    for k, (name, args) in enumerate(CASES.items()):
        cols = np.genfromtxt(rehearse(args, work, f"case{k}"), delimiter=",", names=True)
        t = cols["time_s"]
        for ax, col in zip(axes, ("RX_force_kN", "RY_force_kN", "u3_mm"), strict=True):
            ax.plot(t, cols[col], color=COLOURS[name], lw=0.8, label=name)
    axes[0].set_ylabel("RX moment (kN mm)")
    axes[1].set_ylabel("RY moment (kN mm)")
    axes[2].set_ylabel("RX trial (rad)")
    axes[2].set_xlabel("model time (s)")
    axes[0].legend(loc="upper left", fontsize=8)
    axes[0].set_title("MAST rehearsal: measured DOF moments, step by step")
    fig.tight_layout()
    fig.savefig(out / "mast-moments.png", dpi=90)
    plt.close(fig)


def reversals(work: Path, out: Path) -> None:
    """The vertical actuators' velocity and friction against the RX moment, tick by tick."""
    import matplotlib.pyplot as plt
    import numpy as np

    from vcontroller.record.reader import read_recording

    rehearse([*CASES["friction.level=1"], "--model-set", "excitation.duration=0.5"], work,
             "ticks", record=True)
    names = ["System Tick Count", "RX Moment", *(f"Act {i} Velocity" for i in range(1, 5)),
             *(f"Act {i} Friction" for i in range(1, 5))]
    rec = read_recording(work / "ticks.h5", names)
    t = np.asarray(rec["System Tick Count"]) / rec.system_rate
    window = (t >= 1.15) & (t <= 2.0)  # the first 17 model steps (the first at 1.1 s)
    tw = t[window]
    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    for i in range(1, 5):
        v = np.asarray(rec[f"Act {i} Velocity"])[window]
        axes[0].plot(tw, v, lw=0.8, label=f"Act {i}")
        axes[1].plot(tw, np.asarray(rec[f"Act {i} Friction"])[window], lw=0.8)
    m = np.asarray(rec["RX Moment"])[window]
    axes[2].plot(tw, m, color="k", lw=0.8)
    flips, side = [], 0  # Act 1's reversals, with a hysteresis of 0.5 mm/s (not its noise)
    for x, v in zip(tw, np.asarray(rec["Act 1 Velocity"])[window], strict=True):
        now = 1 if v > 0.5 else -1 if v < -0.5 else 0
        if now and now != side:
            if side:
                flips.append(x)
            side = now
    for ax in axes:
        for x in flips:
            ax.axvline(x, color="tab:red", lw=0.4, alpha=0.5)
        ax.grid(alpha=0.3)
    axes[0].axhline(0.0, color="k", lw=0.5)
    axes[0].set_ylabel("piston velocity (mm/s)")
    axes[0].legend(loc="upper right", fontsize=8, ncol=4)
    axes[1].set_ylabel("swivel friction (kN)")
    axes[2].set_ylabel("RX moment (kN mm)")
    axes[2].set_xlabel("station time (s); red: Act 1 reverses")
    axes[0].set_title("friction.level=1: the vertical actuators reverse, their friction flips, "
                      "the RX moment jumps")
    fig.tight_layout()
    fig.savefig(out / "mast-reversals.png", dpi=90)
    plt.close(fig)


def stability_map(results: Path, out: Path) -> None:
    """friction.level x compensator.gain: stable dots, unstable crosses, J4 beside."""
    import matplotlib.pyplot as plt

    rows = list(csv.DictReader(results.open()))
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    for row in rows:
        x, y = float(row["friction.level"]), float(row["compensator.gain"])
        stable = row["stable"] == "true"
        ax.scatter([x], [y], marker="o" if stable else "x", s=80,
                   color="tab:blue" if stable else "tab:red")
        ax.annotate(f"J4 {float(row['J4']):.0f} %", (x, y), textcoords="offset points",
                    xytext=(8, 6), fontsize=8)
    ax.scatter([], [], marker="o", color="tab:blue", label="stable")
    ax.scatter([], [], marker="x", color="tab:red", label="unstable (step oscillation)")
    ax.set_xlabel("friction.level")
    ax.set_ylabel("compensator.gain (rad s / (kN mm))")
    ax.set_title("MAST: stability map, force-rate compensation")
    ax.legend(fontsize=8, loc="center right")
    ax.margins(0.25)
    fig.tight_layout()
    fig.savefig(out / "mast-map.png", dpi=90)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True, help="folder for the PNGs")
    ap.add_argument("--map", type=Path, help="a sweep's results.csv: draw only the map")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    import matplotlib

    matplotlib.use("Agg")
    if args.map is not None:
        stability_map(args.map, args.out)
        return 0
    with tempfile.TemporaryDirectory() as tmp:
        moments(Path(tmp), args.out)
        reversals(Path(tmp), args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
