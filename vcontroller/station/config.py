"""Station files (TOML): load, apply --set overrides, validate, and turn into typed objects.

Every problem is reported with the file, the line and the dotted key it concerns
(``stations/uniaxial.toml:23: channels[0].modes[0].P: expected a number, got "fast"``), and all
problems are reported at once.  ``--set KEY=VALUE`` changes any value by its dotted path
(TOML syntax for the value) before validation, so an override gets exactly the same checks; an
unknown key is an error naming it.
"""

from __future__ import annotations

import difflib
import itertools
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vcontroller.station.toml_lines import key_lines, line_of

ACTIONS = ("indicate", "station power off", "interlock", "program stop", "program hold")
COMMAND_TYPES = ("none", "ramp", "cyclic", "segments", "profile", "external")
WAVEFORMS = ("sine", "triangle", "square")
HSM_STATES = ("off", "low", "high")
PROTOCOLS = ("genericclient", "shadowsite", "generictcp", "csi")


class StationConfigError(Exception):
    """Raised with every problem found; str() is one line per problem."""

    def __init__(self, problems: list[str]):
        self.problems = problems
        super().__init__("\n".join(problems))


# ---------------------------------------------------------------- typed configuration
@dataclass(slots=True)
class SignalCfg:
    name: str
    dimension: str = "Unitless"
    unit: str = ""
    min: float = -math.inf
    max: float = math.inf
    value: float = 0.0  # initial (and constant, when nothing produces the signal)


@dataclass(slots=True)
class ModeCfg:
    name: str
    feedback: str
    P: float = 0.0
    I: float = 0.0
    D: float = 0.0
    F: float = 0.0
    lowpass: float = 0.0  # forward-loop filter corner, Hz; 0 = off


@dataclass(slots=True)
class CommandCfg:
    type: str = "none"
    target: float = 0.0  # ramp
    time: float = 0.0  # ramp time, s
    shape: str = "sine"  # cyclic
    amplitude: float = 0.0
    frequency: float = 0.0
    cycles: float = 0.0  # 0 = forever
    points: list[tuple[float, float]] = field(default_factory=list)  # segments/profile: (t, v)
    repeat: bool = False
    signal: str = ""  # external
    gain: float = 1.0


@dataclass(slots=True)
class ChannelCfg:
    name: str
    modes: list[ModeCfg]
    output: str = ""
    polarity: int = 1
    balance: float = 0.0
    mode: str = ""
    setpoint: float = 0.0
    command: CommandCfg = field(default_factory=CommandCfg)

    @property
    def command_signal(self) -> str:
        return f"{self.name} Command"

    @property
    def error_signal(self) -> str:
        return f"{self.name} Error"


@dataclass(slots=True)
class CalcCfg:
    name: str
    script: Path
    params: dict[str, Any]
    bind: dict[str, str | float]
    outputs: list[str] | None
    key: str  # e.g. "calculated[2]" for messages


@dataclass(slots=True)
class SensorCfg:
    signal: str
    input: str
    gain: float = 1.0
    range: tuple[float, float] | None = None
    bits: int = 0
    lsb: float = 0.0
    noise: float = 0.0
    offset: float = 0.0
    key: str = ""


@dataclass(slots=True)
class LimitCfg:
    signal: str
    upper: float | None
    lower: float | None
    upper_action: str
    lower_action: str
    enabled: bool = True
    key: str = ""


@dataclass(slots=True)
class HydraulicsCfg:
    startup: str = "off"
    turn_on_time: float = 1.0
    low_pressure: float = 0.3


@dataclass(slots=True)
class SpecimenCfg:
    stiffness: list[list[float]] | None = None
    damping: list[list[float]] | None = None
    mass: list[list[float]] | None = None
    channels: list[str] = field(default_factory=list)

    @property
    def ndof(self) -> int:
        return len(self.stiffness) if self.stiffness else len(self.channels)


@dataclass(slots=True)
class RecordCfg:
    signals: list[str] | None = None
    decimation: int = 1


