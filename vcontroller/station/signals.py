"""Signal collection: every signal a station has, who produces it, and the tick order.

The first half of building a station (the second is station/codegen.py): the station's own
signals, the declared ``[[signals]]``, each control channel's Command/Error/Output, the sensor
conditioners' signals, and each calculation compiled twice -- once to learn what it writes,
then against every signal of the station.  Every reference is checked here, and every problem
is reported at once with its ``file:line: key``.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Any

from vcontroller.calc import CalcResult, compile_source, read_script
from vcontroller.calc.compiler import BUILTIN_SIGNALS
from vcontroller.calc.diagnostics import DiagnosticBag
from vcontroller.station.config import ChannelCfg, StationConfig
from vcontroller.station.layout import STATION_SIGNALS, VALVE_LIMIT, channel_prefix, unit_prefix
from vcontroller.station.typed import PlantLoad
from vcontroller.text import did_you_mean

__all__ = [
    "ADAPTER_PRODUCER",
    "ADAPTER_REPLACES",
    "ChannelInfo",
    "Signal",
    "SignalCollector",
    "StationBuildError",
    "UnitInfo",
    "dimension_of",
    "resolve_reference",
]


# An adapter specimen (docs/methods/fe-adapter.md) replaces the calculation of this name, and
# its force signals are produced by the link, between ticks.
ADAPTER_REPLACES = "Specimen"
ADAPTER_PRODUCER = "the specimen adapter"
# ... and loads, through this input, a plant calculation that steps the specimen's stiffness
# itself (calcs/plant/actuator.calc's ks): signals.SignalCollector.adapter_plant_load
PLANT_LOAD_INPUT = "Specimen Force"


class StationBuildError(Exception):
    """Every problem found while building a station.

    Parameters
    ----------
    problems : list of str
        One message per problem, each naming its station-file key.
    rendered : str
        The calculation scripts' diagnostics, GCC-style with carets ("" when none).
    bags : list, optional
        The scripts' diagnostic bags, for callers that render them their own way.
    """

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
    compensated: str = ""  # "<ch> Compensated Command" when the channel has one
    compensator: bool = False  # the station's [compensator] acts on it (a port drives it)
    force: str | None = None  # the port DOF's force signal (force-rate reads it)
    comp_signals: list[str] = field(default_factory=list)  # the law's inner values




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



class SignalCollector:
    """Collects a station's signals and calculations; ``collect()`` raises on any problem."""

    def __init__(self, cfg: StationConfig):
        self.cfg = cfg
        self.problems: list[str] = []
        self.bags: list[DiagnosticBag] = []
        self.signals: dict[str, Signal] = {}
        self.channels: list[ChannelInfo] = []
        self.units: list[UnitInfo] = []
        self.order: list[tuple[str, int]] = []
        self.recorded: list[str] = []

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

    def collect(self) -> SignalCollector:
        """Every signal and calculation of the station, checked, with the tick order."""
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
        for i, ch in enumerate(cfg.channels):
            fb0 = self.signals.get(ch.modes[0].feedback)
            meta = {}
            if fb0 is not None:
                meta = {"dimension": fb0.dimension, "unit": fb0.unit}
            for name, extra in ((ch.command_signal, meta), (ch.error_signal, meta),
                                (ch.output, {"dimension": "Voltage", "unit": "V",
                                             "min": -VALVE_LIMIT, "max": VALVE_LIMIT})):
                existed = name in self.signals
                sig = self.add_signal(name, f"control channel \"{ch.name}\"",
                                      f"channels[{i}].name")
                if not existed:
                    for k, val in extra.items():
                        setattr(sig, k, val)
            self.channels.append(ChannelInfo(i, ch, channel_prefix(i),
                                             [m.feedback for m in ch.modes]))
        self.compensator_signals()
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
        if sp.adapter:
            self.check_adapter_signals()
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
        self.recorded = self.recorded_signals()
        if self.problems:
            raise StationBuildError(self.problems, self.render_bags(), self.bags)
        self.order = self.dependency_order()
        return self

    def compensator_signals(self) -> None:
        """"<ch> Compensated Command" (and the law's inner values) of each channel a port
        drives when a compensator runs; also of a channel whose compensated command the
        station reads (stations/ideal.toml's actuators do), then equal to its command."""
        from vcontroller.station.compensator import compensated_signal, extra_signals

        cfg = self.cfg
        comp = cfg.compensator
        driven = set(cfg.compensated_channels()) if comp.active else set()
        read = {x for c in cfg.calculated for x in c.bind.values() if isinstance(x, str)}
        read |= {s.input for s in cfg.sensors} | {lim.signal for lim in cfg.limits}
        read |= set(cfg.record.signals or ())
        forces = {d.channel: d.force for p in cfg.ports for d in p.dofs}
        for info in self.channels:
            name = compensated_signal(info.cfg.name)
            if info.cfg.name not in driven and name not in read:
                continue
            cmd = self.signals[info.cfg.command_signal]
            sig = self.add_signal(name, f'control channel "{info.cfg.name}"',
                                  f"channels[{info.index}].name")
            sig.dimension, sig.unit = cmd.dimension, cmd.unit
            info.compensated = name
            if info.cfg.name not in driven:
                continue
            info.compensator = True
            info.force = forces.get(info.cfg.name)
            fsig = self.signals.get(info.force or "")
            for extra, dim, unit in extra_signals(info.cfg.name, comp, cmd.unit,
                                                  fsig.unit if fsig else ""):
                xs = self.add_signal(extra, f'control channel "{info.cfg.name}"', "compensator")
                xs.dimension, xs.unit = dim, unit
                info.comp_signals.append(extra)

    def where(self, key: str) -> str:
        """``file:line: key`` for a dotted key of the station file."""
        from vcontroller.station.toml_lines import key_lines, line_of

        if not hasattr(self, "_lines"):
            self._lines = key_lines(self.cfg.text)
        line = line_of(self._lines, key.split(".bind.")[0] + (".bind" if ".bind." in key
                                                                 else ""))
        return f"{self.cfg.path}:{line}: {key}" if line else f"{self.cfg.path}: {key}"

    def hint(self, name: str, options=None) -> str:
        hint = did_you_mean(name, self.signals if options is None else options, quote='"')
        return f" ({hint})" if hint else ""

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
        adapter = self.adapter_unit()  # the calculation an adapter specimen replaces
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
                                   rate=cfg.system_rate, prefix=unit_prefix(j))
            writes_by_unit.append(list(first.unit.writes) if first.unit else [])
            docs_by_unit.append([d for d in first.pragmas.signals if d.direction == "output"])
            if j == adapter:
                self.adapter_signals(c, first.pragmas.signals)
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
                producer = (ADAPTER_PRODUCER if j == adapter else
                            f'calculated signal "{c.name}"')
                sig = self.add_signal(station_name, producer, f"{c.key}.script")
                doc = docs.get(w)
                if not existed and doc is not None and doc.unit:  # the script's @output unit
                    sig.unit = doc.unit
                    sig.dimension = dimension_of(doc.unit)
        # pass 2: compile against the station's signals
        if cfg.specimen.adapter:
            cfg.specimen.plant_loads = []
        for j, c in enumerate(cfg.calculated):
            if texts[j] is None or j == adapter:
                continue
            bind = dict(c.bind)
            script_names: dict[str, str] = {}
            load = self.adapter_plant_load(c, params_by_unit[j]) if adapter is not None else None
            for script_name, target in bind.items():
                if isinstance(target, str):
                    script_names[script_name] = target
                elif load is not None and script_name == PLANT_LOAD_INPUT:
                    script_names[script_name] = load.offset  # the link writes it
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
                                    budget=cfg.calc_budget, prefix=unit_prefix(j),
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
            units.append(UnitInfo(j, c.name, c.key, result, reads, writes,
                                  unit_prefix(j)))
        return units

    def adapter_unit(self) -> int | None:
        """With ``[specimen] type = "adapter"``, the index of the ``[[calculated]]`` entry
        named "Specimen": it is compiled once, to learn its signals, and not run; the adapter
        link (vcontroller.station.adapter) holds its outputs between ticks instead."""
        sp = self.cfg.specimen
        if not sp.adapter:
            return None
        for j, c in enumerate(self.cfg.calculated):
            if c.name == ADAPTER_REPLACES:
                return j
        if not (sp.displacements and sp.forces):
            self.problems.append(
                f'{self.where("specimen.type")}: an adapter specimen replaces the '
                f'[[calculated]] entry named "{ADAPTER_REPLACES}" (or give '
                "specimen.displacements and specimen.forces), and this station has none")
        return None

    def adapter_plant_load(self, c, params: dict) -> PlantLoad | None:
        """A plant calculation an adapter specimen loads (docs/methods/fe-adapter.md): one
        that steps a carried DOF's specimen stiffness itself -- its ``ks`` parameter is
        ``"@specimen.stiffness[i][i]"`` -- with its "Specimen Force" input bound to a number
        and its "Displacement" output to a signal (calcs/plant/actuator.calc as
        stations/uniaxial.toml uses it).  That input becomes a signal of its own,
        "<calculation>: Specimen Force", which the link sets at each exchange."""
        sp = self.cfg.specimen
        ref = c.params.get("ks")
        disp = c.bind.get("Displacement")
        if (not isinstance(ref, str) or not isinstance(disp, str)
                or isinstance(c.bind.get(PLANT_LOAD_INPUT, ""), str)):
            return None
        m = re.fullmatch(r"@specimen\.stiffness\[(\d+)\]\[(\d+)\]", ref.replace(" ", ""))
        if m is None or m[1] != m[2] or int(m[1]) + 1 not in sp.dofs:
            return None
        ks = params.get("ks")
        if isinstance(ks, bool) or not isinstance(ks, int | float):
            return None
        name = f"{c.name}: {PLANT_LOAD_INPUT}"
        sig = self.add_signal(name, ADAPTER_PRODUCER, f"{c.key}.bind",
                              value=float(c.bind[PLANT_LOAD_INPUT]))
        sig.dimension, sig.unit = "Force", self.signals[sp.forces[0]].unit if sp.forces and (
            sp.forces[0] in self.signals) else ""
        load = PlantLoad(sp.dofs.index(int(m[1]) + 1), name, float(ks), disp)
        sp.plant_loads.append(load)
        return load

    def check_adapter_signals(self) -> None:
        """The adapter's signals exist; its forces are held by the link, not produced."""
        sp = self.cfg.specimen
        for what in ("displacements", "forces"):
            for k, name in enumerate(getattr(sp, what)):
                sig = self.signals.get(name)
                if sig is None:
                    self.problems.append(f'{self.where(f"specimen.{what}[{k}]")}: no signal '
                                         f'"{name}"{self.hint(name)}')
                elif what == "forces" and sig.producer not in ("", ADAPTER_PRODUCER):
                    self.problems.append(f'{self.where(f"specimen.{what}[{k}]")}: "{name}" is '
                                         f"produced by {sig.producer}; the adapter's force "
                                         "needs a signal of its own")
                elif what == "forces":
                    sig.producer = ADAPTER_PRODUCER

    def adapter_signals(self, c, docs) -> None:
        """Default specimen.displacements/forces: per carried DOF k, the k-th length input
        and the k-th output the "Specimen" script declares (``// @input``/``@output``)."""
        sp = self.cfg.specimen
        lengths = [c.bind.get(d.name, d.name) for d in docs
                   if d.direction == "input" and dimension_of(d.unit) == "Length"]
        outputs = [c.bind.get(d.name, d.name) for d in docs if d.direction == "output"]
        for what, found in (("displacements", lengths), ("forces", outputs)):
            if getattr(sp, what):
                continue
            if len(found) < max(sp.dofs, default=0) or not all(
                    isinstance(found[k - 1], str) for k in sp.dofs):
                self.problems.append(
                    f"{self.where('specimen.type')}: cannot tell the adapter's {what} from "
                    f'{c.script.name}\'s declarations; give specimen.{what}')
                continue
            setattr(sp, what, [found[k - 1] for k in sp.dofs])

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
