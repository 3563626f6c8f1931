"""Code generation: the one function that runs a station's ticks, and its state layout.

The second half of building a station (the first is station/signals.py).  The tick runs in a
fixed order (flextest-793.md §2): command -> PIDF per control channel on the active mode's
feedback -> valve Output -> calculated signals and sensor conditioners in dependency order ->
clipping to fullscale -> INVALID active feedback -> limit detectors and actions -> recording.
Everything a tick touches is a local variable of the generated ``_run`` function; between calls
the locals live in a flat state list ``S`` whose slots station/layout.py names.  So a port or the
console changes a setpoint or requests hydraulics by writing ``S`` between ticks, and the next
tick sees it: nothing but plain float arithmetic runs per tick.

The source is meant to be read: ``vcontroller check --dump-source STATION.toml`` prints it,
every slot and every line that touches a signal carries a comment with the signal's name, and
``StationProgram.make_function`` registers it with ``linecache`` so tracebacks and pdb show it.
A fault in a calculation finds its script position through ``StationProgram.line_spans``, the
table of generated line -> script span kept while generating.

Safety: as for calculations, no text from a station file reaches the generated code except as
a validated identifier chosen here or a literal value printed from a parsed number; names in
comments are printed with every non-printable character escaped, so they cannot end a line.
"""

from __future__ import annotations

import linecache
import math
import re
import weakref
import zlib
from dataclasses import dataclass, field
from typing import Any

from vcontroller.calc.compiler import CalcUnit
from vcontroller.calc.diagnostics import DiagnosticBag, Span
from vcontroller.calc.runtime import NoiseSource, helper_namespace
from vcontroller.calc.values import py_literal
from vcontroller.station.compensator import CompensatorCode
from vcontroller.station.config import StationConfig
from vcontroller.station.layout import (
    CHANNEL_FIELDS,
    CHANNEL_LOCALS,
    EV_FAULT,
    EV_HSM,
    EV_INVALID,
    EV_LIMIT,
    HOLD,
    HSM_FIELDS,
    HSM_PREFIX,
    LIMIT_FIELDS,
    RECORDING,
    RUN,
    SENSOR_FIELDS,
    SOURCE_OF_COMMAND,
    SRC_CYCLIC,
    SRC_EXTERNAL,
    SRC_HOLD,
    SRC_RAMP,
    SRC_TABLE,
    STOP,
    TWO_OVER_PI,
    UNIT_FIELDS,
    VALVE_LIMIT,
    WAVE,
    Names,
    StateLayout,
    limit_prefix,
    sensor_prefix,
)
from vcontroller.station.signals import (
    ChannelInfo,
    Signal,
    SignalCollector,
    StationBuildError,
    UnitInfo,
)

__all__ = ["StationProgram", "TickGenerator", "comment_text"]

UNPACK_CHUNK = 64  # names per unpacking statement (one C loop, not one load per name)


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
    # generated line number -> (calculation index, script span) of the line it came from
    line_spans: dict[int, tuple[int, Span]] = field(default_factory=dict)
    state: StateLayout = field(default_factory=StateLayout)

    def index(self) -> dict[str, int]:
        return {name: i for i, name in enumerate(self.layout)}

    @property
    def filename(self) -> str:
        """The name tracebacks show for the tick function (``<station NAME>``)."""
        return f"<station {comment_text(self.cfg.name)}>"

    def make_function(self):
        """Compile the tick function; its source goes into ``linecache`` for tracebacks/pdb.

        The entry lives as long as some function compiled from it (a sweep that builds many
        stations does not keep every source), and stations of one name that differ get
        ``<station NAME #2>`` and so on.
        """
        filename = self.filename
        n = 1
        while filename in _LIVE and "".join(linecache.cache[filename][2]) != self.source:
            n += 1
            filename = f"{self.filename[:-1]} #{n}>"
        # mtime None: linecache.checkcache never drops an entry that has no file behind it
        linecache.cache[filename] = (len(self.source), None, self.source.splitlines(True),
                                     filename)
        _LIVE[filename] = _LIVE.get(filename, 0) + 1
        code = compile(self.source, filename, "exec")
        ns = dict(self.namespace)
        exec(code, ns)  # generated from the parsed station and syntax trees only
        fn = ns.pop("_run")  # no cycle through its globals: freed when its station is
        weakref.finalize(fn, _release, filename)
        return fn


