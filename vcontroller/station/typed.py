"""The typed station: dataclasses made from a validated station file (docs/station-file.md).

``build_config`` turns the parsed, overridden and schema-checked dict into a
``StationConfig`` and checks what needs more than one key (a mode the channel does not have,
a range upside down, a profile that cannot be read).  Entries with ``dof = k`` belong to
specimen DOF k and are left out when the specimen has fewer DOFs (its stiffness is smaller),
so one file serves 1 to 6 DOFs; the signals of a left-out DOF stay (reading their value, so
a script bound to them still compiles) but are not recorded or listed.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vcontroller.station.ctick import DEFAULT_TICK, TICK_MODES
from vcontroller.station.layout import DEFAULT_OPERATION_BUDGET
from vcontroller.station.schema import (
    ACTIONS,
    COMMAND_TYPES,
    COMPENSATOR_TYPES,
    HSM_STATES,
    MODE_TYPES,
    PROTOCOLS,
    SPECIMEN_TYPES,
    WAVEFORMS,
    Validator,
    is_num,
)
from vcontroller.text import did_you_mean

MAX_DELAY = 60.0  # s: the longest delay a compensator or actuator.delay takes
MAX_WINDOW = 1 << 20  # ticks in the ats window

__all__ = [
    "ActuatorCfg",
    "CalcCfg",
    "ChannelCfg",
    "CommandCfg",
    "CompensatorCfg",
    "ConsoleCfg",
    "DofCfg",
    "HydraulicsCfg",
    "LimitCfg",
    "ModeCfg",
    "PlantLoad",
    "PortCfg",
    "RecordCfg",
    "SensorCfg",
    "SignalCfg",
    "SpecimenCfg",
    "StationConfig",
    "build_config",
]


# ---------------------------------------------------------------- typed configuration
@dataclass(slots=True)
class SignalCfg:
    name: str
    dimension: str = "Unitless"
    unit: str = ""
    min: float = -math.inf
    max: float = math.inf
    value: float = 0.0  # initial (and constant, when nothing produces the signal)
    private: bool = False  # of a DOF the specimen does not have: not recorded or listed


@dataclass(slots=True)
class ModeCfg:
    name: str
    feedback: str
    P: float = 0.0
    I: float = 0.0
    D: float = 0.0
    F: float = 0.0
    lowpass: float = 0.0  # forward-loop filter corner, Hz; 0 = off
    type: str = "closed loop"  # or "open loop": Output = gain x command, no PIDF
    gain: float = 0.0  # open loop: V per unit of command

    @property
    def open_loop(self) -> bool:
        return self.type == "open loop"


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
class PlantLoad:
    """A plant calculation that carries a carried DOF's specimen stiffness ``ks`` in its own
    step (calcs/plant/actuator.calc): an adapter specimen loads it through ``offset``, its
    "Specimen Force" input, so that it feels the adapter's force plus ``ks`` times the
    displacement (``displacement``, its output) since the last exchange
    (docs/methods/fe-adapter.md)."""

    dof: int  # index into SpecimenCfg.dofs
    offset: str  # the signal on its "Specimen Force" input
    ks: float
    displacement: str


@dataclass(slots=True)
class SpecimenCfg:
    stiffness: list[list[float]] | None = None
    damping: list[list[float]] | None = None
    mass: list[list[float]] | None = None
    channels: list[str] = field(default_factory=list)
    # type "adapter": an OpenSees adapter element holds the specimen (docs/methods/fe-adapter.md)
    type: str = "calculated"
    host: str = ""
    port: int = 0
    dofs: list[int] = field(default_factory=list)  # 1-based, in the adapter element's order
    penalty: float | None = None
    timeout: float = 5.0
    connect_timeout: float = 10.0
    displacements: list[str] = field(default_factory=list)  # filled in by the build if empty
    forces: list[str] = field(default_factory=list)
    # filled in by the build: the plant calculations the adapter's forces load (signals.py)
    plant_loads: list[PlantLoad] = field(default_factory=list)

    @property
    def ndof(self) -> int:
        return len(self.stiffness) if self.stiffness else len(self.channels)

    @property
    def adapter(self) -> bool:
        return self.type == "adapter"

    @property
    def address(self) -> str:
        return f"{self.host}:{self.port}"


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
    command: str = "ramp"  # or "predictor-corrector" (vcontroller.ports.predictor)
    substeps: int | None = None  # ticks per model step of a predictor-corrector port


@dataclass(slots=True)
class ConsoleCfg:
    tcp: int | None = None
    serial: str | None = None
    bind: str = "127.0.0.1"


@dataclass(slots=True)
class CompensatorCfg:
    """The [compensator] table (docs/compensation.md); ``alpha``/``alpha_max`` resolved."""

    type: str = "none"
    delay: float = 0.0
    order: int = 3
    alpha: float = 1.0
    adaptive: bool = False
    kp: float = 0.0
    ki: float = 0.0
    alpha_min: float = 1.0
    alpha_max: float = 1.0
    a: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    window: float = 1.0
    update: int = 16
    threshold: float = 0.254
    gain: float = 0.0
    gains: tuple[float, ...] = ()  # force-rate: per port DOF, in port order (empty: gain)
    cutoff: float = 20.0

    @property
    def active(self) -> bool:
        return self.type != "none"


@dataclass(slots=True)
class ActuatorCfg:
    delay: float = 0.0  # s, read by plant scripts as "@actuator.delay"


@dataclass(slots=True)
class StationConfig:
    path: Path
    text: str
    name: str
    system_rate: int
    description: str = ""
    seed: int = 0
    calc_budget: int = DEFAULT_OPERATION_BUDGET
    tick: str = DEFAULT_TICK  # tick engine (docs/running.md, "Compiled tick")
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
    compensator: CompensatorCfg = field(default_factory=CompensatorCfg)
    actuator: ActuatorCfg = field(default_factory=ActuatorCfg)
    raw: dict = field(default_factory=dict)

    def compensated_channels(self) -> list[str]:
        """The control channels a hybrid port drives, in port order (each once)."""
        return list(dict.fromkeys(d.channel for p in self.ports for d in p.dofs))


def _get(d: dict, key: str, default: Any) -> Any:
    value = d.get(key, default)
    return float(value) if isinstance(default, float) and is_num(value) else value


def build_config(raw: dict, path: Path, text: str, v: Validator) -> StationConfig:
    """The typed station of a validated dict; problems go to ``v``."""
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
        calc_budget=st.get("calc_budget", DEFAULT_OPERATION_BUDGET),
        tick=st.get("tick", DEFAULT_TICK),
        raw=raw,
    )
    if cfg.calc_budget < 1:
        v.error("station.calc_budget", "must be at least 1")
    if cfg.tick not in TICK_MODES:
        choices = ", ".join(f'"{m}"' for m in TICK_MODES)
        v.error("station.tick", f'expected one of {choices}, got "{cfg.tick}"')
    ndof = _specimen_dofs(raw.get("specimen", {}))
    names: dict[str, str] = {}
    for i, s in enumerate(raw.get("signals", [])):
        key = f"signals[{i}]"
        sig = SignalCfg(s["name"], s.get("dimension", "Unitless"), s.get("unit", ""),
                        _get(s, "min", -math.inf), _get(s, "max", math.inf),
                        _get(s, "value", 0.0), _left_out(s, key, ndof, v))
        if not sig.name.strip():
            v.error(f"{key}.name", "a signal needs a name")
        if sig.name in names:
            v.error(f"{key}.name", f'signal "{sig.name}" is already defined at {names[sig.name]}')
        names[sig.name] = key
        if sig.min >= sig.max:
            v.error(f"{key}.max", f"fullscale max ({sig.max}) must be above min ({sig.min})")
        cfg.signals.append(sig)

    left_out: set[str] = set()  # control channels of DOFs the specimen does not have
    for i, c in enumerate(raw.get("channels", [])):
        key = f"channels[{i}]"
        if _left_out(c, key, ndof, v):
            left_out.add(c["name"])
            continue
        modes = [ModeCfg(m["name"], m["feedback"], _get(m, "P", 0.0), _get(m, "I", 0.0),
                         _get(m, "D", 0.0), _get(m, "F", 0.0), _get(m, "lowpass", 0.0),
                         m.get("type", "closed loop"), _get(m, "gain", 0.0))
                 for m in c["modes"]]
        for j, (m, given) in enumerate(zip(modes, c["modes"], strict=True)):
            _check_mode(m, given, f"{key}.modes[{j}]", v)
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
        if _left_out(c, key, ndof, v):
            continue
        script = path.parent / c["script"]
        try:
            script = script.resolve()
            found = script.is_file()
        except (OSError, ValueError) as exc:  # a path the system refuses (too long, ...)
            v.error(f"{key}.script", f"cannot use the script path: "
                    f"{getattr(exc, 'strerror', None) or exc}")
            found = True  # reported
        if not found:
            v.error(f"{key}.script", f'no such script "{c["script"]}" (looked for {script})')
        name = c.get("name", Path(c["script"]).stem)
        if any(name == other.name for other in cfg.calculated):
            v.error(f"{key}.name", f'calculated signal "{name}" is defined twice; give it a '
                    "distinct name")
        cfg.calculated.append(CalcCfg(name, script, dict(c.get("params", {})),
                                      dict(c.get("bind", {})), c.get("outputs"), key))

    for i, s in enumerate(raw.get("sensors", [])):
        key = f"sensors[{i}]"
        if _left_out(s, key, ndof, v):
            continue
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
        if _left_out(lim, key, ndof, v):
            continue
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
                               [c for c in sp.get("channels", []) if c not in left_out])
    n = cfg.specimen.ndof
    for k in ("damping", "mass"):
        m = sp.get(k)
        if m is not None and cfg.specimen.stiffness is not None and len(m) != n:
            v.error(f"specimen.{k}", f"must be {n}x{n} like the stiffness")
    if cfg.specimen.stiffness is not None and len(cfg.specimen.channels) < n:
        v.error("specimen.channels", f"the {n}x{n} stiffness needs {n} control channels, "
                f"{len(cfg.specimen.channels)} listed")

    if any(k in sp for k in ("type", "address", "dofs", "penalty", "displacements", "forces")):
        _adapter_specimen(cfg.specimen, sp, v)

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
                       _model_factor(d, "length", f"{key}.dofs[{j}]", v),
                       _model_factor(d, "force", f"{key}.dofs[{j}]", v))
                for j, d in enumerate(p.get("dofs", [])) if d["channel"] not in left_out]
        for j, d in enumerate(dofs):
            if d.length_factor == 0 or d.force_factor == 0:
                v.error(f"{key}.dofs[{j}]", "scale factors must not be zero")
        port = PortCfg(proto, p["port"], p.get("bind", "127.0.0.1"), p.get("udp", False),
                       _get(p, "ramp_time", 0.01), dofs, key)
        if port.ramp_time < 0:
            v.error(f"{key}.ramp_time", "must not be negative")
        port.command, port.substeps = p.get("command", "ramp"), p.get("substeps")
        if port.command not in ("ramp", "predictor-corrector"):
            v.error(f"{key}.command", f'must be "ramp" or "predictor-corrector", not '
                    f'"{port.command}"')
        if port.substeps is not None and port.substeps < 10:
            v.error(f"{key}.substeps", "must be at least 10 (ticks per model step)")
        cfg.ports.append(port)

    con = raw.get("console", {})
    cfg.console = ConsoleCfg(con.get("tcp"), con.get("serial"), con.get("bind", "127.0.0.1"))
    cfg.compensator = _compensator(raw.get("compensator", {}), rate, v)
    if cfg.compensator.active and not cfg.compensated_channels():
        v.error("compensator.type", "a compensator acts on the control channels a hybrid "
                "port drives, and no [[ports.dofs]] names one")
    n_dofs = len(cfg.compensated_channels())
    if cfg.compensator.gains and len(cfg.compensator.gains) != n_dofs:
        v.error("compensator.gains", f"one gain per port DOF ({n_dofs}: "
                + ", ".join(cfg.compensated_channels()) + f"), got {len(cfg.compensator.gains)}")
    cfg.actuator = _actuator(raw, rate, v)
    _friction(raw, v)
    return cfg


def _check_mode(m: ModeCfg, given: dict, key: str, v: Validator) -> None:
    """An open-loop mode has a gain and no PIDF; a closed-loop mode no open-loop gain."""
    if m.type not in MODE_TYPES:
        hint = did_you_mean(m.type, MODE_TYPES, quote='"')
        v.error(f"{key}.type", f'unknown control mode type "{m.type}"'
                + (f" ({hint})" if hint else "") + '; types: "closed loop", "open loop"')
        return
    if m.open_loop:
        if "gain" not in given:
            v.error(key, 'an "open loop" mode needs a gain (V per unit of command)')
        for k in ("P", "I", "D", "F", "lowpass"):
            if k in given:
                v.error(f"{key}.{k}", 'an "open loop" mode has no PIDF: give only its gain')
    elif "gain" in given:
        v.error(f"{key}.gain", 'only an "open loop" mode has a gain (set type = "open loop")')


def _compensator(c: dict, rate: int, v: Validator) -> CompensatorCfg:
    """The typed [compensator]; every value out of its range is reported with its key."""
    k = "compensator"
    comp = CompensatorCfg(type=c.get("type", "none"))
    if comp.type not in COMPENSATOR_TYPES:
        hint = did_you_mean(comp.type, COMPENSATOR_TYPES, quote='"')
        v.error(f"{k}.type", f'unknown compensator type "{comp.type}"'
                + (f" ({hint})" if hint else "") + f"; types: {', '.join(COMPENSATOR_TYPES)}")
    comp.delay = _get(c, "delay", 0.0)
    if comp.delay < 0:
        v.error(f"{k}.delay", f"must not be negative, got {comp.delay:g} s")
    elif comp.delay > MAX_DELAY:
        v.error(f"{k}.delay", f"at most {MAX_DELAY:g} s, got {comp.delay:g} s")
    comp.order = c.get("order", 3)
    if not 1 <= comp.order <= 3:
        v.error(f"{k}.order", f"the polynomial order is 1, 2 or 3, got {comp.order}")
    ticks = max(comp.delay, 0.0) * rate if rate > 0 else 0.0
    comp.alpha = _get(c, "alpha", 1.0 + ticks)
    if not comp.alpha >= 1.0:
        v.error(f"{k}.alpha", f"must be at least 1 (1: no compensation), got {comp.alpha:g}")
    comp.adaptive = c.get("adaptive", False)
    comp.kp, comp.ki = _get(c, "kp", 0.0), _get(c, "ki", 0.0)
    comp.alpha_min = _get(c, "alpha_min", 1.0)
    comp.alpha_max = _get(c, "alpha_max", 1.0 + 0.1 * rate)
    if comp.alpha_min < 1.0:
        v.error(f"{k}.alpha_min", f"must be at least 1, got {comp.alpha_min:g}")
    if comp.alpha_max < comp.alpha_min:
        v.error(f"{k}.alpha_max", f"must be at least alpha_min ({comp.alpha_min:g}), got "
                f"{comp.alpha_max:g}")
    elif comp.adaptive and not comp.alpha_min <= comp.alpha <= comp.alpha_max:
        v.error(f"{k}.alpha", f"{comp.alpha:g} is outside [alpha_min, alpha_max] = "
                f"[{comp.alpha_min:g}, {comp.alpha_max:g}]")
    comp.a = tuple(_get(c, f"a{j}", 1.0 if j == 0 else 0.0) for j in range(4))
    comp.window = _get(c, "window", 1.0)
    comp.update = c.get("update", 16)
    if rate > 0 and not 8 <= comp.window * rate <= MAX_WINDOW:
        v.error(f"{k}.window", f"must span 8 to {MAX_WINDOW} ticks, got {comp.window:g} s")
    if comp.update < 1:
        v.error(f"{k}.update", f"must be at least 1 tick, got {comp.update}")
    comp.threshold = _get(c, "threshold", 0.254)
    if comp.threshold < 0:
        v.error(f"{k}.threshold", "must not be negative")
    comp.gain = _get(c, "gain", 0.0)
    gains = c.get("gains", [])
    comp.gains = (tuple(float(g) for g in gains) if isinstance(gains, list)
                  and all(is_num(g) for g in gains) else ())
    if comp.gains and "gain" in c:
        v.error(f"{k}.gains", "give either gain (every port DOF) or gains (one per port DOF)")
    comp.cutoff = _get(c, "cutoff", 20.0)
    if comp.cutoff < 0:
        v.error(f"{k}.cutoff", "must not be negative (0: no filter)")
    elif rate > 0 and comp.cutoff >= rate / 2:
        v.error(f"{k}.cutoff", f"must be below the Nyquist frequency ({rate / 2:g} Hz)")
    return comp


def _actuator(raw: dict, rate: int, v: Validator) -> ActuatorCfg:
    """[actuator] delay: checked, and refused where no plant script reads it."""
    a = raw.get("actuator", {})
    act = ActuatorCfg(_get(a, "delay", 0.0))
    if act.delay < 0:
        v.error("actuator.delay", f"must not be negative, got {act.delay:g} s")
    elif act.delay > MAX_DELAY:
        v.error("actuator.delay", f"at most {MAX_DELAY:g} s, got {act.delay:g} s")
    if "delay" in a:
        read = any(isinstance(x, str) and x.split(":")[0] == "@actuator.delay"
                   for c in raw.get("calculated", []) for x in c.get("params", {}).values())
        if not read:
            v.error("actuator.delay", 'no calculation of this station reads it (a plant '
                    'script takes it as a parameter = "@actuator.delay", as stations/'
                    "ideal.toml does)")
    return act


def _friction(raw: dict, v: Validator) -> None:
    """[friction] level: a scale >= 0, refused where no plant script reads it."""
    f = raw.get("friction", {})
    if "level" not in f:
        return
    level = f["level"]
    if is_num(level) and not 0.0 <= level <= 1e6:
        v.error("friction.level", f"must be a scale from 0 (no friction) up, got {level:g}")
    read = any(isinstance(x, str) and x.split(":")[0] == "@friction.level"
               for c in raw.get("calculated", []) for x in c.get("params", {}).values())
    if not read:
        v.error("friction.level", 'no calculation of this station reads it (a plant script '
                'takes it as a parameter = "@friction.level", as stations/mast-6dof.toml does)')


_MODEL_DIMENSIONS = {"length": ("Length", "Angle"), "force": ("Force", "Torque")}


def _model_factor(d: dict, what: str, key: str, v: Validator) -> float:
    """Station units per model unit of a port DOF: ``WHAT_factor``, or from ``WHAT_unit``."""
    unit = d.get(f"{what}_unit")
    if unit is None:
        return _get(d, f"{what}_factor", 1.0)
    if f"{what}_factor" in d:
        v.error(f"{key}.{what}_unit", f"give {what}_unit or {what}_factor, not both")
        return 1.0
    from vcontroller import units

    for dimension in _MODEL_DIMENSIONS[what]:
        try:
            return units.factor(dimension, unit)
        except units.UnitError:
            continue
    dims = " or ".join(_MODEL_DIMENSIONS[what])
    v.error(f"{key}.{what}_unit", f'"{unit}" is not a unit of {dims} (units: '
            f'{", ".join(units.units(_MODEL_DIMENSIONS[what][0]))}, ...)')
    return 1.0


def _adapter_specimen(spec: SpecimenCfg, sp: dict, v: Validator) -> None:
    """The [specimen] keys of an adapter specimen (docs/methods/fe-adapter.md), checked."""
    spec.type = sp.get("type", "calculated")
    if spec.type not in SPECIMEN_TYPES:
        v.error("specimen.type", f'unknown specimen type "{spec.type}"; types: '
                + ", ".join(SPECIMEN_TYPES))
        return
    if not spec.adapter:
        extra = [k for k in ("address", "dofs", "penalty", "displacements", "forces") if k in sp]
        if extra:
                v.error(f"specimen.{extra[0]}", 'is for specimen.type = "adapter" only')
        return
    n = spec.ndof
    if n < 1:
        v.error("specimen.type", "an adapter specimen needs the specimen's DOFs: give "
                "specimen.stiffness or specimen.channels")
        return
    address = sp.get("address")
    if address is None:
        v.error("specimen.address", 'an adapter specimen needs address = "HOST:PORT" (the '
                "adapter element's host and ipPort)")
    else:
        host, sep, port = address.rpartition(":")
        if not sep or not host or not port.isdigit() or not 1 <= int(port) <= 65535:
            v.error("specimen.address", f'expected "HOST:PORT" with a port 1-65535, got '
                    f'"{address}"')
        else:
            spec.host, spec.port = host.strip("[]"), int(port)
    spec.dofs = list(sp.get("dofs", range(1, n + 1)))
    if not spec.dofs:
        v.error("specimen.dofs", "an adapter carries at least one DOF")
    for i, d in enumerate(spec.dofs):
        if not 1 <= d <= n:
            v.error(f"specimen.dofs[{i}]", f"a specimen DOF is 1 to {n}, got {d}")
    if len(set(spec.dofs)) != len(spec.dofs):
        v.error("specimen.dofs", f"lists a DOF twice: {spec.dofs}")
    penalty = sp.get("penalty")
    if penalty is not None:
        if penalty <= 0:
            v.error("specimen.penalty", f"must be a positive stiffness, got {penalty:g}")
        spec.penalty = float(penalty)
    for k in ("timeout", "connect_timeout"):
        t = _get(sp, k, getattr(spec, k))
        if not 0 < t <= 3600:
            v.error(f"specimen.{k}", f"must be more than 0 s and at most 3600 s, got {t:g}")
        setattr(spec, k, float(t))
    for k in ("displacements", "forces"):
        names = sp.get(k)
        if names is not None:
            if len(names) != len(spec.dofs):
                v.error(f"specimen.{k}", f"needs one signal per carried DOF ({len(spec.dofs)}), "
                        f"{len(names)} listed")
            setattr(spec, k, list(names))


def _specimen_dofs(sp: dict) -> int | None:
    """The specimen's DOFs: its stiffness's size, else its channels; None without either."""
    if sp.get("stiffness"):
        return len(sp["stiffness"])
    if sp.get("channels"):
        return len(sp["channels"])
    return None


def _left_out(entry: dict, key: str, ndof: int | None, v: Validator) -> bool:
    """True when the entry belongs to a specimen DOF the specimen does not have."""
    dof = entry.get("dof")
    if dof is None:
        return False
    if not 1 <= dof <= 6:
        v.error(f"{key}.dof", f"a specimen DOF is 1 to 6, got {dof}")
        return False
    if ndof is None:
        v.error(f"{key}.dof", "belongs to a specimen DOF, but there is no [specimen] "
                "stiffness or channels")
        return False
    return dof > ndof


def _command(c: dict | None, key: str, station_path: Path, v: Validator) -> CommandCfg:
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


def _read_profile(path: Path, key: str, v: Validator, scale: float) -> list[tuple[float, float]]:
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
