"""Build a station: compile its calculations and generate the one function that runs its ticks.

The tick runs in a fixed order (issue 3, §2): command -> PIDF per control channel on the active
mode's feedback -> valve Output -> calculated signals and sensor conditioners in dependency
order -> clipping to fullscale -> INVALID active feedback -> limit detectors and actions ->
recording.  Everything a tick touches is a local variable of the generated ``_run`` function;
between calls the locals live in a flat state list ``S`` that the runtime reads and writes by
name.  So a port or the console changes a setpoint or requests hydraulics by writing ``S``
between ticks, and the next tick sees it: nothing but plain float arithmetic runs per tick.

Safety: as for calculations, no text from a station file reaches the generated source except
as a validated identifier chosen here or a literal value printed from a parsed number.
"""

from __future__ import annotations

import math
import re
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vcontroller.calc import CalcResult, compile_source, read_script
from vcontroller.calc.compiler import BUILTIN_SIGNALS, CalcUnit
from vcontroller.calc.diagnostics import DiagnosticBag
from vcontroller.calc.runtime import NoiseSource, helper_namespace
from vcontroller.station.config import ChannelCfg, StationConfig

# station signals every station has (the 793's names)
STATION_SIGNALS = ("Time", "System Tick Count", "HSM On", "HSM High", "HSM Pressure",
                   "Interlock", "Run/Stop", "Hold")
RUN, HOLD, STOP = 1, 2, 0
SRC_HOLD, SRC_RAMP, SRC_CYCLIC, SRC_TABLE, SRC_EXTERNAL = 0, 1, 2, 3, 4
WAVE = {"sine": 0, "triangle": 1, "square": 2}
# event kinds reported by a tick
EV_FAULT, EV_LIMIT, EV_INVALID, EV_HSM = 1, 2, 3, 4


class StationBuildError(Exception):
    def __init__(self, problems: list[str], rendered: str = "", bags=None):
        self.problems = problems
        self.rendered = rendered
        self.bags = list(bags or [])
        super().__init__(rendered or "\n".join(problems))


@dataclass(slots=True)
class Signal:
    name: str
    ident: str
    dimension: str = "Unitless"
    unit: str = ""
    min: float = -math.inf
    max: float = math.inf
    value: float = 0.0
    producer: str = ""  # "station", "channel <name>", "sensor <i>", "calc <name>", "" = constant
    private: bool = False  # a constant bound into one calculation


@dataclass(slots=True)
class UnitInfo:
    index: int
    name: str
    key: str
    result: CalcResult
    reads: list[str]  # station signal names
    writes: list[str]
    prefix: str


@dataclass(slots=True)
class ChannelInfo:
    index: int
    cfg: ChannelCfg
    prefix: str
    mode_feedback: list[str]  # signal name per mode


@dataclass
class StationProgram:
    """A built station: generated source, state layout, and the metadata the runtime needs."""

    cfg: StationConfig
    signals: dict[str, Signal]
    units: list[UnitInfo]
    channels: list[ChannelInfo]
    order: list[tuple[str, int]]  # ("sensor"|"calc", index) in tick order
    layout: list[str]  # identifier of S[i]
    initial: list[Any]
    source: str
    namespace: dict[str, Any]
    recorded: list[str]
    warnings: list[str] = field(default_factory=list)
    bags: list[DiagnosticBag] = field(default_factory=list)

    def index(self) -> dict[str, int]:
        return {name: i for i, name in enumerate(self.layout)}

    def make_function(self):
        code = compile(self.source, f"<station {self.cfg.name}>", "exec")
        ns = dict(self.namespace)
        exec(code, ns)  # generated from the parsed station and syntax trees only
        return ns["_run"]


# a name rebound by an assignment (`x = ...`, `x += ...`, `a = b = ...`; not `==`, `<=`, `:=`)
_ASSIGNED = re.compile(r"\b([A-Za-z_]\w*)\s*(?:[-+*/%]|<<|>>)?=(?!=)")


def _lit(v: float | int | bool) -> str:
    if isinstance(v, bool):
        return "True" if v else "False"
    if isinstance(v, int):
        return str(v) if v >= 0 else f"({v})"
    v = float(v)
    if v != v:
        return "_nan"
    if v in (math.inf, -math.inf):
        return "_inf" if v > 0 else "(-_inf)"
    return repr(v) if math.copysign(1.0, v) > 0 else f"({v!r})"


