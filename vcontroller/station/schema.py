"""The station file's key tree and its validation (docs/station-file.md).

``SCHEMA`` maps each kind of table to its keys; a ``Key`` says the value's type, whether it is
required, its default, its unit and what it means, so the validator, ``--set`` and
``vcontroller keys`` all read one description.  ``Validator`` checks a parsed file against it
and reports every problem at once with the file, the line and the dotted key.  Strings are
checked too: no NUL or other control characters, and lengths an operating system and a
recording accept, so a hostile name fails here with its key named and not later in a run.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any

from vcontroller.station.ctick import DEFAULT_TICK, TICK_MODES
from vcontroller.station.layout import DEFAULT_OPERATION_BUDGET, VALVE_LIMIT
from vcontroller.station.toml_lines import line_of
from vcontroller.text import did_you_mean, show

__all__ = [
    "ACTIONS",
    "COMMAND_TYPES",
    "COMPENSATOR_TYPES",
    "HSM_STATES",
    "IDENTITY",
    "MAX_NAME",
    "MAX_PATH",
    "MODE_TYPES",
    "NO_DEFAULT",
    "PROTOCOLS",
    "SCHEMA",
    "SPECIMEN_TYPES",
    "WAVEFORMS",
    "Key",
    "StationConfigError",
    "Validator",
    "describe",
    "is_num",
    "shown_key",
    "text_problem",
]

ACTIONS = ("indicate", "station power off", "interlock", "program stop", "program hold")
COMMAND_TYPES = ("none", "ramp", "cyclic", "segments", "profile", "external")
WAVEFORMS = ("sine", "triangle", "square")
HSM_STATES = ("off", "low", "high")
PROTOCOLS = ("genericclient", "shadowsite", "generictcp", "csi")
SPECIMEN_TYPES = ("calculated", "adapter")

MAX_NAME = 255  # characters in a name (a signal, a channel, a station): one line of a display
MAX_PATH = 4095  # characters in a path (Linux PATH_MAX less its NUL); 255 per component
MAX_TEXT = 10_000  # characters in a description
_CONTROL = re.compile(r"[\x00-\x1f\x7f]")
_CONTROL_TEXT = re.compile(r"[\x00-\x08\x0b\x0c\x0e-\x1f\x7f]")  # tab, CR, LF allowed


class StationConfigError(Exception):
    """Raised with every problem found in a station file; str() is one line per problem.

    Parameters
    ----------
    problems : list of str
        One message per problem, each ``FILE:LINE: KEY: what is wrong``.
    """

    def __init__(self, problems: list[str]):
        self.problems = problems
        super().__init__("\n".join(problems))


class _NoDefault:
    def __repr__(self) -> str:
        return "NO_DEFAULT"


NO_DEFAULT: Any = _NoDefault()


@dataclass(frozen=True, slots=True)
class Key:
    """One key of a table: type (see ``Validator.check_type``), required, default, unit, doc.

    ``unit`` may name another signal's unit: ``{signal}`` (the entry's signal), ``{feedback}``
    (a control mode's feedback) or ``{command}`` (the channel's active mode's feedback).
    A default is listed by ``vcontroller keys`` when the file leaves the key out.
    """

    type: str
    required: bool = False
    default: Any = NO_DEFAULT
    unit: str = ""
    doc: str = ""


_DOF = Key("int", doc="the specimen DOF (1-6) this entry belongs to: left out when the "
           "specimen has fewer DOFs")

SCHEMA: dict[str, dict[str, Key]] = {
    "root": {
        "station": Key("table:station", True),
        "signals": Key("tables:signal"),
        "channels": Key("tables:channel"),
        "calculated": Key("tables:calculated"),
        "sensors": Key("tables:sensor"),
        "limits": Key("tables:limit"),
        "hydraulics": Key("table:hydraulics"),
        "specimen": Key("table:specimen"),
        "record": Key("table:record"),
        "ports": Key("tables:port"),
        "console": Key("table:console"),
        "compensator": Key("table:compensator"),
        "actuator": Key("table:actuator"),
        "friction": Key("table:friction"),
    },
    "station": {
        "name": Key("str", True, doc="the station's name"),
        "system_rate": Key("int", True, unit="Hz", doc="ticks per second"),
        "units": Key("str", doc="a note on the units the station works in"),
        "description": Key("text", doc="what the station is"),
        "seed": Key("int", default=0, doc="noise seed (vcontroller run --seed overrides it)"),
        "calc_budget": Key("int", default=DEFAULT_OPERATION_BUDGET, unit="ops",
                           doc="per-tick operation budget of loops in calculations"),
        "tick": Key("str", default=DEFAULT_TICK,
                    doc=f"tick engine: {' | '.join(TICK_MODES)} (compiled C or Python)"),
    },
    "signal": {
        "name": Key("str", True, doc="the signal's name"),
        "dimension": Key("str", doc="its dimension (Length, Force, Unitless, ...)"),
        "unit": Key("str", doc="its unit"),
        "min": Key("num", unit="{signal}", doc="fullscale minimum: results are clipped to it"),
        "max": Key("num", unit="{signal}", doc="fullscale maximum: results are clipped to it"),
        "value": Key("num", default=0.0, unit="{signal}",
                     doc="initial value (held when nothing produces the signal)"),
        "dof": _DOF,
    },
    "channel": {
        "name": Key("str", True, doc="the control channel's name"),
        "output": Key("str", doc="the valve Output signal (default: NAME Output)"),
        "polarity": Key("str", default="normal", doc='"normal" or "invert"'),
        "balance": Key("num", default=0.0, unit="V", doc="valve null offset"),
        "mode": Key("str", doc="the control mode active at start (default: the first)"),
        "setpoint": Key("num", default=0.0, unit="{command}",
                        doc="added to the program command"),
        "modes": Key("tables:mode", True),
        "command": Key("table:command"),
        "dof": _DOF,
    },
    "mode": {
        "name": Key("str", True, doc="the control mode's name"),
        "feedback": Key("str", True, doc="the feedback signal of this mode"),
        "type": Key("str", default="closed loop",
                    doc='"closed loop" (PIDF on the feedback) or "open loop" (Output = '
                    "gain x command, no feedback control)"),
        "gain": Key("num", unit="V/{feedback}",
                    doc="open loop: valve Output per unit of command"),
        "P": Key("num", default=0.0, unit="V/{feedback}", doc="proportional gain, on the error"),
        "I": Key("num", default=0.0, unit="V/({feedback} s)",
                 doc=f"integral gain, on the error (anti-windup at +-{VALVE_LIMIT:g} V)"),
        "D": Key("num", default=0.0, unit="V s/{feedback}",
                 doc="derivative gain, on the rate of the feedback"),
        "F": Key("num", default=0.0, unit="V s/{feedback}",
                 doc="feed-forward gain, on the rate of the command"),
        "lowpass": Key("num", default=0.0, unit="Hz", doc="forward-loop filter corner (0: off)"),
    },
    "command": {
        "type": Key("str", True, doc="none | ramp | cyclic | segments | profile | external"),
        "target": Key("num", unit="{command}", doc="ramp: the level it ends at"),
        "time": Key("num", unit="s", doc="ramp: its duration"),
        "shape": Key("str", doc="cyclic: sine | triangle | square"),
        "amplitude": Key("num", unit="{command}", doc="cyclic: amplitude"),
        "frequency": Key("num", unit="Hz", doc="cyclic: frequency"),
        "cycles": Key("num", doc="cyclic: number of cycles (0: until stopped)"),
        "points": Key("points", doc="segments/profile: [[t, level], ...]"),
        "segments": Key("points", doc="segments: [[level, duration], ...] from 0"),
        "file": Key("path", doc="profile: a CSV of time, value"),
        "scale": Key("num", doc="profile: multiplies the file's values"),
        "repeat": Key("bool", doc="segments/profile: start again at the end"),
        "signal": Key("str", doc="external: the signal it follows"),
        "gain": Key("num", doc="external: multiplies the signal"),
    },
    "calculated": {
        "name": Key("str", doc="the calculated signal's name (default: the script's)"),
        "script": Key("path", True, doc="the calculation script, relative to this file"),
        "params": Key("params", doc="calculation parameters"),
        "bind": Key("bind", doc="script signal -> station signal (or a constant)"),
        "outputs": Key("strlist", doc="the station signals the script may write"),
        "dof": _DOF,
    },
    "sensor": {
        "signal": Key("str", True, doc="the conditioned signal it produces"),
        "input": Key("str", True, doc="the signal it reads"),
        "gain": Key("num", default=1.0, doc="multiplies the input"),
        "range": Key("pair", unit="{signal}", doc="saturation [low, high]"),
        "bits": Key("int", doc="ADC resolution over the range"),
        "lsb": Key("num", unit="{signal}", doc="ADC step (instead of bits)"),
        "noise": Key("num", default=0.0, unit="{signal}", doc="Gaussian noise, sigma"),
        "offset": Key("num", default=0.0, unit="{signal}", doc="auto offset"),
        "dof": _DOF,
    },
    "limit": {
        "signal": Key("str", True, doc="the signal it watches"),
        "upper": Key("num", unit="{signal}", doc="upper limit"),
        "lower": Key("num", unit="{signal}", doc="lower limit"),
        "action": Key("str", doc="action on a trip (both sides)"),
        "upper_action": Key("str", doc="action when above upper"),
        "lower_action": Key("str", doc="action when below lower"),
        "enabled": Key("bool", default=True, doc="the detector is armed"),
        "dof": _DOF,
    },
    "hydraulics": {
        "startup": Key("str", default="off", doc="off | low | high, requested at start"),
        "turn_on_time": Key("num", default=1.0, unit="s", doc="off -> low, and low -> high"),
        "low_pressure": Key("num", default=0.3, doc="fraction of rated pressure at HSM low"),
    },
    "specimen": {
        "stiffness": Key("matrix", doc="stiffness matrix (its size is the number of DOFs)"),
        "damping": Key("matrix", doc="damping matrix"),
        "mass": Key("matrix", doc="mass matrix"),
        "channels": Key("strlist", doc="the control channels of its DOFs, in order"),
        # an external finite-element specimen (docs/methods/fe-adapter.md)
        "type": Key("str", default="calculated",
                    doc='calculated (the station\'s "Specimen" calculation) | adapter (an '
                    "OpenSees adapter element the station connects to)"),
        "address": Key("str", doc='adapter: "HOST:PORT" of the adapter element (its ipPort)'),
        "dofs": Key("intlist", doc="adapter: the specimen DOFs (1-based) it carries, in the "
                    "adapter element's order (default: all)"),
        "penalty": Key("num", doc="adapter: the adapter element's -stif, in the stiffness's "
                       "units (checked at start: 2-3 orders above the specimen stiffness)"),
        "timeout": Key("num", default=5.0, unit="s",
                       doc="adapter: the longest wait for one reply before the interlock trips"),
        "connect_timeout": Key("num", default=10.0, unit="s",
                               doc="adapter: how long to retry connecting at start"),
        "displacements": Key("strlist", doc='adapter: the signal sent per carried DOF '
                             '(default: the "Specimen" calculation\'s length inputs)'),
        "forces": Key("strlist", doc='adapter: the signal its force is held in per carried '
                      'DOF (default: the "Specimen" calculation\'s outputs)'),
    },
    "record": {
        "signals": Key("strlist", doc="what --record writes (default: every signal)"),
        "decimation": Key("int", default=1, doc="keep every K-th tick"),
    },
    "port": {
        "protocol": Key("str", True, doc="genericclient | shadowsite | generictcp | csi"),
        "port": Key("int", True, doc="TCP/UDP port number (0: any free one)"),
        "bind": Key("str", default="127.0.0.1", doc="address to listen on"),
        "udp": Key("bool", default=False, doc="genericclient over UDP"),
        "ramp_time": Key("num", default=0.01, unit="s",
                         doc="each trial displacement is reached at the end of its ramp"),
        "command": Key("str", default="ramp", doc='ramp | predictor-corrector: how trials '
                       'become commands (docs/methods/predictor-corrector.md)'),
        "substeps": Key("int", doc="predictor-corrector: ticks per model step, at least 10 "
                        "(default: the ramp's ticks, at least 10)"),
        "dofs": Key("tables:dof"),
    },
    "dof": {
        "channel": Key("str", True, doc="the control channel of this client DOF"),
        "displacement": Key("str", True, doc="the signal read back as its displacement"),
        "force": Key("str", True, doc="the signal read back as its force"),
        "length_factor": Key("num", default=1.0,
                             doc="station length units per model unit (model in m: 1000)"),
        "force_factor": Key("num", default=1.0,
                            doc="station force units per model unit (model in N: 0.001)"),
        "length_unit": Key("str", doc="the model's unit of this DOF's displacement (m, mm, "
                           "in, rad, deg, ...): sets length_factor"),
        "force_unit": Key("str", doc="the model's unit of this DOF's force (N, kN, kip, N*m, "
                          "...): sets force_factor"),
    },
    "console": {
        "tcp": Key("int", doc="console TCP port"),
        "serial": Key("str", doc="console serial port (a pyserial URL)"),
        "bind": Key("str", doc="address the console listens on"),
    },
}

# The [compensator] table (docs/compensation.md): one law for every control channel a hybrid
# port drives, between the port's ramp output and the PIDF.
SCHEMA["compensator"] = {
    "type": Key("str", default="none",
                doc="none | polynomial | inverse | ats | feedforward | benchmark | force-rate"),
    "delay": Key("num", default=0.0, unit="s",
                 doc="the delay to compensate (polynomial: extrapolation time; inverse: "
                 "alpha = 1 + delay x rate; ats: a1 = delay at start)"),
    "order": Key("int", default=3, doc="polynomial: order of the Lagrange extrapolation, 1-3"),
    "alpha": Key("num", unit="ticks",
                 doc="inverse: the first-order model's alpha >= 1 (default 1 + delay x rate)"),
    "adaptive": Key("bool", default=False,
                    doc="inverse: adapt alpha from the tracking indicator (PI law)"),
    "kp": Key("num", default=0.0, unit="1/{command}^2",
              doc="adaptive inverse: alpha per unit of tracking indicator"),
    "ki": Key("num", default=0.0, unit="1/({command}^2 s)",
              doc="adaptive inverse: alpha per unit of tracking indicator integral"),
    "alpha_min": Key("num", default=1.0, unit="ticks", doc="adaptive inverse: lowest alpha"),
    "alpha_max": Key("num", unit="ticks",
                     doc="adaptive inverse: highest alpha (default 1 + 0.1 s x rate)"),
    "a0": Key("num", default=1.0, doc="feedforward: coefficient of the command"),
    "a1": Key("num", default=0.0, unit="s", doc="feedforward: coefficient of its rate"),
    "a2": Key("num", default=0.0, unit="s^2", doc="feedforward: coefficient of its 2nd rate"),
    "a3": Key("num", default=0.0, unit="s^3", doc="feedforward: coefficient of its 3rd rate"),
    "window": Key("num", default=1.0, unit="s", doc="ats: least-squares window"),
    "update": Key("int", default=16, unit="ticks", doc="ats: ticks between updates"),
    "threshold": Key("num", default=0.254, unit="{command}",
                     doc="ats: adapt only while |feedback| exceeds it (0.01 in)"),
    "gain": Key("num", default=0.0, unit="{command} s/{force}",
                doc="force-rate: command added per unit of force rate"),
    "gains": Key("numlist", unit="{command} s/{force}",
                 doc="force-rate: one gain per port DOF, in port order (instead of gain)"),
    "cutoff": Key("num", default=20.0, unit="Hz",
                  doc="force-rate: low-pass of the force rate; ats: Butterworth of the "
                  "derivatives (0: off)"),
}
SCHEMA["actuator"] = {
    "delay": Key("num", default=0.0, unit="s",
                 doc='pure delay between command and achieved displacement (plant scripts '
                 'read it as "@actuator.delay")'),
}
SCHEMA["friction"] = {
    "level": Key("num", default=1.0, unit="-",
                 doc='scale on every swivel friction force, 1 the documented nominal, 0 none '
                 '(plant scripts read it as "@friction.level")'),
}
COMPENSATOR_TYPES = ("none", "polynomial", "inverse", "ats", "feedforward", "benchmark",
                     "force-rate")
MODE_TYPES = ("closed loop", "open loop")

# The key that names an entry of an array of tables, so ``--set`` can address it by name.
IDENTITY: dict[str, str] = {
    "signal": "name",
    "channel": "name",
    "mode": "name",
    "calculated": "name",
    "sensor": "signal",
    "limit": "signal",
    "dof": "channel",
}


def describe(value: Any) -> str:
    if isinstance(value, str):
        return show(value)
    if isinstance(value, dict):
        return "a table"
    if isinstance(value, list):
        return "an array"
    return repr(value)


def is_num(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def text_problem(value: str, kind: str = "str") -> str | None:
    """Why a string cannot be used (a name, a ``path`` or a ``text``), or None."""
    m = (_CONTROL_TEXT if kind == "text" else _CONTROL).search(value)
    if m is not None:
        ch = m.group()
        what = "a NUL character" if ch == "\0" else f"the control character U+{ord(ch):04X}"
        return f"contains {what} (at character {m.start() + 1})"
    limit = {"path": MAX_PATH, "text": MAX_TEXT}.get(kind, MAX_NAME)
    if len(value) > limit:
        return f"is {len(value)} characters long; at most {limit} are allowed"
    if kind == "path":
        longest = max((len(p) for p in value.replace("\\", "/").split("/")), default=0)
        if longest > 255:
            return f"has a path component of {longest} characters; at most 255 are allowed"
    return None


def shown_key(path: str, limit: int = 200) -> str:
    """A key for a message: control characters escaped, a hostile length cut."""
    if _CONTROL.search(path):
        path = _CONTROL.sub(lambda m: f"\\u{ord(m.group()):04x}", path)
    if len(path) > limit:
        path = f"{path[: limit // 2]}...{path[-limit // 2 :]}"
    return path


class Validator:
    """Checks a parsed station file against ``SCHEMA``; collects every problem."""

    def __init__(self, filename: str, lines: dict[str, int], origins: dict[str, str]):
        self.filename = filename
        self.lines = lines
        self.origins = origins  # path -> "--set ..." for overridden values
        self.problems: list[str] = []

    def error(self, path: str, message: str) -> None:
        origin = next((o for p, o in self.origins.items()
                       if path == p or path.startswith(p + ".") or path.startswith(p + "[")),
                      None)
        line = line_of(self.lines, path)
        shown = shown_key(path)
        if origin is not None:
            self.problems.append(f"{shown_key(origin, 400)}: {shown}: {message}")
            return
        where = f"{self.filename}:{line}" if line else self.filename
        self.problems.append(f"{where}: {shown}: {message}")

    def text(self, value: str, path: str, kind: str = "str") -> bool:
        why = text_problem(value, kind)
        if why is not None:
            self.error(path, f"the string {show(value)} {why}")
            return False
        return True

    def table(self, kind: str, value: Any, path: str) -> dict | None:
        if not isinstance(value, dict):
            self.error(path, f"expected a table, got {describe(value)}")
            return None
        schema = SCHEMA[kind]
        for key in value:
            if key not in schema:
                where = f"{path}.{key}" if path else key
                known = ", ".join(schema)
                if text_problem(key) is None:
                    hint = did_you_mean(key, schema)
                    hint = f" ({hint})" if hint else ""
                    self.error(where, f"unknown key '{key}'{hint}; allowed here: {known}")
                else:
                    self.error(path or "the station file",
                               f"unknown key {show(key)}; allowed here: {known}")
        for key, spec in schema.items():
            where = f"{path}.{key}" if path else key
            if key not in value:
                if spec.required:
                    self.error(path or key, f"missing required key '{key}'")
                continue
            self.check_type(spec.type, value[key], where)
        return value

    def check_type(self, typ: str, v: Any, path: str) -> bool:
        ok = True
        if typ in ("str", "path", "text"):
            if not isinstance(v, str):
                self.error(path, f"expected a string, got {describe(v)}")
                return False
            return self.text(v, path, typ)
        if typ == "int":
            ok = isinstance(v, int) and not isinstance(v, bool)
            want = "an integer"
        elif typ == "num":
            ok = is_num(v) and math.isfinite(v)
            want = "a finite number"
        elif typ == "bool":
            ok = isinstance(v, bool)
            want = "true or false"
        elif typ == "strlist":
            ok = isinstance(v, list) and all(isinstance(x, str) for x in v)
            want = "an array of strings"
            if ok:
                bad = [(i, x) for i, x in enumerate(v) if text_problem(x) is not None]
                for i, x in bad[:5]:
                    self.text(x, f"{path}[{i}]")
                if len(bad) > 5:
                    self.error(path, f"and {len(bad) - 5} more strings that cannot be names")
                return not bad
        elif typ == "numlist":
            ok = isinstance(v, list) and all(is_num(x) and math.isfinite(x) for x in v)
            want = "an array of finite numbers"
        elif typ == "intlist":
            ok = isinstance(v, list) and all(isinstance(x, int) and not isinstance(x, bool)
                                             for x in v)
            want = "an array of integers"
        elif typ == "pair":
            ok = isinstance(v, list) and len(v) == 2 and all(is_num(x) for x in v)
            want = "[low, high]"
        elif typ == "matrix":
            ok = (isinstance(v, list) and len(v) > 0
                  and all(isinstance(r, list) and len(r) == len(v) for r in v)
                  and all(is_num(x) and math.isfinite(x) for r in v for x in r))
            want = "a square matrix [[...], [...]] of numbers"
        elif typ == "points":
            ok = isinstance(v, list) and all(
                isinstance(p, list) and len(p) == 2 and all(is_num(x) for x in p) for p in v)
            want = "an array of [number, number] pairs"
        elif typ == "params":
            if not isinstance(v, dict):
                ok, want = False, "a table of parameter values"
            else:
                for k, x in v.items():
                    if not self.text(k, f"{path}.{k}"):
                        continue
                    good = (is_num(x) or (isinstance(x, str) and x.startswith("@"))
                            or (isinstance(x, list) and x and all(is_num(y) for y in x)))
                    if not good:
                        self.error(f"{path}.{k}", "expected a number, an array of numbers or "
                                   f'a reference such as "@specimen.stiffness", got {describe(x)}')
                    elif isinstance(x, str):
                        self.text(x, f"{path}.{k}")
                return True
        elif typ == "bind":
            if not isinstance(v, dict):
                ok, want = False, "a table of script signal = station signal (or number)"
            else:
                for k, x in v.items():
                    if not self.text(k, f"{path}.{k}"):
                        continue
                    if not (isinstance(x, str) or is_num(x)):
                        self.error(f"{path}.{k}", f"expected a signal name or a number, got "
                                   f"{describe(x)}")
                    elif isinstance(x, str):
                        self.text(x, f"{path}.{k}")
                return True
        elif typ.startswith("table:"):
            self.table(typ[6:], v, path)
            return True
        elif typ.startswith("tables:"):
            if not isinstance(v, list) or not all(isinstance(x, dict) for x in v):
                self.error(path, f"expected [[{path.rsplit('.', 1)[-1]}]] tables, got "
                           f"{describe(v)}")
                return False
            for i, item in enumerate(v):
                self.table(typ[7:], item, f"{path}[{i}]")
            return True
        else:  # pragma: no cover - schema typo
            raise AssertionError(typ)
        if not ok:
            self.error(path, f"expected {want}, got {describe(v)}")
        return ok
