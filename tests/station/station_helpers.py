"""Small stations for the station tests: tiny plant scripts, station files in tmp, runners.

Every station here is a TOML file written into the test's tmp directory; its calculation
scripts are the tiny ones below (written next to it) or calcs/plant scripts by absolute path.
``make_runtime`` builds a StationRuntime the way ``vcontroller run`` does (load_station ->
build_station -> StationRuntime); ``record`` runs ticks with the runtime's own recording buffer
(one row per tick: Time, then every recorded signal), ``trace`` runs tick by tick and reads
what the station reports after each tick.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from vcontroller.station.build import build_station
from vcontroller.station.config import load_station
from vcontroller.station.runtime import RecordingBuffer, StationRuntime

ROOT = Path(__file__).resolve().parents[2]
STATIONS = ROOT / "stations"
PLANT = ROOT / "calcs" / "plant"
VC = [sys.executable, "-m", "vcontroller"]

# The 793's own message (flextest-793.md §1.3, M793 p.313).
INVALID_FEEDBACK_793 = ("Cannot turn on hydraulic power because one or more of the control "
                        "channels has an INVALID active feedback.")

SCRIPTS = {
    # an ideal servovalve and actuator: velocity = kv * (Output - v0) * pressure
    "valve.calc": """\
// ideal valve: the piston velocity is proportional to the valve drive (and the pressure)
// @input  "Valve"     V
// @input  "Pressure"  -
// @output "Position"  mm
// @param  kv = 1.0    mm/(s V)
// @param  v0 = 0.0    V        the valve's null offset
real x;
x = x + "kv" * ("Valve" - "v0") * "Pressure" * dt();
"Position" = x;
""",
    # a conditioner that fails (sqrt of a negative number: NaN) while its gate is negative
    "gate.calc": """\
// passes In through while Gate >= 0; NaN (a fault) while Gate < 0
// @input  "In"    mm
// @input  "Gate"  -
// @output "Out"   mm
real y;
if ("Gate" < 0.0) y = sqrt("Gate");
else y = "In";
"Out" = y;
""",
    "linear.calc": """\
// Out = k * In + c
// @input  "In"   -
// @output "Out"  -
// @param  k = 1.0
// @param  c = 0.0
"Out" = "k" * "In" + "c";
""",
    "sum.calc": """\
// Out = In + Add
// @input  "In"   -
// @input  "Add"  -
// @output "Out"  -
"Out" = "In" + "Add";
""",
    "count.calc": """\
// reads its own output: sees the value of the tick before
// @output "Count"  -
"Count" = "Count" + 1.0;
""",
}


def write_scripts(directory: Path) -> dict[str, Path]:
    directory.mkdir(parents=True, exist_ok=True)
    out = {}
    for name, text in SCRIPTS.items():
        path = directory / name
        path.write_text(text)
        out[name.removesuffix(".calc")] = path
    return out


def header(rate: int = 1000, startup: str = "off", turn_on_time: float = 0.0,
           low_pressure: float = 0.3, seed: int = 0) -> str:
    return f"""\
[station]
name = "test station"
system_rate = {rate}
seed = {seed}

[hydraulics]
startup = "{startup}"
turn_on_time = {turn_on_time!r}
low_pressure = {low_pressure!r}
"""


def valve_loop(scripts: dict[str, Path], *, P: float = 0.0, I: float = 0.0, D: float = 0.0,
               F: float = 0.0, lowpass: float = 0.0, kv: float = 10.0, v0: float = 0.0,
               pressure: str | float = 1.0, polarity: str = "normal", balance: float = 0.0,
               command: str = "") -> str:
    """One control channel "Ch" closing its loop on "Pos" through the ideal valve."""
    pres = f'"{pressure}"' if isinstance(pressure, str) else repr(float(pressure))
    cmd = f"\n  [channels.command]\n{command}" if command else ""
    return f"""
[[signals]]
name = "Pos"
dimension = "Length"
unit = "mm"

[[channels]]
name = "Ch"
polarity = "{polarity}"
balance = {balance!r}
  [[channels.modes]]
  name = "Displacement"
  feedback = "Pos"
  P = {P!r}
  I = {I!r}
  D = {D!r}
  F = {F!r}
  lowpass = {lowpass!r}{cmd}

[[calculated]]
name = "Valve"
script = "{scripts['valve']}"
params = {{ kv = {kv!r}, v0 = {v0!r} }}
bind = {{ "Valve" = "Ch Output", "Position" = "Pos", "Pressure" = {pres} }}
"""


class Log(list):
    """Collects what the runtime logs."""

    def __call__(self, message: str) -> None:
        self.append(message)

    def __bool__(self) -> bool:  # an empty log is still a log (the runtime tests `log or ...`)
        return True


def write_station(directory: Path, text: str, name: str = "station.toml") -> Path:
    path = directory / name
    path.write_text(text)
    return path


def make_runtime(path: Path | str, overrides: list[str] | None = None) -> StationRuntime:
    """load_station -> build_station -> StationRuntime; the runtime's log is ``rt.log``."""
    cfg = load_station(path, overrides)
    return StationRuntime(build_station(cfg), log=Log())


def runtime_from_text(directory: Path, text: str, overrides: list[str] | None = None,
                      name: str = "station.toml") -> StationRuntime:
    return make_runtime(write_station(directory, text, name), overrides)


def record(rt: StationRuntime, n: int, block_rows: int = 4096) -> dict[str, np.ndarray]:
    """Run n ticks recording every recorded signal each tick: {name: array}, "Time" too."""
    names = ["Time", *rt.program.recorded]
    cols = len(names)
    blocks: list[np.ndarray] = []

    def sink(view: memoryview, rows: int) -> None:
        blocks.append(np.frombuffer(bytes(view), dtype="<f8").reshape(rows, cols).copy())

    buf = RecordingBuffer(cols, block_rows, sink)
    rt.attach_recording(buf)
    rt.run(n)
    buf.flush()
    rt.recording = None
    rt.set("_rec", False)
    data = np.concatenate(blocks) if blocks else np.zeros((0, cols))
    return {name: data[:, i] for i, name in enumerate(names)}


def trace(rt: StationRuntime, n: int, names: list[str]) -> np.ndarray:
    """Run n ticks one at a time; row k holds the named signals after tick k."""
    out = np.empty((n, len(names)))
    for k in range(n):
        rt.run(1)
        out[k] = rt.read(names)
    return out


def run_cli(*args: str, timeout: float = 120.0, cwd: Path | None = None,
            check: bool = False) -> subprocess.CompletedProcess:
    proc = subprocess.run([*VC, *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, cwd=cwd or ROOT)
    if check:
        assert proc.returncode == 0, proc.stderr
    return proc


def read_json(path: Path) -> dict:
    return json.loads(Path(path).read_text())


def line_of(text: str, fragment: str, start: int = 1) -> int:
    """1-based number of the first line at or after ``start`` that contains ``fragment``."""
    for i, line in enumerate(text.splitlines(), start=1):
        if i >= start and fragment in line:
            return i
    raise AssertionError(f"{fragment!r} not in the station text")


def sine_phasor(y: np.ndarray, t: np.ndarray, f: float) -> complex:
    """Least-squares phasor P of y = Re(P e^{j 2 pi f t}) + c."""
    w = 2.0 * np.pi * f
    basis = np.column_stack([np.cos(w * t), -np.sin(w * t), np.ones_like(t)])
    (a, b, _), *_ = np.linalg.lstsq(basis, y, rcond=None)
    return complex(a, b)