@dataclass(slots=True)
class DofCfg:
    """One client DOF: the control channel it commands and the signals it reads back."""

    channel: str
    displacement: str
    force: str
    length_factor: float = 1.0  # station length units per model length unit (m -> mm: 1000)
    force_factor: float = 1.0  # station force units per model force unit (N -> kN: 0.001)


@dataclass(slots=True)
class PortCfg:
    protocol: str
    port: int
    bind: str = "127.0.0.1"
    udp: bool = False
    ramp_time: float = 0.01
    dofs: list[DofCfg] = field(default_factory=list)
    key: str = ""


@dataclass(slots=True)
class ConsoleCfg:
    tcp: int | None = None
    serial: str | None = None
    bind: str = "127.0.0.1"


@dataclass(slots=True)
class StationConfig:
    path: Path
    text: str
    name: str
    system_rate: int
    description: str = ""
    seed: int = 0
    calc_budget: int = 100_000
    signals: list[SignalCfg] = field(default_factory=list)
    channels: list[ChannelCfg] = field(default_factory=list)
    calculated: list[CalcCfg] = field(default_factory=list)
    sensors: list[SensorCfg] = field(default_factory=list)
    limits: list[LimitCfg] = field(default_factory=list)
    hydraulics: HydraulicsCfg = field(default_factory=HydraulicsCfg)
    specimen: SpecimenCfg = field(default_factory=SpecimenCfg)
    record: RecordCfg = field(default_factory=RecordCfg)
    ports: list[PortCfg] = field(default_factory=list)
    console: ConsoleCfg = field(default_factory=ConsoleCfg)
    raw: dict = field(default_factory=dict)


# ---------------------------------------------------------------- the schema
# table kind -> {key: (type, required)}; types are checked by _check_type
_SCHEMA: dict[str, dict[str, tuple[str, bool]]] = {
    "root": {
        "station": ("table:station", True),
        "signals": ("tables:signal", False),
        "channels": ("tables:channel", False),
        "calculated": ("tables:calculated", False),
        "sensors": ("tables:sensor", False),
        "limits": ("tables:limit", False),
        "hydraulics": ("table:hydraulics", False),
        "specimen": ("table:specimen", False),
        "record": ("table:record", False),
        "ports": ("tables:port", False),
        "console": ("table:console", False),
    },
    "station": {
        "name": ("str", True),
        "system_rate": ("int", True),
        "units": ("str", False),
        "description": ("str", False),
        "seed": ("int", False),
        "calc_budget": ("int", False),
    },
    "signal": {
        "name": ("str", True),
        "dimension": ("str", False),
        "unit": ("str", False),
        "min": ("num", False),
        "max": ("num", False),
        "value": ("num", False),
    },
    "channel": {
        "name": ("str", True),
        "output": ("str", False),
        "polarity": ("str", False),
        "balance": ("num", False),
        "mode": ("str", False),
        "setpoint": ("num", False),
        "modes": ("tables:mode", True),
        "command": ("table:command", False),
    },
    "mode": {
        "name": ("str", True),
        "feedback": ("str", True),
        "P": ("num", False),
        "I": ("num", False),
        "D": ("num", False),
        "F": ("num", False),
        "lowpass": ("num", False),
    },
    "command": {
        "type": ("str", True),
        "target": ("num", False),
        "time": ("num", False),
        "shape": ("str", False),
        "amplitude": ("num", False),
        "frequency": ("num", False),
        "cycles": ("num", False),
        "points": ("points", False),
        "segments": ("points", False),
        "file": ("str", False),
        "scale": ("num", False),
        "repeat": ("bool", False),
        "signal": ("str", False),
        "gain": ("num", False),
    },
    "calculated": {
        "name": ("str", False),
        "script": ("str", True),
        "params": ("params", False),
        "bind": ("bind", False),
        "outputs": ("strlist", False),
    },
    "sensor": {
        "signal": ("str", True),
        "input": ("str", True),
        "gain": ("num", False),
        "range": ("pair", False),
        "bits": ("int", False),
        "lsb": ("num", False),
        "noise": ("num", False),
        "offset": ("num", False),
    },
    "limit": {
        "signal": ("str", True),
        "upper": ("num", False),
        "lower": ("num", False),
        "action": ("str", False),
        "upper_action": ("str", False),
        "lower_action": ("str", False),
        "enabled": ("bool", False),
    },
    "hydraulics": {
        "startup": ("str", False),
        "turn_on_time": ("num", False),
        "low_pressure": ("num", False),
    },
    "specimen": {
        "stiffness": ("matrix", False),
        "damping": ("matrix", False),
        "mass": ("matrix", False),
        "channels": ("strlist", False),
    },
    "record": {
        "signals": ("strlist", False),
        "decimation": ("int", False),
    },
    "port": {
        "protocol": ("str", True),
        "port": ("int", True),
        "bind": ("str", False),
        "udp": ("bool", False),
        "ramp_time": ("num", False),
        "dofs": ("tables:dof", False),
    },
    "dof": {
        "channel": ("str", True),
        "displacement": ("str", True),
        "force": ("str", True),
        "length_factor": ("num", False),
        "force_factor": ("num", False),
    },
    "console": {
        "tcp": ("int", False),
        "serial": ("str", False),
        "bind": ("str", False),
    },
}


