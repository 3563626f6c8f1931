"""Every key a station's ``--set`` accepts, with its value, unit and meaning.

``vcontroller keys STATION.toml`` prints these so a user can see what to vary
(docs/station-file.md, "Changing values").  Keys are written in the by-name form ``--set``
reads (``channels["Ch 1"].modes["Displacement"].P``; an index only where names repeat), and
values as TOML literals, so each line pastes back as ``--set 'KEY=VALUE'`` unchanged.  The
meaning of a schema key comes from ``schema.SCHEMA``; a calculation parameter's from its
script's ``// @param NAME = VALUE UNIT text`` line, listed with the script's default when the
station file does not set it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vcontroller.station.overrides import Name, entry_name, format_key
from vcontroller.station.schema import IDENTITY, NO_DEFAULT, SCHEMA
from vcontroller.station.typed import StationConfig
from vcontroller.text import toml_value

__all__ = ["SettableKey", "format_keys", "settable_keys"]


@dataclass(frozen=True, slots=True)
class SettableKey:
    key: str  # as --set reads it
    value: Any  # the value in effect (the file's, or the default)
    unit: str
    doc: str
    default: bool = False  # the file leaves it out: the value is the default

    @property
    def literal(self) -> str:
        return toml_value(self.value)


# a default not listed when the other key is given (--set of both is refused)
_EXCLUSIVE = {("dof", "length_factor"): "length_unit", ("dof", "force_factor"): "force_unit"}


class _Lister:
    def __init__(self, cfg: StationConfig, signal_units: dict[str, str] | None):
        self.cfg = cfg
        units = {s.name: s.unit for s in cfg.signals}
        units.update(signal_units or {})
        self.units = units
        self.out: list[SettableKey] = []
        self._pragmas: dict[Path, Any] = {}

    def unit_of(self, signal: Any) -> str:
        return self.units.get(signal, "") if isinstance(signal, str) else ""

    def unit(self, template: str, **signals: Any) -> str:
        for what, signal in signals.items():
            if "{" + what + "}" in template:
                u = self.unit_of(signal)
                bare = template == "{" + what + "}"
                template = template.replace("{" + what + "}", u or ("" if bare else "unit"))
        return template

    def add(self, parts: list, value: Any, unit: str, doc: str, default: bool = False) -> None:
        unit = "" if unit == "-" else unit
        self.out.append(SettableKey(format_key(parts), value, unit, doc, default))

    def table(self, kind: str, node: dict, parts: list, defaults: bool = True,
              skip: tuple[str, ...] = (), **signals: Any) -> None:
        """The plain keys of one table (its sub-tables are walked by the caller)."""
        for key, spec in SCHEMA[kind].items():
            if key in skip or spec.type.startswith(("table", "params", "bind")):
                continue
            unit = self.unit(spec.unit, **signals)
            if key in node:
                self.add([*parts, key], node[key], unit, spec.doc)
            elif (defaults and spec.default is not NO_DEFAULT
                  and _EXCLUSIVE.get((kind, key)) not in node):
                self.add([*parts, key], spec.default, unit, spec.doc, default=True)

    def address(self, kind: str, entries: list, i: int, parts: list) -> list:
        """``[*parts, Name]`` when the entry's name is unique, else ``[*parts, i]``."""
        name = entry_name(kind, entries[i])
        if name is not None and sum(entry_name(kind, e) == name for e in entries) == 1:
            return [*parts, Name(name)]
        return [*parts, i]

    def entries(self, kind: str, entries: Any, parts: list):
        if not isinstance(entries, list):
            return
        for i, entry in enumerate(entries):
            yield entry, self.address(kind, entries, i, parts)

    def pragmas(self, script: Any):
        from vcontroller.calc import DiagnosticBag, read_script, scan_pragmas

        if not isinstance(script, str):
            return None
        path = (self.cfg.path.parent / script).resolve()
        if path not in self._pragmas:
            text, _ = read_script(path)
            self._pragmas[path] = (scan_pragmas(text, DiagnosticBag(str(path)))
                                   if text is not None else None)
        return self._pragmas[path]

    def calculated(self, entry: dict, parts: list) -> None:
        identity = IDENTITY["calculated"]
        self.table("calculated", entry, parts, skip=(identity,))
        prag = self.pragmas(entry.get("script"))
        docs = prag.params if prag is not None else {}
        given = entry.get("params", {})
        for name in dict.fromkeys([*docs, *given]):
            doc = docs.get(name)
            if name in given:
                value, default = given[name], False
            else:
                d = doc.default
                value, default = (list(d) if isinstance(d, tuple) else d), True
            unit = doc.unit if doc is not None and doc.unit != "-" else ""
            text = doc.description if doc is not None else "(not documented by the script)"
            self.add([*parts, "params", name], value, unit, text, default)
        sig_docs = {s.name: s for s in prag.signals} if prag is not None else {}
        for name, target in entry.get("bind", {}).items():
            sd = sig_docs.get(name)
            text = f"script {sd.direction} \"{name}\"" if sd else f"script signal \"{name}\""
            if sd is not None and sd.description:
                text += f": {sd.description}"
            unit = self.unit_of(target) if isinstance(target, str) else (
                sd.unit if sd is not None and sd.unit != "-" else "")
            self.add([*parts, "bind", name], target, unit, text)

    def run(self) -> list[SettableKey]:
        raw = self.cfg.raw
        self.table("station", raw.get("station", {}), ["station"])
        self.table("hydraulics", raw.get("hydraulics", {}), ["hydraulics"])
        self.table("specimen", raw.get("specimen", {}), ["specimen"])
        for entry, parts in self.entries("signal", raw.get("signals"), ["signals"]):
            self.table("signal", entry, parts, skip=("name",), signal=entry.get("name"))
        for ch, parts in self.entries("channel", raw.get("channels"), ["channels"]):
            modes = ch.get("modes", [])
            active = ch.get("mode", modes[0].get("name") if modes else None)
            command_fb = next((m.get("feedback") for m in modes if m.get("name") == active),
                              None)
            self.table("channel", ch, parts, skip=("name",), command=command_fb)
            for m, mparts in self.entries("mode", modes, [*parts, "modes"]):
                pidf = ("P", "I", "D", "F", "lowpass") if m.get("type") == "open loop" else ()
                self.table("mode", m, mparts, skip=("name", *pidf), feedback=m.get("feedback"))
            if isinstance(ch.get("command"), dict):
                self.table("command", ch["command"], [*parts, "command"], defaults=False,
                           command=command_fb)
        for entry, parts in self.entries("calculated", raw.get("calculated"), ["calculated"]):
            self.calculated(entry, parts)
        for kind, key in (("sensor", "sensors"), ("limit", "limits")):
            for entry, parts in self.entries(kind, raw.get(key), [key]):
                self.table(kind, entry, parts, skip=("signal",), signal=entry.get("signal"))
        for p, parts in self.entries("port", raw.get("ports"), ["ports"]):
            self.table("port", p, parts)
            for d, dparts in self.entries("dof", p.get("dofs"), [*parts, "dofs"]):
                self.table("dof", d, dparts, skip=("channel",))
        first = next(iter(self.cfg.compensated_channels()), None)
        ch = next((c for c in self.cfg.channels if c.name == first), None)
        fb = next((m.feedback for m in ch.modes if m.name == ch.mode), None) if ch else None
        force = next((d.force for p in self.cfg.ports for d in p.dofs), None)
        if first is not None:  # a compensator acts on the channels a port drives
            node = raw.get("compensator", {})
            self.table("compensator", node, ["compensator"], command=fb, force=force)
            comp = self.cfg.compensator
            for key, value in (("alpha", comp.alpha), ("alpha_max", comp.alpha_max)):
                if key not in node:  # defaults that follow other keys, as resolved
                    spec = SCHEMA["compensator"][key]
                    self.add(["compensator", key], value, spec.unit, spec.doc, default=True)
        if isinstance(raw.get("actuator"), dict):  # only where a plant script reads it
            self.table("actuator", raw["actuator"], ["actuator"])
        if isinstance(raw.get("friction"), dict):  # likewise
            self.table("friction", raw["friction"], ["friction"])
        self.table("record", raw.get("record", {}), ["record"])
        self.table("console", raw.get("console", {}), ["console"])
        return self.out


def settable_keys(cfg: StationConfig, signal_units: dict[str, str] | None = None
                  ) -> list[SettableKey]:
    """Every key ``--set`` accepts on this station, in file order, with defaults filled in.

    ``signal_units`` (name -> unit, e.g. from the built station) adds the units of signals
    the file does not declare, such as a calculated signal's ``@output`` unit.
    """
    return _Lister(cfg, signal_units).run()


def format_keys(keys: list[SettableKey]) -> str:
    """Aligned lines: ``KEY=VALUE  UNIT  meaning`` (defaults marked), a header first."""
    pairs = [f"{k.key}={k.literal}" for k in keys]
    width = min(max((len(p) for p in pairs), default=0), 64)
    uwidth = min(max((len(k.unit) for k in keys), default=0), 14)
    lines = [f"# {'KEY=VALUE':<{width - 2}}  {'UNIT':<{uwidth}}  MEANING  "
             "(each line pastes back as --set 'KEY=VALUE')"]
    for p, k in zip(pairs, keys, strict=True):
        doc = k.doc + (" [default]" if k.default else "")
        lines.append(f"{p:<{width}}  {k.unit:<{uwidth}}  {doc}".rstrip())
    return "\n".join(lines)