def resolve_reference(cfg: StationConfig, ref: str) -> float | tuple[float, ...]:
    """A parameter value ``"@specimen.stiffness"``: a number or a flattened (row-major) array.

    ``"@specimen.stiffness:6x6"`` pads a matrix to 6x6 (for scripts written for six DOFs);
    ``"@specimen.ndof"`` is the number of specimen DOFs.
    """
    from vcontroller.station.config import _parse_path

    text = ref[1:]
    pad = 0
    if ":" in text:
        text, spec = text.split(":", 1)
        if spec not in ("6x6",):
            raise KeyError(f"unknown reference modifier ':{spec}' (use ':6x6')")
        pad = 6
    if text == "specimen.ndof":
        return float(cfg.specimen.ndof)
    node: Any = cfg.raw
    for part in _parse_path(text):
        if isinstance(part, int):
            if not isinstance(node, list) or not -len(node) <= part < len(node):
                raise KeyError(f"no {ref} in the station file")
            node = node[part]
        else:
            if not isinstance(node, dict) or part not in node:
                raise KeyError(f"no {text} in the station file")
            node = node[part]
    if isinstance(node, bool) or not isinstance(node, int | float | list):
        raise KeyError(f"{ref} is not a number or an array of numbers")
    if isinstance(node, list):
        rows = node if all(isinstance(r, list) for r in node) else [node]
        if pad:
            if len(rows) > pad or any(len(r) > pad for r in rows):
                raise KeyError(f"{ref}: the matrix is larger than {pad}x{pad}")
            rows = [list(r) + [0.0] * (pad - len(r)) for r in rows]
            rows += [[0.0] * pad for _ in range(pad - len(rows))]
        return tuple(float(x) for r in rows for x in r)
    return float(node)


