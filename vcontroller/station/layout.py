"""The station's state layout, event and source codes, and named constants, in one place.

The generated tick function (station/codegen.py) keeps everything it touches in local
variables that live between calls in a flat state list ``S``; the runtime (station/runtime.py)
reads and writes ``S`` between ticks by slot name.  Both sides take the slot names, the codes a
tick reports and the numbers they share from here, so they cannot drift apart.

Slot names are identifiers of the generated source: the station-wide ones are constants below,
the per-object ones are a prefix per object (``channel_prefix(0)`` is ``"c0_"``) plus a field.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from vcontroller.calc.runtime import DEFAULT_BUDGET

__all__ = [
    "DEFAULT_OPERATION_BUDGET",
    "EV_FAULT",
    "EV_HSM",
    "EV_INVALID",
    "EV_LIMIT",
    "HOLD",
    "HSM_SLOTS",
    "RAMP_SLOTS",
    "RUN",
    "SOURCE_OF_COMMAND",
    "SRC_CYCLIC",
    "SRC_EXTERNAL",
    "SRC_HOLD",
    "SRC_RAMP",
    "SRC_TABLE",
    "STATION_SIGNALS",
    "STOP",
    "TWO_OVER_PI",
    "VALVE_LIMIT",
    "WAVE",
    "Names",
    "Slot",
    "StateLayout",
    "channel_prefix",
    "limit_prefix",
    "sensor_prefix",
    "unit_prefix",
]

# ----------------------------------------------------------------- constants
VALVE_LIMIT = 10.0  # a valve Output spans +-10 V (flextest-793.md: the servovalve drive)
TWO_OVER_PI = 2.0 / math.pi  # triangle wave = 2/pi * asin(sin(phase))
DEFAULT_OPERATION_BUDGET = DEFAULT_BUDGET  # per-tick operation budget of a calculation's loops

# station signals every station has (the 793's names)
STATION_SIGNALS = ("Time", "System Tick Count", "HSM On", "HSM High", "HSM Pressure",
                   "Interlock", "Run/Stop", "Hold")

# ----------------------------------------------------------------- codes
# program state (slot PROGRAM_STATE)
STOP, RUN, HOLD = 0, 1, 2
# command source of a control channel (slot CH_SOURCE)
SRC_HOLD, SRC_RAMP, SRC_CYCLIC, SRC_TABLE, SRC_EXTERNAL = 0, 1, 2, 3, 4
SOURCE_OF_COMMAND = {"none": SRC_HOLD, "ramp": SRC_RAMP, "cyclic": SRC_CYCLIC,
                     "segments": SRC_TABLE, "profile": SRC_TABLE, "external": SRC_EXTERNAL}
# cyclic wave shape (slot CH_CYCLIC_SHAPE)
WAVE = {"sine": 0, "triangle": 1, "square": 2}
# event kinds a tick reports: (kind, index, what, tick) tuples appended to ``_ev``
EV_FAULT, EV_LIMIT, EV_INVALID, EV_HSM = 1, 2, 3, 4

# ----------------------------------------------------------------- station-wide slots
HSM_PREFIX = "h_"  # the hydraulics and program-state slots: HSM_PREFIX + one of HSM_FIELDS
HSM_FIELDS = frozenset({"p", "goal", "step", "next", "nstep", "ilk", "run"})
HSM_PRESSURE = "h_p"  # pressure fraction reached (0 off .. 1 high)
HSM_GOAL = "h_goal"  # fraction requested
HSM_STEP = "h_step"  # rise per tick
HSM_NEXT = "h_next"  # then this goal (off -> low -> high in one request)
HSM_NEXT_STEP = "h_nstep"
INTERLOCKED = "h_ilk"  # interlock latched
PROGRAM_STATE = "h_run"  # RUN, HOLD or STOP
RECORDING = "_rec"  # the tick packs recorded signals
# the hydraulics slots the fast clock reads for its pending ticks, in this order
HSM_SLOTS = (PROGRAM_STATE, HSM_PRESSURE, HSM_GOAL, HSM_STEP, HSM_NEXT, HSM_NEXT_STEP)


# ----------------------------------------------------------------- per-object slots
def channel_prefix(i: int) -> str:
    """Prefix of control channel ``i``'s slots and tick locals."""
    return f"c{i}_"


def sensor_prefix(i: int) -> str:
    """Prefix of sensor conditioner ``i``'s slots."""
    return f"x{i}_"


def limit_prefix(i: int) -> str:
    """Prefix of limit detector ``i``'s slots."""
    return f"l{i}_"


def unit_prefix(j: int) -> str:
    """Prefix of calculated signal ``j``'s identifiers (its compiler prefix too)."""
    return f"u{j}_"