_LIVE: dict[str, int] = {}  # linecache entries of tick functions -> functions alive


def _release(filename: str) -> None:
    left = _LIVE.get(filename, 0) - 1
    if left > 0:
        _LIVE[filename] = left
    else:
        _LIVE.pop(filename, None)
        linecache.cache.pop(filename, None)


# a name rebound by an assignment (`x = ...`, `x += ...`, `a = b = ...`; not `==`, `<=`, `:=`)
_ASSIGNED = re.compile(r"\b([A-Za-z_]\w*)\s*(?:[-+*/%]|<<|>>)?=(?!=)")
_SIGNAL_IDENT = re.compile(r"\bg\d+\b")
_EVENT = re.compile(r"^\s*_ev\.append\(\((\d+),")
_EVENT_NAMES = {EV_FAULT: "EV_FAULT", EV_LIMIT: "EV_LIMIT", EV_INVALID: "EV_INVALID",
                EV_HSM: "EV_HSM"}


def comment_text(text: str) -> str:
    """Station-file text made safe for a comment: non-printable characters escaped."""
    return "".join(c if c.isprintable() else c.encode("unicode_escape").decode("ascii")
                   for c in text)


class TickGenerator:
    """Generates the tick function of a collected station (``generate()`` -> StationProgram)."""

    def __init__(self, collected: SignalCollector):
        self.c = collected
        self.cfg = collected.cfg
        self.signals = collected.signals
        self.channels = collected.channels
        self.units = collected.units
        self.problems = collected.problems
        self.where = collected.where
        self.state = StateLayout()
        self.ns: dict[str, Any] = dict(helper_namespace())
        self.lines: list[str] = []  # code only: comments are added when the source is joined
        self.notes: dict[int, str] = {}  # line index -> comment
        self.spans: dict[int, tuple[int, Span]] = {}
        self.h = Names(HSM_PREFIX, HSM_FIELDS)
        self.comp = (CompensatorCode(self, self.cfg.compensator)
                     if any(ch.compensator for ch in self.channels) else None)

    def state_var(self, ident: str, value: Any, note: str = "") -> str:
        return self.state.add(ident, value, note)

    def emit(self, indent: int, code: str) -> None:
        self.lines.append("    " * indent + code)

    def note(self, text: str) -> None:
        """A comment on the line emitted last."""
        self.notes[len(self.lines) - 1] = text

    def program(self) -> StationProgram:
        c = self.c
        source = self.generate(c.order, c.recorded)
        if self.problems:  # found while generating (sensor ranges, offsets)
            raise StationBuildError(self.problems, c.render_bags(), c.bags)
        return StationProgram(self.cfg, self.signals, self.units, self.channels, c.order,
                              self.state.idents(), self.state.initial(), source, self.ns,
                              c.recorded, bags=c.bags, line_spans=self.spans, state=self.state)

    # ----- the function
    def generate(self, order: list[tuple[str, int]], recorded: list[str]) -> str:
        cfg = self.cfg
        h = self.h
        rate = float(cfg.system_rate)
        sg = {n: s.ident for n, s in self.signals.items()}
        for s in self.signals.values():
            what = "constant input" if s.private else (s.producer or "constant")
            self.state_var(s.ident, float(s.value), f'"{comment_text(s.name)}" ({what})')
        self.state_var(h.p, 0.0, "HSM pressure fraction reached")
        self.state_var(h.goal, 0.0, "HSM pressure fraction requested")
        self.state_var(h.step, 1.0, "HSM pressure rise per tick")
        self.state_var(h.next, 0.0, "then this goal (off -> low -> high in one request)")
        self.state_var(h.nstep, 1.0, "rise per tick toward it")
        self.state_var(h.ilk, False, "interlock latched")
        self.state_var(h.run, RUN, f"program state (run {RUN}, hold {HOLD}, stop {STOP})")
        for ch in self.channels:
            self.channel_state(ch)
        for i, s in enumerate(cfg.sensors):
            n = Names(sensor_prefix(i), SENSOR_FIELDS)
            what = f'sensor {s.key} -> "{comment_text(s.signal)}"'
            self.state_var(n.off, float(s.offset), f"{what}: offset")
            if s.noise > 0:
                self.state_var(n.nb, [], f"{what}: noise block")
                self.state_var(n.ni, 1 << 30, f"{what}: next sample in the block")
                key = zlib.crc32(f"sensor {s.signal}".encode())
                self.ns[n.g] = NoiseSource(cfg.seed, (key, 0))
        for u in self.units:
            unit = u.result.unit
            what = f'calculated signal "{comment_text(u.name)}"'
            for v in unit.state:
                init = list(v.init) if isinstance(v.init, list) else v.init
                self.state_var(v.ident, init, f"{what}: state")
            self.state_var(Names(u.prefix, UNIT_FIELDS).on, True, f"{what}: running")
            key = zlib.crc32(f"calc {u.name}".encode())
            for ident, site in unit.noise:
                self.ns[ident] = NoiseSource(cfg.seed, (key, site))
        for i, lim in enumerate(cfg.limits):
            n = Names(limit_prefix(i), LIMIT_FIELDS)
            what = f'limit {lim.key} on "{comment_text(lim.signal)}"'
            self.state_var(n.on, bool(lim.enabled), f"{what}: enabled")
            self.state_var(n.up, math.inf if lim.upper is None else float(lim.upper),
                           f"{what}: upper limit")
            self.state_var(n.lo, -math.inf if lim.lower is None else float(lim.lower),
                           f"{what}: lower limit")
            self.state_var(n.tu, False, f"{what}: upper tripped (latched)")
            self.state_var(n.tl, False, f"{what}: lower tripped (latched)")
        self.state_var(RECORDING, False, "recording on")

        e = self.emit
        name = comment_text(cfg.name)
        e(0, f'# The tick function of station "{name}" ({comment_text(str(cfg.path))}),')
        e(0, "# generated by vcontroller (station/codegen.py). _run runs ticks _k0 .. _k0 + _n - 1")
        e(0, "# and stops after a tick that reported events in _ev; _S holds the locals between")
        e(0, "# calls, slot by slot as listed below.")
        e(0, "def _run(_S, _k0, _n, _REC, _roff, _every, _pack, _ev):")
        for hname in helper_namespace():
            e(1, f"{hname} = _H{hname}")
            self.ns[f"_H{hname}"] = self.ns[hname]
        slots = self.state.slots
        for i in range(0, len(slots), UNPACK_CHUNK):  # one unpacking statement per chunk
            chunk = slots[i : i + UNPACK_CHUNK]
            e(1, "(")
            self.note(f"_S[{i}:{i + len(chunk)}] unpacked into these locals")
            for j, slot in enumerate(chunk):
                e(2, f"{slot.ident},")
                self.note(f"S[{i + j}] {slot.note}".rstrip())
            e(1, f") = _S[{i}:{i + len(chunk)}]")
        body_start = len(self.lines)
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
            e(t, f'# control channel "{comment_text(ch.cfg.name)}": INVALID active feedback '
                 "-> interlock")
            fb = self.feedback_expr(ch, sg)
            e(t, f"if ({fb}) != ({fb}) and not {h.ilk}:")
            self.gen_action(t + 1, "interlock", sg)
            e(t + 1, f"_ev.append(({EV_INVALID}, {ch.index}, 0, _k))")
        for i, lim in enumerate(cfg.limits):
            self.gen_limit(t, i, lim, sg)
        if recorded:
            args = ", ".join(sg[n] for n in ["Time", *recorded])
            e(t, f"# recording: Time and {len(recorded)} signals, every _every-th tick")
            e(t, f"if {RECORDING} and _k % _every == 0:")
            e(t + 1, f"_pack(_REC, _roff, {args})")
            e(t + 1, f"_roff += {8 * (1 + len(recorded))}")
        e(t, "if _ev:")
        e(t + 1, "_k += 1")
        e(t + 1, "break")
        e(1, "else:")
        e(2, "_k = _k0 + _n")
        # Store back only what the tick rebinds: parameters (gains, limits, ramp plans) are
        # changed by the runtime between calls and only read here; arrays change in place.
        body = "\n".join(x for x in self.lines[body_start:] if not x.lstrip().startswith("#"))
        rebound = {m.group(1) for m in _ASSIGNED.finditer(body)}
        for i, slot in enumerate(slots):
            if slot.ident in rebound:
                e(1, f"_S[{i}] = {slot.ident}")
                if not slot.ident.startswith("g"):
                    self.note(slot.note)
        e(1, "return _k, _roff")
        return self.join()

    def join(self) -> str:
        """The source: each line that touches a signal names it in a comment."""
        names = {s.ident: comment_text(s.name) for s in self.signals.values()}
        out = []
        for i, code in enumerate(self.lines):
            note = self.notes.get(i)
            if note is None and not code.lstrip().startswith(("#", "_pack(")):
                seen = dict.fromkeys(m.group(0) for m in _SIGNAL_IDENT.finditer(code)
                                     if m.group(0) in names)
                if seen:
                    note = ", ".join(f'{g} "{names[g]}"' for g in seen)
                elif (event := _EVENT.match(code)) is not None:
                    note = _EVENT_NAMES[int(event.group(1))]
            out.append(f"{code}  # {note}" if note else code)
        return "\n".join(out) + "\n"

    def gen_action(self, t: int, action: str, sg: dict[str, str]) -> None:
        """The 793 action table (flextest-793.md §2.6), applied within the tick."""
        e, h = self.emit, self.h
        if action == "indicate":
            e(t, "pass")
            return
        if action == "program hold":
            e(t, f"if {h.run} == {RUN}:")
            e(t + 1, f"{h.run} = {HOLD}")
            e(t + 1, f"{sg['Run/Stop']} = 0.0")
            e(t + 1, f"{sg['Hold']} = 1.0")
            return
        e(t, f"{h.run} = {STOP}")
        e(t, f"{sg['Run/Stop']} = 0.0")
        e(t, f"{sg['Hold']} = 0.0")
        if action == "program stop":
            return
        e(t, f"{h.p} = {h.goal} = {h.next} = 0.0")
        e(t, f"{sg['HSM Pressure']} = {sg['HSM On']} = {sg['HSM High']} = 0.0")
        if action == "interlock":
            e(t, f"{h.ilk} = True")
            e(t, f"{sg['Interlock']} = 1.0")

    def gen_hydraulics(self, t: int, sg: dict[str, str]) -> None:
        e, h = self.emit, self.h
        low = float(self.cfg.hydraulics.low_pressure)
        e(t, "# hydraulics: pressure toward the HSM's goal")
        e(t, f"if {h.p} != {h.goal}:")
        e(t + 1, f"if {h.p} < {h.goal}:")
        e(t + 2, f"{h.p} += {h.step}")
        e(t + 2, f"if {h.p} >= {h.goal}:")
        e(t + 3, f"{h.p} = {h.goal}")
        e(t + 3, f"_ev.append(({EV_HSM}, 0, 0, _k))")
        e(t + 3, f"if {h.next} > {h.goal}:")
        e(t + 4, f"{h.goal} = {h.next}")
        e(t + 4, f"{h.step} = {h.nstep}")
        e(t + 4, f"{h.next} = 0.0")
        e(t + 1, "else:")
        e(t + 2, f"{h.p} = {h.goal}")
        e(t + 2, f"_ev.append(({EV_HSM}, 0, 0, _k))")
        e(t + 1, f"{sg['HSM Pressure']} = {h.p}")
        e(t + 1, f"{sg['HSM On']} = 1.0 if {h.p} >= {low!r} else 0.0")
        e(t + 1, f"{sg['HSM High']} = 1.0 if {h.p} >= 1.0 else 0.0")

    def channel_state(self, ch: ChannelInfo) -> None:
        c = ch.cfg
        n = Names(ch.prefix, CHANNEL_FIELDS)
        mode = [m.name for m in c.modes].index(c.mode)
        m = c.modes[mode]
        rate = self.cfg.system_rate
        what = f'control channel "{comment_text(c.name)}"'

        def sv(ident: str, value: Any, note: str) -> None:
            self.state_var(ident, value, f"{what}: {note}")

        sv(n.mode, mode, "active control mode (" + ", ".join(
            f"{j} {comment_text(md.name)}" for j, md in enumerate(c.modes)) + ")")
        sv(n.P, m.P, "P gain")
        sv(n.I, m.I, "I gain")
        sv(n.D, m.D, "D gain")
        sv(n.F, m.F, "F gain")
        sv(n.flt, m.lowpass > 0, "low-pass on")
        sv(n.a, 1.0 - math.exp(-2.0 * math.pi * m.lowpass / rate) if m.lowpass > 0 else 1.0,
           "low-pass coefficient")
        sv(n.lp, 0.0, "low-pass state")
        sv(n.i, 0.0, "integrator")
        sv(n.fbp, 0.0, "last feedback")
        sv(n.cmdp, 0.0, "last command")
        sv(n.first, True, "first tick of this mode")
        sv(n.pol, float(c.polarity), "polarity")
        sv(n.bal, float(c.balance), "valve balance (V)")
        lo, hi = sorted(((-VALVE_LIMIT - c.balance) / c.polarity,
                         (VALVE_LIMIT - c.balance) / c.polarity))
        sv(n.ulo, lo, f"PIDF output at -{VALVE_LIMIT:g} V")
        sv(n.uhi, hi, f"PIDF output at +{VALVE_LIMIT:g} V")
        sv(n.sp, float(c.setpoint), "setpoint reached")
        sv(n.spt, float(c.setpoint), "setpoint target")
        sv(n.sps, math.inf, "setpoint step per tick")
        sv(n.prog, 0.0, "program (command generator) output")
        cmd = c.command
        sv(n.src, SOURCE_OF_COMMAND[cmd.type],
           f"command source (hold {SRC_HOLD}, ramp {SRC_RAMP}, cyclic {SRC_CYCLIC}, "
           f"table {SRC_TABLE}, external {SRC_EXTERNAL})")
        ticks = max(1, round(cmd.time * rate)) if cmd.type == "ramp" else 1
        sv(n.r0, 0.0, "ramp start")
        sv(n.rd, cmd.target if cmd.type == "ramp" else 0.0, "ramp delta")
        sv(n.rt, cmd.target if cmd.type == "ramp" else 0.0, "ramp target")
        sv(n.rn, float(ticks), "ramp ticks")
        sv(n.ri, 0.0, "ramp ticks elapsed")
        sv(n.rid, 0, "id of the ramp running")
        sv(n.rdone, 0, "id of the last ramp completed")
        sv(n.gt, 0.0, "cyclic/table ticks elapsed")
        sv(n.ga, cmd.amplitude, "cyclic amplitude")
        sv(n.gw, 2.0 * math.pi * cmd.frequency / rate, "cyclic radians per tick")
        sv(n.gs, WAVE.get(cmd.shape, 0), "cyclic shape (" + ", ".join(
            f"{k} {v}" for k, v in WAVE.items()) + ")")
        total = cmd.cycles * rate / cmd.frequency if cmd.cycles > 0 and cmd.frequency > 0 else (
            math.inf)
        sv(n.gn, total, "cyclic ticks to run")
        pts = cmd.points or [(0.0, 0.0)]
        sv(n.tt, tuple(float(a) * rate for a, _ in pts), "table times (ticks)")
        sv(n.tv, tuple(float(b) for _, b in pts), "table values")
        sv(n.ti, 0, "table segment")
        sv(n.trep, bool(cmd.repeat), "table repeats")
        sv(n.eg, cmd.gain, "external command gain")
        sv(n.ol, m.open_loop, "the active mode is open loop")
        sv(n.olg, m.gain, "open-loop gain (V per unit of command)")
        if ch.compensator and self.comp is not None:
            self.comp.state(ch)

    def feedback_expr(self, ch: ChannelInfo, sg: dict[str, str]) -> str:
        n = Names(ch.prefix, CHANNEL_FIELDS)
        fbs = [sg[f] for f in ch.mode_feedback]
        expr = fbs[-1]
        for j in range(len(fbs) - 2, -1, -1):
            expr = f"({fbs[j]} if {n.mode} == {j} else {expr})"
        return expr

    def gen_channel(self, t: int, ch: ChannelInfo, sg: dict[str, str]) -> None:
        e, h = self.emit, self.h
        c = ch.cfg
        n = Names(ch.prefix, CHANNEL_FIELDS | CHANNEL_LOCALS)
        rate = float(self.cfg.system_rate)
        dt = 1.0 / rate
        cmd = sg[c.command_signal]
        # --- command: setpoint (rate-limited toward its target) + program
        e(t, f'# control channel "{comment_text(c.name)}": command = setpoint + program')
        e(t, f"if {n.sp} != {n.spt}:")
        e(t + 1, f"if {n.sp} < {n.spt} - {n.sps}:")
        e(t + 2, f"{n.sp} += {n.sps}")
        e(t + 1, f"elif {n.sp} > {n.spt} + {n.sps}:")
        e(t + 2, f"{n.sp} -= {n.sps}")
        e(t + 1, "else:")
        e(t + 2, f"{n.sp} = {n.spt}")
        e(t, f"if {h.run} == {RUN} and {n.src}:")
        self.note("RUN and a command generator")
        e(t + 1, f"if {n.src} == {SRC_RAMP}:")
        self.note("SRC_RAMP")
        e(t + 2, f"{n.ri} += 1.0")
        e(t + 2, f"if {n.ri} >= {n.rn}:")
        e(t + 3, f"{n.prog} = {n.rt}")
        e(t + 3, f"{n.src} = {SRC_HOLD}")
        e(t + 3, f"{n.rdone} = {n.rid}")
        e(t + 2, "else:")
        e(t + 3, f"{n.prog} = {n.r0} + {n.rd} * ({n.ri} / {n.rn})")
        e(t + 1, f"elif {n.src} == {SRC_CYCLIC}:")
        self.note("SRC_CYCLIC")
        e(t + 2, f"if {n.gt} >= {n.gn}:")
        e(t + 3, f"{n.prog} = 0.0")
        e(t + 3, f"{n.src} = {SRC_HOLD}")
        e(t + 2, "else:")
        e(t + 3, f"_ph = _sin({n.gt} * {n.gw})")
        e(t + 3, f"if {n.gs} == 0:")
        e(t + 4, f"{n.prog} = {n.ga} * _ph")
        e(t + 3, f"elif {n.gs} == 1:")
        e(t + 4, f"{n.prog} = {n.ga} * {TWO_OVER_PI!r} * _asin(_ph)")
        e(t + 3, "else:")
        e(t + 4, f"{n.prog} = {n.ga} if _ph >= 0.0 else -{n.ga}")
        e(t + 3, f"{n.gt} += 1.0")
        e(t + 1, f"elif {n.src} == {SRC_TABLE}:")
        self.note("SRC_TABLE (segments, profile)")
        e(t + 2, f"_ntt = len({n.tt})")
        e(t + 2, f"if {n.trep} and _ntt > 1 and {n.gt} >= {n.tt}[-1]:")
        e(t + 3, f"{n.gt} -= {n.tt}[-1] - {n.tt}[0]")
        e(t + 3, f"{n.ti} = 0")
        e(t + 2, f"while {n.ti} + 1 < _ntt and {n.gt} >= {n.tt}[{n.ti} + 1]:")
        e(t + 3, f"{n.ti} += 1")
        e(t + 2, f"if {n.ti} + 1 >= _ntt:")
        e(t + 3, f"{n.prog} = {n.tv}[-1]")
        e(t + 3, f"{n.src} = {SRC_HOLD}")
        e(t + 2, "else:")
        e(t + 3, f"_t0 = {n.tt}[{n.ti}]")
        e(t + 3, f"_v0 = {n.tv}[{n.ti}]")
        e(t + 3, f"{n.prog} = _v0 + ({n.tv}[{n.ti} + 1] - _v0) * (({n.gt} - _t0) / "
                 f"({n.tt}[{n.ti} + 1] - _t0))")
        e(t + 3, f"{n.gt} += 1.0")
        e(t + 1, f"elif {n.src} == {SRC_EXTERNAL}:")
        self.note("SRC_EXTERNAL")
        if c.command.type == "external":
            e(t + 2, f"{n.prog} = {n.eg} * {sg[c.command.signal]}")
        else:
            e(t + 2, "pass")
        e(t, f"{cmd} = {n.sp} + {n.prog}")
        # --- PIDF on the active mode's feedback
        fb = self.feedback_expr(ch, sg)
        out = sg[c.output]
        e(t, "# PIDF on the active control mode's feedback -> valve Output")
        e(t, f"{n.fb} = {fb}")
        loop_cmd = cmd  # what the loop closes on: the command, or the compensated command
        if ch.compensated:
            cc = sg[ch.compensated]
            if ch.compensator and self.comp is not None:
                self.comp.emit(t, ch, cmd, n.fb, cc, sg.get(ch.force or ""),
                               [sg[x] for x in ch.comp_signals])
                loop_cmd = cc
            else:
                e(t, f"{cc} = {cmd}")
        e(t, f"{n.e} = {loop_cmd} - {n.fb}")
        e(t, f"{sg[c.error_signal]} = {n.e}")
        if any(md.open_loop for md in c.modes):
            e(t, f"if {n.ol}:")  # open loop: Output = gain x command, no feedback, no PIDF
            e(t + 1, f"{out} = {n.pol} * ({n.olg} * {loop_cmd}) + {n.bal}")
            e(t + 1, f"if {out} > {VALVE_LIMIT!r}:")
            e(t + 2, f"{out} = {VALVE_LIMIT!r}")
            e(t + 1, f"elif {out} < {-VALVE_LIMIT!r}:")
            e(t + 2, f"{out} = {-VALVE_LIMIT!r}")
            e(t, f"elif {n.fb} != {n.fb}:")
        else:
            e(t, f"if {n.fb} != {n.fb}:")  # INVALID feedback: valve at null, loop frozen
        e(t + 1, f"{out} = {n.bal}")
        e(t, "else:")
        t2 = t + 1
        e(t2, f"if {n.first}:")
        e(t2 + 1, f"{n.fbp} = {n.fb}")
        e(t2 + 1, f"{n.cmdp} = {loop_cmd}")
        e(t2 + 1, f"{n.first} = False")
        e(t2, f"{n.u} = {n.P} * {n.e} + {n.i} - {n.D} * (({n.fb} - {n.fbp}) * {rate!r}) + "
              f"{n.F} * (({loop_cmd} - {n.cmdp}) * {rate!r})")
        e(t2, f"{n.fbp} = {n.fb}")
        e(t2, f"{n.cmdp} = {loop_cmd}")
        e(t2, f"if {n.I} and {h.p} > 0.0:")  # integrate only with hydraulic pressure
        e(t2 + 1, f"_it = {n.i} + {n.I} * {n.e} * {dt!r}")
        e(t2 + 1, f"_ut = {n.u} + (_it - {n.i})")
        e(t2 + 1, f"if not ((_ut > {n.uhi} and _it > {n.i}) or (_ut < {n.ulo} and _it < {n.i})):")
        e(t2 + 2, f"{n.i} = _it")  # anti-windup: integrate unless it drives into saturation
        e(t2 + 2, f"{n.u} = _ut")
        if any(m.lowpass > 0 for m in c.modes):
            e(t2, f"if {n.flt}:")
            e(t2 + 1, f"{n.lp} += {n.a} * ({n.u} - {n.lp})")
            e(t2 + 1, f"{n.u} = {n.lp}")
        e(t2, f"{out} = {n.pol} * {n.u} + {n.bal}")
        e(t2, f"if {out} > {VALVE_LIMIT!r}:")
        e(t2 + 1, f"{out} = {VALVE_LIMIT!r}")
        e(t2, f"elif {out} < {-VALVE_LIMIT!r}:")
        e(t2 + 1, f"{out} = {-VALVE_LIMIT!r}")

    def gen_sensor(self, t: int, i: int, sg: dict[str, str]) -> None:
        e = self.emit
        s = self.cfg.sensors[i]
        n = Names(sensor_prefix(i), SENSOR_FIELDS)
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
        e(t, f'# sensor {s.key}: "{comment_text(s.input)}" -> "{comment_text(s.signal)}"')
        src = sg[s.input]
        expr = src if s.gain == 1.0 else f"({src} * {py_literal(s.gain)})"
        e(t, f"_x = {expr}")
        if s.noise > 0:
            e(t, f"if {n.ni} >= {NoiseSource.BLOCK}:")
            e(t + 1, f"{n.nb} = {n.g}.block()")
            e(t + 1, f"{n.ni} = 0")
            e(t, f"_x += {n.nb}[{n.ni}] * {py_literal(s.noise)}")
            e(t, f"{n.ni} += 1")
        if lsb > 0:
            e(t, "if _x - _x == 0.0:")
            e(t + 1, f"_x = _round(_x / {py_literal(lsb)}) * {py_literal(lsb)}")
        if math.isfinite(hi):
            e(t, f"if _x > {py_literal(hi)}:")
            e(t + 1, f"_x = {py_literal(hi)}")
        if math.isfinite(lo):
            e(t, f"if _x < {py_literal(lo)}:")
            e(t + 1, f"_x = {py_literal(lo)}")
        e(t, f"{sg[s.signal]} = _x - {n.off}")

    def gen_unit(self, t: int, u: UnitInfo, sg: dict[str, str]) -> None:
        e = self.emit
        unit: CalcUnit = u.result.unit
        n = Names(u.prefix, UNIT_FIELDS)
        e(t, f"if {n.on}:")
        e(t + 1, "try:")
        e(t + 2, f'# calculated signal "{comment_text(u.name)}" '
                 f"({comment_text(str(unit.filename))})")
        last: Span | None = None
        for indent, code, span in unit.lines:
            e(t + 2 + indent, code)
            last = span or last  # a line the compiler added belongs to the statement before
            if last is not None:
                self.spans[len(self.lines)] = (u.index, last)  # 1-based line number
        if not unit.lines:
            e(t + 2, "pass")
        for handler, what in (("_Fault as _f", "_f.args[0]"), ("Exception as _f", "_f")):
            e(t + 1, f"except {handler}:")
            e(t + 2, f"{n.on} = False")
            for w in u.writes:
                e(t + 2, f"{sg[w]} = _nan")
            e(t + 2, f"_ev.append(({EV_FAULT}, {u.index}, {what}, _k))")
        # clip results to the fullscale of signals that have one
        for w in u.writes:
            sig = self.signals[w]
            if math.isfinite(sig.max):
                e(t + 1, f"if {sg[w]} > {py_literal(sig.max)}:")
                e(t + 2, f"{sg[w]} = {py_literal(sig.max)}")
            if math.isfinite(sig.min):
                e(t + 1, f"if {sg[w]} < {py_literal(sig.min)}:")
                e(t + 2, f"{sg[w]} = {py_literal(sig.min)}")

    def gen_limit(self, t: int, i: int, lim, sg: dict[str, str]) -> None:
        e = self.emit
        n = Names(limit_prefix(i), LIMIT_FIELDS)
        v = sg[lim.signal]
        for side, op, bound, action in (("u", ">", "up", lim.upper_action),
                                        ("l", "<", "lo", lim.lower_action)):
            if (side == "u" and lim.upper is None) or (side == "l" and lim.lower is None):
                continue
            bound, tripped = getattr(n, bound), getattr(n, "t" + side)
            kind = "upper" if side == "u" else "lower"
            e(t, f'# limit {lim.key} on "{comment_text(lim.signal)}": {kind} -> '
                 f"{comment_text(action)}")
            e(t, f"if {v} {op} {bound} and {n.on} and not {tripped}:")
            e(t + 1, f"{tripped} = True")
            self.gen_action(t + 1, action, sg)
            e(t + 1, f"_ev.append(({EV_LIMIT}, {i}, {1 if side == 'u' else -1}, _k))")