class _Builder:
    def __init__(self, cfg: StationConfig):
        self.cfg = cfg
        self.problems: list[str] = []
        self.bags: list[DiagnosticBag] = []
        self.signals: dict[str, Signal] = {}
        self.state: list[tuple[str, Any]] = []
        self.ns: dict[str, Any] = dict(helper_namespace())
        self.lines: list[str] = []

    # ----- signals
    def add_signal(self, name: str, producer: str, key: str = "", **meta) -> Signal:
        sig = self.signals.get(name)
        if sig is None:
            sig = Signal(name, f"g{len(self.signals)}", **meta)
            self.signals[name] = sig
        if producer:
            if sig.producer and sig.producer != producer:
                where = self.where(key) if key else str(self.cfg.path)
                self.problems.append(f'{where}: signal "{name}" is produced by both '
                                     f"{sig.producer} and {producer}")
            sig.producer = producer
        return sig

    def state_var(self, ident: str, value: Any) -> str:
        self.state.append((ident, value))
        return ident

    # ----- build steps
    def build(self) -> StationProgram:
        cfg = self.cfg
        for name in STATION_SIGNALS:
            dims = {"Time": ("Time", "s"), "System Tick Count": ("Unitless", "")}
            d, u = dims.get(name, ("Unitless", ""))
            self.add_signal(name, "station", dimension=d, unit=u,
                            value=1.0 if name == "Run/Stop" else 0.0)
        for s in cfg.signals:
            sig = self.add_signal(s.name, "")
            sig.dimension, sig.unit, sig.min, sig.max, sig.value, sig.private = (
                s.dimension, s.unit, s.min, s.max, s.value, s.private)
        self.channels = []
        for i, ch in enumerate(cfg.channels):
            fb0 = self.signals.get(ch.modes[0].feedback)
            meta = {}
            if fb0 is not None:
                meta = {"dimension": fb0.dimension, "unit": fb0.unit}
            for name, extra in ((ch.command_signal, meta), (ch.error_signal, meta),
                                (ch.output, {"dimension": "Voltage", "unit": "V",
                                             "min": -10.0, "max": 10.0})):
                existed = name in self.signals
                sig = self.add_signal(name, f"control channel \"{ch.name}\"",
                                      f"channels[{i}].name")
                if not existed:
                    for k, val in extra.items():
                        setattr(sig, k, val)
            self.channels.append(ChannelInfo(i, ch, f"c{i}_", [m.feedback for m in ch.modes]))
        for s in cfg.sensors:
            existed = s.signal in self.signals
            sig = self.add_signal(s.signal, f"sensor {s.key}", f"{s.key}.signal")
            if not existed and s.range is not None:
                sig.min, sig.max = s.range
        self.units = self.compile_units()
        # every signal referenced must exist by now
        for ch in self.channels:
            for j, fb in enumerate(ch.mode_feedback):
                if fb not in self.signals:
                    self.problems.append(
                        f'{self.where(f"channels[{ch.index}].modes[{j}].feedback")}: no signal '
                        f'"{fb}"{self.hint(fb)}')
            if ch.cfg.command.type == "external" and ch.cfg.command.signal not in self.signals:
                self.problems.append(f'{self.where(f"channels[{ch.index}].command.signal")}: no '
                                     f'signal "{ch.cfg.command.signal}"')
        for s in cfg.sensors:
            if s.input not in self.signals:
                self.problems.append(f'{self.where(f"{s.key}.input")}: no signal "{s.input}"'
                                     f"{self.hint(s.input)}")
        for lim in cfg.limits:
            if lim.signal not in self.signals:
                self.problems.append(f'{self.where(f"{lim.key}.signal")}: no signal "{lim.signal}"'
                                     f"{self.hint(lim.signal)}")
        sp = cfg.specimen
        for j, name in enumerate(sp.channels):
            if name not in [c.name for c in cfg.channels]:
                self.problems.append(f'{self.where(f"specimen.channels[{j}]")}: no control '
                                     f'channel "{name}"{self.channel_hint(name)}')
        for p in cfg.ports:
            for j, d in enumerate(p.dofs):
                if d.channel not in [c.name for c in cfg.channels]:
                    self.problems.append(f'{self.where(f"{p.key}.dofs[{j}].channel")}: no '
                                         f'control channel "{d.channel}"'
                                         f"{self.channel_hint(d.channel)}")
                for k in ("displacement", "force"):
                    sig = getattr(d, k)
                    if sig not in self.signals:
                        self.problems.append(f'{self.where(f"{p.key}.dofs[{j}].{k}")}: no signal '
                                             f'"{sig}"{self.hint(sig)}')
        recorded = self.recorded_signals()
        if self.problems:
            raise StationBuildError(self.problems, self.render_bags(), self.bags)
        order = self.dependency_order()
        source = self.generate(order, recorded)
        if self.problems:  # found while generating (sensor ranges, offsets)
            raise StationBuildError(self.problems, self.render_bags(), self.bags)
        layout = [ident for ident, _ in self.state]
        initial = [value for _, value in self.state]
        return StationProgram(cfg, self.signals, self.units, self.channels, order, layout,
                              initial, source, self.ns, recorded, bags=self.bags)

    def where(self, key: str) -> str:
        """``file:line: key`` for a dotted key of the station file."""
        from vcontroller.station.toml_lines import key_lines, line_of

        if not hasattr(self, "_lines"):
            self._lines = key_lines(self.cfg.text)
        line = line_of(self._lines, key.split(".bind.")[0] + (".bind" if ".bind." in key
                                                                 else ""))
        return f"{self.cfg.path}:{line}: {key}" if line else f"{self.cfg.path}: {key}"

    def hint(self, name: str, options=None) -> str:
        import difflib

        pool = list(self.signals) if options is None else list(options)
        same_letters = [p for p in pool if p.lower() == name.lower()]  # names are case-sensitive
        close = same_letters or difflib.get_close_matches(name, pool, n=1, cutoff=0.6)
        return f' (did you mean "{close[0]}"?)' if close else ""

    def channel_hint(self, name: str) -> str:
        return self.hint(name, [c.name for c in self.cfg.channels])

    def render_bags(self) -> str:
        return "\n".join(b.render() for b in self.bags if b.items)

    def recorded_signals(self) -> list[str]:
        rec = self.cfg.record.signals
        if rec is None:
            return [n for n, s in self.signals.items() if n != "Time" and not s.private]
        missing = [n for n in rec if n not in self.signals]
        for n in missing[:10]:  # suggestions cost a scan of every signal: a few, then a count
            self.problems.append(f'{self.where("record.signals")}: no signal "{n}"'
                                 f"{self.hint(n)}")
        if len(missing) > 10:
            self.problems.append(f'{self.where("record.signals")}: and {len(missing) - 10} '
                                 "more names that are not signals")
        return [n for n in rec if n in self.signals and n != "Time"]

    # ----- calculations
    def compile_units(self) -> list[UnitInfo]:
        cfg = self.cfg
        units: list[UnitInfo] = []
        texts: list[str | None] = []
        for c in cfg.calculated:
            text, bag = read_script(c.script)
            texts.append(text)
            if text is None:
                self.bags.append(bag)
                self.problems.append(f"{self.where(f'{c.key}.script')}: {c.script} cannot be read")
        # pass 1: what does each script write? (any name allowed)
        writes_by_unit: list[list[str]] = []
        docs_by_unit: list[list] = []
        params_by_unit: list[dict] = []
        for j, c in enumerate(cfg.calculated):
            params: dict[str, Any] = {}
            for k, v in c.params.items():
                if isinstance(v, str):
                    try:
                        params[k] = resolve_reference(cfg, v)
                    except KeyError as exc:
                        self.problems.append(f"{self.where(f'{c.key}.params.{k}')}: {exc.args[0]}")
                else:
                    params[k] = tuple(float(x) for x in v) if isinstance(v, list) else float(v)
            params_by_unit.append(params)
            if texts[j] is None:
                writes_by_unit.append([])
                docs_by_unit.append([])
                continue
            first = compile_source(texts[j], str(c.script), params=params,
                                   rate=cfg.system_rate, prefix=f"u{j}_")
            writes_by_unit.append(list(first.unit.writes) if first.unit else [])
            docs_by_unit.append([d for d in first.pragmas.signals if d.direction == "output"])
            if first.unit is None:
                self.bags.append(first.bag)
                self.problems.append(f"{self.where(f'{c.key}')}: {c.script.name} has errors")
                texts[j] = None  # reported once; pass 2 would report the same again
        # station names of every calc output, so each script can see the others' signals
        for j, c in enumerate(cfg.calculated):
            docs = {d.name: d for d in docs_by_unit[j]}
            for w in writes_by_unit[j]:
                station_name = c.bind.get(w, w)
                if not isinstance(station_name, str):
                    self.problems.append(f'{self.where(c.key + ".bind." + w)}: the script writes '
                                         "this signal, so it must be bound to a signal name")
                    continue
                if c.outputs is not None and station_name not in c.outputs:
                    continue  # reported by the compiler in pass 2
                existed = station_name in self.signals
                sig = self.add_signal(station_name, f'calculated signal "{c.name}"',
                                      f"{c.key}.script")
                doc = docs.get(w)
                if not existed and doc is not None and doc.unit:  # the script's @output unit
                    sig.unit = doc.unit
                    sig.dimension = dimension_of(doc.unit)
        # pass 2: compile against the station's signals
        for j, c in enumerate(cfg.calculated):
            if texts[j] is None:
                continue
            bind = dict(c.bind)
            script_names: dict[str, str] = {}
            for script_name, target in bind.items():
                if isinstance(target, str):
                    script_names[script_name] = target
                else:  # a constant input: a private signal holding the number
                    sig = self.add_signal(f"{c.name}: {script_name}", "", value=float(target))
                    sig.private = True
                    script_names[script_name] = sig.name
            missing = [(k, v) for k, v in script_names.items() if v not in self.signals]
            for k, v in missing:
                self.problems.append(f'{self.where(c.key + ".bind." + k)}: no signal "{v}"'
                                     f"{self.hint(v)}")
            if missing:
                continue
            visible = set(self.signals) | set(script_names)
            writable = None
            if c.outputs is not None:
                reverse = {v: k for k, v in script_names.items()}
                writable = {reverse.get(o, o) for o in c.outputs}

            def ident(name: str, _m=script_names) -> str:
                return self.signals[_m.get(name, name)].ident

            result = compile_source(texts[j], str(c.script), params=params_by_unit[j],
                                    rate=cfg.system_rate, signals=visible, writable=writable,
                                    budget=cfg.calc_budget, prefix=f"u{j}_",
                                    signal_ident=ident)
            if result.bag.items:
                self.bags.append(result.bag)
            if result.unit is None:
                self.problems.append(f"{self.where(f'{c.key}')}: {c.script.name} has errors")
                continue
            unit = result.unit
            reads = [script_names.get(n, n) for n in unit.reads]
            writes = [script_names.get(n, n) for n in unit.writes]
            for w in writes:
                if w in BUILTIN_SIGNALS or self.signals[w].producer.startswith(("station",
                                                                                "control",
                                                                                "sensor")):
                    self.problems.append(f'{self.where(f"{c.key}")}: the script writes "{w}", '
                                         f"which {self.signals[w].producer} produces")
            units.append(UnitInfo(j, c.name, c.key, result, reads, writes, f"u{j}_"))
        return units

    def dependency_order(self) -> list[tuple[str, int]]:
        """Sensors and calculations so that each runs after what it reads (file order when
        there is a cycle: then the one that depends on a later one sees last tick's value)."""
        nodes: list[tuple[tuple[str, int], list[str], list[str]]] = []
        for i, s in enumerate(self.cfg.sensors):
            nodes.append((("sensor", i), [s.input], [s.signal]))
        for u in self.units:
            nodes.append((("calc", u.index), u.reads, u.writes))
        producer = {}
        for key, _reads, writes in nodes:
            for w in writes:
                producer[w] = key
        done: list[tuple[str, int]] = []
        remaining = list(nodes)
        placed: set[tuple[str, int]] = set()
        while remaining:
            ready = [n for n, (key, reads, _w) in enumerate(remaining)
                     if {producer[r] for r in reads if r in producer and producer[r] != key}
                     <= placed]
            key = remaining.pop(ready[0] if ready else 0)[0]  # a cycle: first in file order
            placed.add(key)
            done.append(key)
        return done

    # ----- code generation
    def emit(self, indent: int, code: str) -> None:
        self.lines.append("    " * indent + code)

    def generate(self, order: list[tuple[str, int]], recorded: list[str]) -> str:
        cfg = self.cfg
        rate = float(cfg.system_rate)
        sg = {n: s.ident for n, s in self.signals.items()}
        for s in self.signals.values():
            self.state_var(s.ident, float(s.value))
        self.state_var("h_p", 0.0)  # HSM pressure fraction reached
        self.state_var("h_goal", 0.0)  # fraction requested
        self.state_var("h_step", 1.0)  # rise per tick
        self.state_var("h_next", 0.0)  # then this goal (off -> low -> high in one request)
        self.state_var("h_nstep", 1.0)
        self.state_var("h_ilk", False)  # interlock latched
        self.state_var("h_run", RUN)  # program state
        for ch in self.channels:
            self.channel_state(ch)
        for i, s in enumerate(cfg.sensors):
            p = f"x{i}_"
            self.state_var(p + "off", float(s.offset))
            if s.noise > 0:
                self.state_var(p + "nb", [])
                self.state_var(p + "ni", 1 << 30)
                key = zlib.crc32(f"sensor {s.signal}".encode())
                self.ns[p + "g"] = NoiseSource(cfg.seed, (key, 0))
        for u in self.units:
            unit = u.result.unit
            for v in unit.state:
                init = list(v.init) if isinstance(v.init, list) else v.init
                self.state_var(v.ident, init)
            self.state_var(u.prefix + "on", True)
            key = zlib.crc32(f"calc {u.name}".encode())
            for ident, site in unit.noise:
                self.ns[ident] = NoiseSource(cfg.seed, (key, site))
        for i, lim in enumerate(cfg.limits):
            p = f"l{i}_"
            self.state_var(p + "on", bool(lim.enabled))
            self.state_var(p + "up", math.inf if lim.upper is None else float(lim.upper))
            self.state_var(p + "lo", -math.inf if lim.lower is None else float(lim.lower))
            self.state_var(p + "tu", False)  # upper tripped (latched)
            self.state_var(p + "tl", False)
        self.state_var("_rec", False)

        helpers = list(helper_namespace())
        e = self.emit
        e(0, "def _run(_S, _k0, _n, _REC, _roff, _every, _pack, _ev):")
        for hname in helpers:
            e(1, f"{hname} = _H{hname}")
            self.ns[f"_H{hname}"] = self.ns[hname]
        names = [ident for ident, _ in self.state]
        for i in range(0, len(names), 64):  # unpacking is one C loop, not one load per name
            chunk = names[i : i + 64]
            e(1, f"{', '.join(chunk)}, = _S[{i}:{i + len(chunk)}]")
        e(1, "_k = _k0")
        e(1, "for _k in range(_k0, _k0 + _n):")
        t = 2
        e(t, f"{sg['Time']} = _k / {rate!r}")
        e(t, f"{sg['System Tick Count']} = _k + 0.0")
        self.gen_hydraulics(t, sg)
        for ch in self.channels:
            self.gen_channel(t, ch, sg)
        for kind, idx in order:
            if kind == "sensor":
                self.gen_sensor(t, idx, sg)
            else:
                self.gen_unit(t, next(u for u in self.units if u.index == idx), sg)
        for ch in self.channels:  # an INVALID active feedback interlocks the station
            fb = self.feedback_expr(ch, sg)
            e(t, f"if ({fb}) != ({fb}) and not h_ilk:")
            self.gen_action(t + 1, "interlock", sg)
            e(t + 1, f"_ev.append(({EV_INVALID}, {ch.index}, 0, _k))")
        for i, lim in enumerate(cfg.limits):
            self.gen_limit(t, i, lim, sg)
        if recorded:
            args = ", ".join(sg[n] for n in ["Time", *recorded])
            e(t, "if _rec and _k % _every == 0:")
            e(t + 1, f"_pack(_REC, _roff, {args})")
            e(t + 1, f"_roff += {8 * (1 + len(recorded))}")
        e(t, "if _ev:")
        e(t + 1, "_k += 1")
        e(t + 1, "break")
        e(1, "else:")
        e(2, "_k = _k0 + _n")
        # Store back only what the tick rebinds: parameters (gains, limits, ramp plans) are
        # changed by the runtime between calls and only read here; arrays change in place.
        body = "\n".join(self.lines)
        rebound = {m.group(1) for m in _ASSIGNED.finditer(body)}
        position = {name: i for i, name in enumerate(names)}
        stored = [n for n in names if n in rebound]
        for n in stored:
            e(1, f"_S[{position[n]}] = {n}")
        e(1, "return _k, _roff")
        return "\n".join(self.lines) + "\n"

    def gen_action(self, t: int, action: str, sg: dict[str, str]) -> None:
        """The 793 action table (flextest-793.md §2.6), applied within the tick."""
        e = self.emit
        if action == "indicate":
            e(t, "pass")
            return
        if action == "program hold":
            e(t, f"if h_run == {RUN}:")
            e(t + 1, f"h_run = {HOLD}")
            e(t + 1, f"{sg['Run/Stop']} = 0.0")
            e(t + 1, f"{sg['Hold']} = 1.0")
            return
        e(t, f"h_run = {STOP}")
        e(t, f"{sg['Run/Stop']} = 0.0")
        e(t, f"{sg['Hold']} = 0.0")
        if action == "program stop":
            return
        e(t, "h_p = h_goal = h_next = 0.0")
        e(t, f"{sg['HSM Pressure']} = {sg['HSM On']} = {sg['HSM High']} = 0.0")
        if action == "interlock":
            e(t, "h_ilk = True")
            e(t, f"{sg['Interlock']} = 1.0")

    def gen_hydraulics(self, t: int, sg: dict[str, str]) -> None:
        e = self.emit
        low = float(self.cfg.hydraulics.low_pressure)
        e(t, "if h_p != h_goal:")
        e(t + 1, "if h_p < h_goal:")
        e(t + 2, "h_p += h_step")
        e(t + 2, "if h_p >= h_goal:")
        e(t + 3, "h_p = h_goal")
        e(t + 3, f"_ev.append(({EV_HSM}, 0, 0, _k))")
        e(t + 3, "if h_next > h_goal:")
        e(t + 4, "h_goal = h_next")
        e(t + 4, "h_step = h_nstep")
        e(t + 4, "h_next = 0.0")
        e(t + 1, "else:")
        e(t + 2, "h_p = h_goal")
        e(t + 2, f"_ev.append(({EV_HSM}, 0, 0, _k))")
        e(t + 1, f"{sg['HSM Pressure']} = h_p")
        e(t + 1, f"{sg['HSM On']} = 1.0 if h_p >= {low!r} else 0.0")
        e(t + 1, f"{sg['HSM High']} = 1.0 if h_p >= 1.0 else 0.0")

    def channel_state(self, ch: ChannelInfo) -> None:
        p, c = ch.prefix, ch.cfg
        mode = [m.name for m in c.modes].index(c.mode)
        m = c.modes[mode]
        rate = self.cfg.system_rate
        sv = self.state_var
        sv(p + "mode", mode)
        sv(p + "P", m.P)
        sv(p + "I", m.I)
        sv(p + "D", m.D)
        sv(p + "F", m.F)
        sv(p + "flt", m.lowpass > 0)
        sv(p + "a", 1.0 - math.exp(-2.0 * math.pi * m.lowpass / rate) if m.lowpass > 0 else 1.0)
        sv(p + "lp", 0.0)
        sv(p + "i", 0.0)
        sv(p + "fbp", 0.0)
        sv(p + "cmdp", 0.0)
        sv(p + "first", True)
        sv(p + "pol", float(c.polarity))
        sv(p + "bal", float(c.balance))
        lo, hi = sorted(((-10.0 - c.balance) / c.polarity, (10.0 - c.balance) / c.polarity))
        sv(p + "ulo", lo)
        sv(p + "uhi", hi)
        sv(p + "sp", float(c.setpoint))  # setpoint reached
        sv(p + "spt", float(c.setpoint))  # setpoint target
        sv(p + "sps", math.inf)  # setpoint step per tick
        sv(p + "prog", 0.0)  # program (command generator) output
        cmd = c.command
        src = {"none": SRC_HOLD, "ramp": SRC_RAMP, "cyclic": SRC_CYCLIC, "segments": SRC_TABLE,
               "profile": SRC_TABLE, "external": SRC_EXTERNAL}[cmd.type]
        sv(p + "src", src)
        # ramp: start, delta, target, ticks, elapsed, id of the ramp running / last completed
        n = max(1, round(cmd.time * rate)) if cmd.type == "ramp" else 1
        sv(p + "r0", 0.0)
        sv(p + "rd", cmd.target if cmd.type == "ramp" else 0.0)
        sv(p + "rt", cmd.target if cmd.type == "ramp" else 0.0)
        sv(p + "rn", float(n))
        sv(p + "ri", 0.0)
        sv(p + "rid", 0)
        sv(p + "rdone", 0)
        # cyclic
        sv(p + "gt", 0.0)
        sv(p + "ga", cmd.amplitude)
        sv(p + "gw", 2.0 * math.pi * cmd.frequency / rate)
        sv(p + "gs", WAVE.get(cmd.shape, 0))
        total = cmd.cycles * rate / cmd.frequency if cmd.cycles > 0 and cmd.frequency > 0 else (
            math.inf)
        sv(p + "gn", total)
        # table (segments / profile): times in ticks, values
        pts = cmd.points or [(0.0, 0.0)]
        sv(p + "tt", tuple(float(a) * rate for a, _ in pts))
        sv(p + "tv", tuple(float(b) for _, b in pts))
        sv(p + "ti", 0)
        sv(p + "trep", bool(cmd.repeat))
        sv(p + "eg", cmd.gain)

    def feedback_expr(self, ch: ChannelInfo, sg: dict[str, str]) -> str:
        fbs = [sg[f] for f in ch.mode_feedback]
        expr = fbs[-1]
        for j in range(len(fbs) - 2, -1, -1):
            expr = f"({fbs[j]} if {ch.prefix}mode == {j} else {expr})"
        return expr

    def gen_channel(self, t: int, ch: ChannelInfo, sg: dict[str, str]) -> None:
        e = self.emit
        p, c = ch.prefix, ch.cfg
        rate = float(self.cfg.system_rate)
        dt = 1.0 / rate
        cmd = sg[c.command_signal]
        # --- command: setpoint (rate-limited toward its target) + program
        e(t, f"if {p}sp != {p}spt:")
        e(t + 1, f"if {p}sp < {p}spt - {p}sps:")
        e(t + 2, f"{p}sp += {p}sps")
        e(t + 1, f"elif {p}sp > {p}spt + {p}sps:")
        e(t + 2, f"{p}sp -= {p}sps")
        e(t + 1, "else:")
        e(t + 2, f"{p}sp = {p}spt")
        e(t, f"if h_run == {RUN} and {p}src:")
        e(t + 1, f"if {p}src == {SRC_RAMP}:")
        e(t + 2, f"{p}ri += 1.0")
        e(t + 2, f"if {p}ri >= {p}rn:")
        e(t + 3, f"{p}prog = {p}rt")
        e(t + 3, f"{p}src = {SRC_HOLD}")
        e(t + 3, f"{p}rdone = {p}rid")
        e(t + 2, "else:")
        e(t + 3, f"{p}prog = {p}r0 + {p}rd * ({p}ri / {p}rn)")
        e(t + 1, f"elif {p}src == {SRC_CYCLIC}:")
        e(t + 2, f"if {p}gt >= {p}gn:")
        e(t + 3, f"{p}prog = 0.0")
        e(t + 3, f"{p}src = {SRC_HOLD}")
        e(t + 2, "else:")
        e(t + 3, f"_ph = _sin({p}gt * {p}gw)")
        e(t + 3, f"if {p}gs == 0:")
        e(t + 4, f"{p}prog = {p}ga * _ph")
        e(t + 3, f"elif {p}gs == 1:")
        e(t + 4, f"{p}prog = {p}ga * 0.6366197723675814 * _asin(_ph)")
        e(t + 3, "else:")
        e(t + 4, f"{p}prog = {p}ga if _ph >= 0.0 else -{p}ga")
        e(t + 3, f"{p}gt += 1.0")
        e(t + 1, f"elif {p}src == {SRC_TABLE}:")
        e(t + 2, f"_ntt = len({p}tt)")
        e(t + 2, f"if {p}trep and _ntt > 1 and {p}gt >= {p}tt[-1]:")
        e(t + 3, f"{p}gt -= {p}tt[-1] - {p}tt[0]")
        e(t + 3, f"{p}ti = 0")
        e(t + 2, f"while {p}ti + 1 < _ntt and {p}gt >= {p}tt[{p}ti + 1]:")
        e(t + 3, f"{p}ti += 1")
        e(t + 2, f"if {p}ti + 1 >= _ntt:")
        e(t + 3, f"{p}prog = {p}tv[-1]")
        e(t + 3, f"{p}src = {SRC_HOLD}")
        e(t + 2, "else:")
        e(t + 3, f"_t0 = {p}tt[{p}ti]")
        e(t + 3, f"_v0 = {p}tv[{p}ti]")
        e(t + 3, f"{p}prog = _v0 + ({p}tv[{p}ti + 1] - _v0) * (({p}gt - _t0) / "
                 f"({p}tt[{p}ti + 1] - _t0))")
        e(t + 3, f"{p}gt += 1.0")
        e(t + 1, f"elif {p}src == {SRC_EXTERNAL}:")
        if c.command.type == "external":
            e(t + 2, f"{p}prog = {p}eg * {sg[c.command.signal]}")
        else:
            e(t + 2, "pass")
        e(t, f"{cmd} = {p}sp + {p}prog")
        # --- PIDF on the active mode's feedback
        fb = self.feedback_expr(ch, sg)
        out = sg[c.output]
        e(t, f"{p}fb = {fb}")
        e(t, f"{p}e = {cmd} - {p}fb")
        e(t, f"{sg[c.error_signal]} = {p}e")
        e(t, f"if {p}fb != {p}fb:")  # INVALID feedback: valve at null, loop frozen
        e(t + 1, f"{out} = {p}bal")
        e(t, "else:")
        t2 = t + 1
        e(t2, f"if {p}first:")
        e(t2 + 1, f"{p}fbp = {p}fb")
        e(t2 + 1, f"{p}cmdp = {cmd}")
        e(t2 + 1, f"{p}first = False")
        e(t2, f"{p}u = {p}P * {p}e + {p}i - {p}D * (({p}fb - {p}fbp) * {rate!r}) + "
              f"{p}F * (({cmd} - {p}cmdp) * {rate!r})")
        e(t2, f"{p}fbp = {p}fb")
        e(t2, f"{p}cmdp = {cmd}")
        e(t2, f"if {p}I and h_p > 0.0:")  # integrate only with hydraulic pressure
        e(t2 + 1, f"_it = {p}i + {p}I * {p}e * {dt!r}")
        e(t2 + 1, f"_ut = {p}u + (_it - {p}i)")
        e(t2 + 1, f"if not ((_ut > {p}uhi and _it > {p}i) or (_ut < {p}ulo and _it < {p}i)):")
        e(t2 + 2, f"{p}i = _it")  # anti-windup: integrate unless it drives into saturation
        e(t2 + 2, f"{p}u = _ut")
        if any(m.lowpass > 0 for m in c.modes):
            e(t2, f"if {p}flt:")
            e(t2 + 1, f"{p}lp += {p}a * ({p}u - {p}lp)")
            e(t2 + 1, f"{p}u = {p}lp")
        e(t2, f"{out} = {p}pol * {p}u + {p}bal")
        e(t2, f"if {out} > 10.0:")
        e(t2 + 1, f"{out} = 10.0")
        e(t2, f"elif {out} < -10.0:")
        e(t2 + 1, f"{out} = -10.0")

    def gen_sensor(self, t: int, i: int, sg: dict[str, str]) -> None:
        e = self.emit
        s = self.cfg.sensors[i]
        p = f"x{i}_"
        sig = self.signals[s.signal]
        lo, hi = s.range if s.range is not None else (sig.min, sig.max)
        lsb = s.lsb
        if s.bits:
            if not (math.isfinite(lo) and math.isfinite(hi)):
                self.problems.append(f"{self.where(f'{s.key}.bits')}: an ADC needs a finite "
                                     "range (give 'range' or the signal's fullscale)")
            lsb = (hi - lo) / (1 << s.bits)
        if math.isfinite(lo) and math.isfinite(hi) and abs(s.offset) > (hi - lo) / 4.0:
            self.problems.append(f"{self.where(f'{s.key}.offset')}: {s.offset:g} is beyond half "
                                 f"the full scale (+-{(hi - lo) / 4.0:g}); the 793 refuses it")
        src = sg[s.input]
        expr = src if s.gain == 1.0 else f"({src} * {_lit(s.gain)})"
        e(t, f"_x = {expr}")
        if s.noise > 0:
            e(t, f"if {p}ni >= {NoiseSource.BLOCK}:")
            e(t + 1, f"{p}nb = {p}g.block()")
            e(t + 1, f"{p}ni = 0")
            e(t, f"_x += {p}nb[{p}ni] * {_lit(s.noise)}")
            e(t, f"{p}ni += 1")
        if lsb > 0:
            e(t, "if _x - _x == 0.0:")
            e(t + 1, f"_x = _round(_x / {_lit(lsb)}) * {_lit(lsb)}")
        if math.isfinite(hi):
            e(t, f"if _x > {_lit(hi)}:")
            e(t + 1, f"_x = {_lit(hi)}")
        if math.isfinite(lo):
            e(t, f"if _x < {_lit(lo)}:")
            e(t + 1, f"_x = {_lit(lo)}")
        e(t, f"{sg[s.signal]} = _x - {p}off")

    def gen_unit(self, t: int, u: UnitInfo, sg: dict[str, str]) -> None:
        e = self.emit
        unit: CalcUnit = u.result.unit
        p = u.prefix
        e(t, f"if {p}on:")
        e(t + 1, "try:")
        for indent, code, _span in unit.lines:
            e(t + 2 + indent, code)
        if not unit.lines:
            e(t + 2, "pass")
        for handler, what in (("_Fault as _f", "_f.args[0]"), ("Exception as _f", "_f")):
            e(t + 1, f"except {handler}:")
            e(t + 2, f"{p}on = False")
            for w in u.writes:
                e(t + 2, f"{sg[w]} = _nan")
            e(t + 2, f"_ev.append(({EV_FAULT}, {u.index}, {what}, _k))")
        # clip results to the fullscale of signals that have one
        for w in u.writes:
            sig = self.signals[w]
            if math.isfinite(sig.max):
                e(t + 1, f"if {sg[w]} > {_lit(sig.max)}:")
                e(t + 2, f"{sg[w]} = {_lit(sig.max)}")
            if math.isfinite(sig.min):
                e(t + 1, f"if {sg[w]} < {_lit(sig.min)}:")
                e(t + 2, f"{sg[w]} = {_lit(sig.min)}")

    def gen_limit(self, t: int, i: int, lim, sg: dict[str, str]) -> None:
        e = self.emit
        p = f"l{i}_"
        v = sg[lim.signal]
        for side, op, bound, action in (("u", ">", "up", lim.upper_action),
                                        ("l", "<", "lo", lim.lower_action)):
            if (side == "u" and lim.upper is None) or (side == "l" and lim.lower is None):
                continue
            e(t, f"if {v} {op} {p}{bound} and {p}on and not {p}t{side}:")
            e(t + 1, f"{p}t{side} = True")
            self.gen_action(t + 1, action, sg)
            e(t + 1, f"_ev.append(({EV_LIMIT}, {i}, {1 if side == 'u' else -1}, _k))")


def dimension_of(unit: str) -> str:
    """The dimension a documented unit belongs to ("kN" -> "Force"), for recordings/plots."""
    from vcontroller import units

    for dim in ("Length", "Force", "Velocity", "Acceleration", "Pressure", "Stress", "Time",
                "Angle", "Stiffness", "Voltage", "Frequency"):
        try:
            if units.is_valid(dim, unit):
                return dim
        except (ValueError, KeyError):
            continue
    return "Unitless"


def build_station(cfg: StationConfig) -> StationProgram:
    """Compile every calculation of the station and generate its tick function."""
    return _Builder(cfg).build()


def script_path_display(path: Path) -> str:
    try:
        return str(path.relative_to(Path.cwd()))
    except ValueError:
        return str(path)