# control channel fields (after channel_prefix)
CH_MODE = "mode"  # index of the active control mode
CH_P, CH_I, CH_D, CH_F = "P", "I", "D", "F"  # the active mode's gains
CH_FILTERED = "flt"  # the active mode has a low-pass
CH_ALPHA = "a"  # low-pass coefficient
CH_LOWPASS = "lp"  # low-pass state
CH_INTEGRAL = "i"  # integrator state
CH_FB_PREV = "fbp"  # last tick's feedback (D term)
CH_CMD_PREV = "cmdp"  # last tick's command (F term)
CH_FIRST = "first"  # next tick is the first of this mode (no D/F kick)
CH_POLARITY = "pol"
CH_BALANCE = "bal"  # valve balance (V)
CH_U_LO, CH_U_HI = "ulo", "uhi"  # PIDF output that saturates the valve (anti-windup)
CH_SETPOINT = "sp"  # setpoint reached
CH_SETPOINT_TARGET = "spt"  # setpoint target
CH_SETPOINT_STEP = "sps"  # setpoint step per tick
CH_PROGRAM = "prog"  # command generator output
CH_SOURCE = "src"  # SRC_* code of the command generator
CH_RAMP_START = "r0"
CH_RAMP_DELTA = "rd"
CH_RAMP_TARGET = "rt"
CH_RAMP_TICKS = "rn"
CH_RAMP_ELAPSED = "ri"
CH_RAMP_ID = "rid"  # id of the ramp running
CH_RAMP_DONE = "rdone"  # id of the last ramp completed
CH_CYCLIC_TICK = "gt"  # cyclic/table elapsed ticks
CH_CYCLIC_AMPLITUDE = "ga"
CH_CYCLIC_OMEGA = "gw"  # radians per tick
CH_CYCLIC_SHAPE = "gs"  # WAVE code
CH_CYCLIC_TICKS = "gn"  # ticks to run (inf: forever)
CH_TABLE_TIMES = "tt"  # ticks of the points
CH_TABLE_VALUES = "tv"
CH_TABLE_INDEX = "ti"
CH_TABLE_REPEAT = "trep"
CH_EXTERNAL_GAIN = "eg"
CH_OPEN_LOOP = "ol"  # the active mode is open loop (read only where a mode is)
CH_OPEN_GAIN = "olg"  # its gain, V per unit of command

# a channel's ramp slots as the runtime keeps their indices (ramp() is on every trial's path);
# R_* are positions in that tuple
RAMP_SLOTS = (CH_PROGRAM, CH_SETPOINT_TARGET, CH_RAMP_START, CH_RAMP_TARGET, CH_RAMP_DELTA,
              CH_RAMP_TICKS, CH_RAMP_ELAPSED, CH_RAMP_ID, CH_SOURCE, CH_RAMP_DONE)
(R_PROGRAM, R_SETPOINT_TARGET, R_START, R_TARGET, R_DELTA, R_TICKS, R_ELAPSED, R_ID, R_SOURCE,
 R_DONE) = range(len(RAMP_SLOTS))

# sensor fields (after sensor_prefix)
SENSOR_OFFSET = "off"  # conditioner offset (Auto Offset)
SENSOR_NOISE_BLOCK = "nb"  # current block of noise samples
SENSOR_NOISE_INDEX = "ni"  # next sample in the block
SENSOR_NOISE_SOURCE = "g"  # the NoiseSource (namespace, not a slot)

# limit detector fields (after limit_prefix)
LIMIT_ON = "on"
LIMIT_UPPER = "up"
LIMIT_LOWER = "lo"
LIMIT_TRIPPED_UPPER = "tu"  # latched
LIMIT_TRIPPED_LOWER = "tl"

# calculated signal fields (after unit_prefix)
UNIT_ON = "on"  # False once the calculation faulted, until Interlock Reset


CHANNEL_FIELDS = frozenset(v for k, v in dict(globals()).items() if k.startswith("CH_"))
CHANNEL_LOCALS = frozenset({"fb", "e", "u"})  # tick locals (feedback, error, PIDF output)
SENSOR_FIELDS = frozenset({SENSOR_OFFSET, SENSOR_NOISE_BLOCK, SENSOR_NOISE_INDEX,
                           SENSOR_NOISE_SOURCE})
LIMIT_FIELDS = frozenset({LIMIT_ON, LIMIT_UPPER, LIMIT_LOWER, LIMIT_TRIPPED_UPPER,
                          LIMIT_TRIPPED_LOWER})
UNIT_FIELDS = frozenset({UNIT_ON})
assert {HSM_PRESSURE, HSM_GOAL, HSM_STEP, HSM_NEXT, HSM_NEXT_STEP, INTERLOCKED,
        PROGRAM_STATE} == {HSM_PREFIX + f for f in HSM_FIELDS}


class Names:
    """The identifiers of one object's slots: ``Names("c0_", CHANNEL_FIELDS).sp == "c0_sp"``.

    The code generator writes ``f"{c.sp} += {c.sps}"``; a field the layout does not define
    raises AttributeError while the station is built, never a NameError in a tick.
    """

    __slots__ = ("_fields", "_prefix")

    def __init__(self, prefix: str, fields: frozenset[str]):
        self._prefix = prefix
        self._fields = fields

    def __getattr__(self, name: str) -> str:
        if name in self._fields:
            return self._prefix + name
        raise AttributeError(f"no field {name!r} for {self._prefix!r} in the station layout")


# ----------------------------------------------------------------- the map
@dataclass(slots=True)
class Slot:
    """One entry of the state list: its identifier, load-time value and what it holds."""

    ident: str
    initial: Any
    note: str = ""


@dataclass
class StateLayout:
    """The state list ``S`` slot by slot, in order; built once by the code generator."""

    slots: list[Slot] = field(default_factory=list)

    def add(self, ident: str, initial: Any, note: str = "") -> str:
        self.slots.append(Slot(ident, initial, note))
        return ident

    def idents(self) -> list[str]:
        return [s.ident for s in self.slots]

    def initial(self) -> list[Any]:
        return [s.initial for s in self.slots]

    def index(self) -> dict[str, int]:
        return {s.ident: i for i, s in enumerate(self.slots)}