def _describe(value: Any) -> str:
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, dict):
        return "a table"
    if isinstance(value, list):
        return "an array"
    return repr(value)


def _is_num(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


class _Validator:
    def __init__(self, filename: str, lines: dict[str, int], origins: dict[str, str]):
        self.filename = filename
        self.lines = lines
        self.origins = origins  # path -> "--set ..." for overridden values
        self.problems: list[str] = []

    def error(self, path: str, message: str) -> None:
        origin = next((o for p, o in self.origins.items()
                       if path == p or path.startswith(p + ".") or path.startswith(p + "[")),
                      None)
        if origin is not None:
            self.problems.append(f"{origin}: {path}: {message}")
            return
        line = line_of(self.lines, path)
        where = f"{self.filename}:{line}" if line else self.filename
        self.problems.append(f"{where}: {path}: {message}")

    def table(self, kind: str, value: Any, path: str) -> dict | None:
        if not isinstance(value, dict):
            self.error(path, f"expected a table, got {_describe(value)}")
            return None
        schema = _SCHEMA[kind]
        for key in value:
            if key not in schema:
                close = difflib.get_close_matches(key, list(schema), n=1, cutoff=0.6)
                hint = f" (did you mean '{close[0]}'?)" if close else ""
                where = f"{path}.{key}" if path else key
                known = ", ".join(schema)
                self.error(where, f"unknown key '{key}'{hint}; allowed here: {known}")
        for key, (typ, required) in schema.items():
            where = f"{path}.{key}" if path else key
            if key not in value:
                if required:
                    self.error(path or key, f"missing required key '{key}'")
                continue
            self.check_type(typ, value[key], where)
        return value

    def check_type(self, typ: str, v: Any, path: str) -> bool:
        ok = True
        if typ == "str":
            ok = isinstance(v, str)
            want = "a string"
        elif typ == "int":
            ok = isinstance(v, int) and not isinstance(v, bool)
            want = "an integer"
        elif typ == "num":
            ok = _is_num(v) and math.isfinite(v)
            want = "a finite number"
        elif typ == "bool":
            ok = isinstance(v, bool)
            want = "true or false"
        elif typ == "strlist":
            ok = isinstance(v, list) and all(isinstance(x, str) for x in v)
            want = "an array of strings"
        elif typ == "pair":
            ok = isinstance(v, list) and len(v) == 2 and all(_is_num(x) for x in v)
            want = "[low, high]"
        elif typ == "matrix":
            ok = (isinstance(v, list) and len(v) > 0
                  and all(isinstance(r, list) and len(r) == len(v) for r in v)
                  and all(_is_num(x) and math.isfinite(x) for r in v for x in r))
            want = "a square matrix [[...], [...]] of numbers"
        elif typ == "points":
            ok = isinstance(v, list) and all(
                isinstance(p, list) and len(p) == 2 and all(_is_num(x) for x in p) for p in v)
            want = "an array of [number, number] pairs"
        elif typ == "params":
            if not isinstance(v, dict):
                ok, want = False, "a table of parameter values"
            else:
                for k, x in v.items():
                    good = (_is_num(x) or (isinstance(x, str) and x.startswith("@"))
                            or (isinstance(x, list) and x and all(_is_num(y) for y in x)))
                    if not good:
                        self.error(f"{path}.{k}", "expected a number, an array of numbers or "
                                   f'a reference such as "@specimen.stiffness", got {_describe(x)}')
                return True
        elif typ == "bind":
            if not isinstance(v, dict):
                ok, want = False, "a table of script signal = station signal (or number)"
            else:
                for k, x in v.items():
                    if not (isinstance(x, str) or _is_num(x)):
                        self.error(f"{path}.{k}", f"expected a signal name or a number, got "
                                   f"{_describe(x)}")
                return True
        elif typ.startswith("table:"):
            self.table(typ[6:], v, path)
            return True
        elif typ.startswith("tables:"):
            if not isinstance(v, list) or not all(isinstance(x, dict) for x in v):
                self.error(path, f"expected [[{path.rsplit('.', 1)[-1]}]] tables, got "
                           f"{_describe(v)}")
                return False
            for i, item in enumerate(v):
                self.table(typ[7:], item, f"{path}[{i}]")
            return True
        else:  # pragma: no cover - schema typo
            raise AssertionError(typ)
        if not ok:
            self.error(path, f"expected {want}, got {_describe(v)}")
        return ok


# ---------------------------------------------------------------- --set overrides
def _parse_path(path: str) -> list[str | int]:
    """``channels[0].modes[1].P`` or ``channels.0.P`` -> ["channels", 0, "modes", 1, "P"]."""
    parts: list[str | int] = []
    i, n = 0, len(path)
    cur = ""
    while i < n:
        ch = path[i]
        if ch == '"':
            j = path.index('"', i + 1)
            cur += path[i + 1 : j]
            i = j + 1
            continue
        if ch == ".":
            if cur:
                parts.append(int(cur) if cur.isdigit() else cur)
            cur = ""
        elif ch == "[":
            if cur:
                parts.append(int(cur) if cur.isdigit() else cur)
            cur = ""
            j = path.index("]", i)
            parts.append(int(path[i + 1 : j]))
            i = j + 1
            continue
        else:
            cur += ch
        i += 1
    if cur:
        parts.append(int(cur) if cur.isdigit() else cur)
    return parts


def _format_path(parts: list[str | int]) -> str:
    out = ""
    for p in parts:
        if isinstance(p, int):
            out += f"[{p}]"
        else:
            out += ("." if out else "") + p
    return out


def parse_override(text: str) -> tuple[list[str | int], Any]:
    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise ValueError(f"--set {text!r}: expected KEY=VALUE")
    try:
        parts = _parse_path(key.strip())
    except (ValueError, IndexError):
        raise ValueError(f"--set {text!r}: cannot read the key {key.strip()!r}") from None
    if not parts or not isinstance(parts[0], str):
        raise ValueError(f"--set {text!r}: the key must start with a table name")
    value = value.strip()
    try:
        parsed = tomllib.loads(f"v = {value}")["v"]
    except tomllib.TOMLDecodeError:
        if value and all(c not in value for c in "[]{}\"'="):
            parsed = value  # a bare word: take it as a string
        else:
            raise ValueError(f"--set {key.strip()}: {value!r} is not a TOML value") from None
    return parts, parsed


def apply_overrides(raw: dict, overrides: list[str]) -> tuple[dict[str, str], list[str]]:
    """Apply --set values in place; returns (path -> origin text, problems)."""
    origins: dict[str, str] = {}
    problems: list[str] = []
    for text in overrides:
        try:
            parts, value = parse_override(text)
        except ValueError as exc:
            problems.append(str(exc))
            continue
        node: Any = raw
        kinds = ["root"]
        ok = True
        for depth, part in enumerate(parts[:-1]):
            here = _format_path(parts[: depth + 1])
            if isinstance(part, int):
                if not isinstance(node, list) or not -len(node) <= part < len(node):
                    size = len(node) if isinstance(node, list) else 0
                    problems.append(f"--set {text}: no {here} (there are {size})")
                    ok = False
                    break
                node = node[part]
                continue
            if not isinstance(node, dict):
                problems.append(f"--set {text}: {here} is not a table")
                ok = False
                break
            if part not in node:
                kind = kinds[-1]
                sub = _SCHEMA.get(kind, {}).get(part)
                if sub is None or not sub[0].startswith("table"):
                    allowed = ", ".join(_SCHEMA.get(kind, {}))
                    where = kind if kind != "root" else "the station file"
                    problems.append(f"--set {text}: unknown key '{part}' in {where}; "
                                    f"allowed: {allowed}")
                    ok = False
                    break
                if sub[0].startswith("tables:"):
                    problems.append(f"--set {text}: there is no {here}[0] to set")
                    ok = False
                    break
                node[part] = {}
            typ = _SCHEMA.get(kinds[-1], {}).get(part, ("", False))[0]
            kinds.append(typ.split(":", 1)[1] if ":" in typ else "")
            node = node[part]
        if not ok:
            continue
        last = parts[-1]
        if isinstance(last, int):
            if isinstance(node, list) and -len(node) <= last < len(node):
                node[last] = value
            else:
                problems.append(f"--set {text}: no such index {last}")
                continue
        elif isinstance(node, dict):
            kind = kinds[-1]
            schema = _SCHEMA.get(kind)
            if schema is not None and last not in schema:
                close = difflib.get_close_matches(last, list(schema), n=1, cutoff=0.6)
                hint = f" (did you mean '{close[0]}'?)" if close else ""
                problems.append(f"--set {text}: unknown key '{last}'{hint}; allowed here: "
                                f"{', '.join(schema)}")
                continue
            node[last] = value
        else:
            problems.append(f"--set {text}: {_format_path(parts[:-1])} is not a table")
            continue
        origins[_format_path(parts)] = f"--set {text}"
    return origins, problems


# ---------------------------------------------------------------- load
def load_station(path: str | Path, overrides: list[str] | None = None) -> StationConfig:
    """Read, override, validate; raises StationConfigError listing every problem."""
    path = Path(path)
    name = str(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise StationConfigError([f"{name}: cannot read the station file: {exc.strerror}"]
                                 ) from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise StationConfigError([f"{name}: not UTF-8 text (byte {exc.start})"]) from None
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise StationConfigError([f"{name}: invalid TOML: {exc}"]) from None
    origins, problems = apply_overrides(raw, list(overrides or []))
    lines = key_lines(text)
    v = _Validator(name, lines, origins)
    v.problems.extend(problems)
    v.table("root", raw, "")
    if v.problems:
        raise StationConfigError(v.problems)
    cfg = _build(raw, path, text, v)
    if v.problems:
        raise StationConfigError(v.problems)
    return cfg


def _get(d: dict, key: str, default: Any) -> Any:
    value = d.get(key, default)
    return float(value) if isinstance(default, float) and _is_num(value) else value


def _build(raw: dict, path: Path, text: str, v: _Validator) -> StationConfig:
    st = raw["station"]
    rate = st["system_rate"]
    if rate <= 0:
        v.error("station.system_rate", f"must be a positive number of ticks per second, got {rate}")
    cfg = StationConfig(
        path=path,
        text=text,
        name=st["name"],
        system_rate=rate,
        description=st.get("description", ""),
        seed=st.get("seed", 0),
        calc_budget=st.get("calc_budget", 100_000),
        raw=raw,
    )
    if cfg.calc_budget < 1:
        v.error("station.calc_budget", "must be at least 1")
    names: dict[str, str] = {}
    for i, s in enumerate(raw.get("signals", [])):
        key = f"signals[{i}]"
        sig = SignalCfg(s["name"], s.get("dimension", "Unitless"), s.get("unit", ""),
                        _get(s, "min", -math.inf), _get(s, "max", math.inf),
                        _get(s, "value", 0.0))
        if not sig.name.strip():
            v.error(f"{key}.name", "a signal needs a name")
        if sig.name in names:
            v.error(f"{key}.name", f'signal "{sig.name}" is already defined at {names[sig.name]}')
        names[sig.name] = key
        if sig.min >= sig.max:
            v.error(f"{key}.max", f"fullscale max ({sig.max}) must be above min ({sig.min})")
        cfg.signals.append(sig)

    for i, c in enumerate(raw.get("channels", [])):
        key = f"channels[{i}]"
        modes = [ModeCfg(m["name"], m["feedback"], _get(m, "P", 0.0), _get(m, "I", 0.0),
                         _get(m, "D", 0.0), _get(m, "F", 0.0), _get(m, "lowpass", 0.0))
                 for m in c["modes"]]
        if not modes:
            v.error(f"{key}.modes", "a control channel needs at least one control mode")
            continue
        pol = c.get("polarity", "normal")
        if pol not in ("normal", "invert"):
            v.error(f"{key}.polarity", f'expected "normal" or "invert", got "{pol}"')
        mode = c.get("mode", modes[0].name)
        if mode not in [m.name for m in modes]:
            v.error(f"{key}.mode", f'no control mode "{mode}" (modes: '
                    f'{", ".join(m.name for m in modes)})')
        seen = set()
        for j, m in enumerate(modes):
            if m.name in seen:
                v.error(f"{key}.modes[{j}].name", f'control mode "{m.name}" is defined twice')
            seen.add(m.name)
            if m.lowpass < 0:
                v.error(f"{key}.modes[{j}].lowpass", "must not be negative")
        ch = ChannelCfg(c["name"], modes, c.get("output", f"{c['name']} Output"),
                        1 if pol == "normal" else -1, _get(c, "balance", 0.0), mode,
                        _get(c, "setpoint", 0.0), _command(c.get("command"), f"{key}.command",
                                                           path, v))
        if any(ch.name == other.name for other in cfg.channels):
            v.error(f"{key}.name", f'control channel "{ch.name}" is defined twice')
        cfg.channels.append(ch)

    for i, c in enumerate(raw.get("calculated", [])):
        key = f"calculated[{i}]"
        script = (path.parent / c["script"]).resolve()
        if not script.is_file():
            v.error(f"{key}.script", f'no such script "{c["script"]}" (looked for {script})')
        name = c.get("name", Path(c["script"]).stem)
        if any(name == other.name for other in cfg.calculated):
            v.error(f"{key}.name", f'calculated signal "{name}" is defined twice; give it a '
                    "distinct name")
        cfg.calculated.append(CalcCfg(name, script, dict(c.get("params", {})),
                                      dict(c.get("bind", {})), c.get("outputs"), key))

    for i, s in enumerate(raw.get("sensors", [])):
        key = f"sensors[{i}]"
        rng = tuple(float(x) for x in s["range"]) if "range" in s else None
        sensor = SensorCfg(s["signal"], s["input"], _get(s, "gain", 1.0), rng,
                           s.get("bits", 0), _get(s, "lsb", 0.0), _get(s, "noise", 0.0),
                           _get(s, "offset", 0.0), key)
        if rng is not None and rng[0] >= rng[1]:
            v.error(f"{key}.range", f"low ({rng[0]}) must be below high ({rng[1]})")
        if sensor.bits and not 1 <= sensor.bits <= 32:
            v.error(f"{key}.bits", "ADC bits must be between 1 and 32")
        if sensor.bits and sensor.lsb:
            v.error(f"{key}.lsb", "give either bits (with range) or lsb, not both")
        if sensor.lsb < 0 or sensor.noise < 0:
            v.error(key, "lsb and noise must not be negative")
        cfg.sensors.append(sensor)

    for i, lim in enumerate(raw.get("limits", [])):
        key = f"limits[{i}]"
        action = lim.get("action", "interlock")
        ua, la = lim.get("upper_action", action), lim.get("lower_action", action)
        for k in ("action", "upper_action", "lower_action"):  # each given value once
            if k in lim and lim[k] not in ACTIONS:
                v.error(f"{key}.{k}", f'unknown action "{lim[k]}"; actions: {", ".join(ACTIONS)}')
        up = float(lim["upper"]) if "upper" in lim else None
        lo = float(lim["lower"]) if "lower" in lim else None
        if up is None and lo is None:
            v.error(key, "a limit detector needs 'upper', 'lower' or both")
        if up is not None and lo is not None and lo >= up:
            v.error(f"{key}.upper", f"upper ({up}) must be above lower ({lo})")
        cfg.limits.append(LimitCfg(lim["signal"], up, lo, ua, la, lim.get("enabled", True), key))

    h = raw.get("hydraulics", {})
    cfg.hydraulics = HydraulicsCfg(h.get("startup", "off"), _get(h, "turn_on_time", 1.0),
                                   _get(h, "low_pressure", 0.3))
    if cfg.hydraulics.startup not in HSM_STATES:
        v.error("hydraulics.startup", f'expected "off", "low" or "high", got '
                f'"{cfg.hydraulics.startup}"')
    if cfg.hydraulics.turn_on_time < 0:
        v.error("hydraulics.turn_on_time", "must not be negative")
    if not 0 < cfg.hydraulics.low_pressure <= 1:
        v.error("hydraulics.low_pressure", "must be a fraction of rated pressure in (0, 1]")

    sp = raw.get("specimen", {})
    cfg.specimen = SpecimenCfg(sp.get("stiffness"), sp.get("damping"), sp.get("mass"),
                               list(sp.get("channels", [])))
    n = cfg.specimen.ndof
    for k in ("damping", "mass"):
        m = sp.get(k)
        if m is not None and cfg.specimen.stiffness is not None and len(m) != n:
            v.error(f"specimen.{k}", f"must be {n}x{n} like the stiffness")
    if cfg.specimen.stiffness is not None and len(cfg.specimen.channels) < n:
        v.error("specimen.channels", f"the {n}x{n} stiffness needs {n} control channels, "
                f"{len(cfg.specimen.channels)} listed")

    r = raw.get("record", {})
    cfg.record = RecordCfg(r.get("signals"), r.get("decimation", 1))
    if cfg.record.decimation < 1:
        v.error("record.decimation", "must be at least 1")

    for i, p in enumerate(raw.get("ports", [])):
        key = f"ports[{i}]"
        proto = p["protocol"].lower()
        if proto not in PROTOCOLS:
            v.error(f"{key}.protocol", f'unknown protocol "{p["protocol"]}"; protocols: '
                    f'{", ".join(PROTOCOLS)}')
        if not 0 <= p["port"] <= 65535:
            v.error(f"{key}.port", f"{p['port']} is not a TCP/UDP port number")
        dofs = [DofCfg(d["channel"], d["displacement"], d["force"],
                       _get(d, "length_factor", 1.0), _get(d, "force_factor", 1.0))
                for d in p.get("dofs", [])]
        for j, d in enumerate(dofs):
            if d.length_factor == 0 or d.force_factor == 0:
                v.error(f"{key}.dofs[{j}]", "scale factors must not be zero")
        port = PortCfg(proto, p["port"], p.get("bind", "127.0.0.1"), p.get("udp", False),
                       _get(p, "ramp_time", 0.01), dofs, key)
        if port.ramp_time < 0:
            v.error(f"{key}.ramp_time", "must not be negative")
        cfg.ports.append(port)

    con = raw.get("console", {})
    cfg.console = ConsoleCfg(con.get("tcp"), con.get("serial"), con.get("bind", "127.0.0.1"))
    return cfg


def _command(c: dict | None, key: str, station_path: Path, v: _Validator) -> CommandCfg:
    if c is None:
        return CommandCfg()
    cmd = CommandCfg(type=c["type"])
    if cmd.type not in COMMAND_TYPES:
        v.error(f"{key}.type", f'unknown command type "{cmd.type}"; types: '
                f'{", ".join(COMMAND_TYPES)}')
        return cmd
    cmd.target = _get(c, "target", 0.0)
    cmd.time = _get(c, "time", 0.0)
    cmd.shape = c.get("shape", "sine")
    cmd.amplitude = _get(c, "amplitude", 0.0)
    cmd.frequency = _get(c, "frequency", 0.0)
    cmd.cycles = _get(c, "cycles", 0.0)
    cmd.repeat = c.get("repeat", False)
    cmd.signal = c.get("signal", "")
    cmd.gain = _get(c, "gain", 1.0)
    if cmd.type == "cyclic":
        if cmd.shape not in WAVEFORMS:
            v.error(f"{key}.shape", f'unknown waveform "{cmd.shape}"; use sine, triangle or square')
        if cmd.frequency <= 0:
            v.error(f"{key}.frequency", "a cyclic command needs a positive frequency (Hz)")
    if cmd.type == "ramp" and cmd.time < 0:
        v.error(f"{key}.time", "must not be negative")
    if cmd.type == "external" and not cmd.signal:
        v.error(f"{key}.signal", "an external command needs the signal it follows")
    if cmd.type == "segments":
        # segments = [[level, duration], ...] from 0 at t = 0; or points = [[t, level], ...]
        if "segments" in c:
            t, pts = 0.0, [(0.0, 0.0)]
            for j, (level, duration) in enumerate(c["segments"]):
                if duration <= 0:
                    v.error(f"{key}.segments[{j}]", "a segment needs a positive duration")
                t += float(duration)
                pts.append((t, float(level)))
            cmd.points = pts
        elif "points" in c:
            cmd.points = [(float(a), float(b)) for a, b in c["points"]]
        else:
            v.error(key, "a segments command needs 'segments' or 'points'")
    if cmd.type == "profile":
        if "file" in c:
            cmd.points = _read_profile(station_path.parent / c["file"], f"{key}.file", v,
                                       _get(c, "scale", 1.0))
        elif "points" in c:
            cmd.points = [(float(a), float(b)) for a, b in c["points"]]
        else:
            v.error(key, "a profile command needs 'file' (CSV: time, value) or 'points'")
    if cmd.type in ("segments", "profile") and cmd.points:
        times = [p[0] for p in cmd.points]
        if any(b <= a for a, b in itertools.pairwise(times)):
            v.error(f"{key}.points", "times must increase")
    return cmd


def _read_profile(path: Path, key: str, v: _Validator, scale: float) -> list[tuple[float, float]]:
    import csv

    try:
        with path.open(newline="", encoding="utf-8") as fh:
            rows = [r for r in csv.reader(fh) if r and not r[0].lstrip().startswith("#")]
    except OSError as exc:
        v.error(key, f"cannot read profile {path}: {exc.strerror}")
        return []
    pts = []
    for lineno, row in enumerate(rows, start=1):
        try:
            pts.append((float(row[0]), float(row[1]) * scale))
        except (ValueError, IndexError):
            if lineno == 1:
                continue  # a header
            v.error(key, f"{path}:{lineno}: expected 'time, value' numbers")
            return []
    if not pts:
        v.error(key, f"profile {path} has no points")
    return pts
