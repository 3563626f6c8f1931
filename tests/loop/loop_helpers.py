"""Small real stations for the loop tests: an ideal valve loop, a calculation that faults.

Every station is a TOML file in the test's tmp directory with its calculation scripts beside
it; ``runtime`` builds it the way ``vcontroller run`` does and collects what it logs.
"""

from __future__ import annotations

from pathlib import Path

from vcontroller.station.build import build_station
from vcontroller.station.config import load_station
from vcontroller.station.runtime import StationRuntime

ROOT = Path(__file__).resolve().parents[2]
UNIAXIAL = ROOT / "stations" / "uniaxial.toml"

VALVE = """\
// ideal valve: the piston velocity is proportional to the valve drive
// @input  "Valve"     V
// @output "Position"  mm
// @param  kv = 10.0   mm/(s V)
real x;
x = x + "kv" * "Valve" * dt();
"Position" = x;
"""

# 0/0 at tick 100: NaN assigned to an output signal, a run-time fault
FAULT = """\
// Out = 0 / (tick - 100): a run-time fault (NaN) at tick 100
// @output "Out"  -
"Out" = 0.0 / (real("System Tick Count") - 100.0);
"""


def station_text(directory: Path, *, P: float = 1.0, rate: int = 1000, fault: bool = False,
                 limit: str = "") -> str:
    """One channel "Ch" on an ideal valve; optionally a faulting calculation and a limit."""
    (directory / "valve.calc").write_text(VALVE)
    text = f"""\
[station]
name = "loop test station"
system_rate = {rate}

[hydraulics]
startup = "high"
turn_on_time = 0.0

[[signals]]
name = "Pos"
dimension = "Length"
unit = "mm"
min = -100.0
max = 100.0

[[channels]]
name = "Ch"
  [[channels.modes]]
  name = "Displacement"
  feedback = "Pos"
  P = {P!r}

[[calculated]]
name = "Valve"
script = "{directory / 'valve.calc'}"
bind = {{ "Valve" = "Ch Output", "Position" = "Pos" }}
"""
    if fault:
        (directory / "fault.calc").write_text(FAULT)
        text += f"""
[[calculated]]
name = "Divider"
script = "{directory / 'fault.calc'}"
bind = {{ "Out" = "Quotient" }}
"""
    return text + limit


class Log(list):
    """Collects what the runtime logs."""

    def __call__(self, message: str) -> None:
        self.append(message)

    def __bool__(self) -> bool:  # an empty log is still a log
        return True

    def having(self, fragment: str) -> list[str]:
        return [m for m in self if fragment in m]


def runtime(path: Path | str, overrides: list[str] | None = None) -> StationRuntime:
    rt = StationRuntime(build_station(load_station(path, overrides)), log=Log())
    rt.start()
    return rt


def runtime_from_text(directory: Path, text: str, overrides: list[str] | None = None
                      ) -> StationRuntime:
    path = directory / "station.toml"
    path.write_text(text)
    return runtime(path, overrides)
