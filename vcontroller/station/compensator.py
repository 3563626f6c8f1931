"""Delay compensation inside the station's tick (docs/compensation.md).

A ``[compensator]`` acts on the command of every control channel a hybrid port drives: the
port's ramp output ("<ch> Command") goes in, "<ch> Compensated Command" comes out, and the
channel's PIDF (or open-loop gain) closes on the compensated command.  The laws are the ones of
plant-models.md §1.5 and §3.3; each is generated as plain float arithmetic into the tick
(station/codegen.py), with its state in the station's state list like every other part, so a
compensator costs a few multiplications per tick and type "none" costs nothing.

Every law starts from its input on its first tick (histories filled with the command), so a
compensator switched on at a command far from zero makes no jump; a control-mode change starts
it again the same way.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from vcontroller.station.layout import Names

if TYPE_CHECKING:
    from vcontroller.station.codegen import TickGenerator
    from vcontroller.station.signals import ChannelInfo
    from vcontroller.station.typed import CompensatorCfg

__all__ = [
    "ATS_BOUNDS",
    "ATS_RATES",
    "BENCHMARK_LEAD",
    "COMP_FIELDS",
    "COMP_FIRST",
    "CompensatorCode",
    "ats_update",
    "compensated_signal",
    "extra_signals",
    "lagrange_weights",
    "tustin_lead",
]

# the benchmark's lead G_T(s) = (b s + c) / (s + c) (plant-models.md §1.5)
BENCHMARK_LEAD = (50.8316, 8570.40)
# ATS (plant-models.md §3.3, CSvRTHS defaults): bounds of a0, a1 (s), a2 (s^2) and their
# largest rate of change per second
ATS_BOUNDS = ((0.7, 1.3), (0.0, 0.08), (0.0, 0.0032))
ATS_RATES = (2.0, 0.05, 0.001)
ATS_RIDGE = 1e-6  # relative pull toward the current estimate: a direction the window does not
# excite (a sine makes x and its 2nd rate collinear) keeps its value instead of drifting
BUTTER_ORDER = 6
COMP_FIRST = "kf"  # the field a control-mode change sets to start the law again

COMP_FIELDS = frozenset({
    "kf",  # first tick of the compensator: histories start at the command
    "kx1", "kx2", "kx3",  # the command 1, 2, 3 ticks ago
    "ky1",  # last output (benchmark lead)
    "kal", "kti", "kin", "kfb",  # adaptive inverse: alpha, tracking indicator, its integral,
    # last feedback
    "kF1", "klp",  # force-rate: last force, filtered force rate
    "ka0", "ka1", "ka2", "kc1", "kmp", "kmv",  # ats: coefficients, last output, last filtered
    # feedback and its rate
    "kbx", "kbv", "kba", "kbc", "kbi", "kbn", "kcnt",  # ats window buffers, index, fill, counter
    "ks00", "ks01", "ks02", "ks11", "ks12", "ks22", "ksc0", "ksc1", "ksc2",  # ats sums
    *(f"kz{w}{j}" for w in "mc" for j in range(2 * (BUTTER_ORDER // 2))),  # Butterworth states
})


def compensated_signal(channel: str) -> str:
    """The signal a channel's loop closes on when a compensator runs."""
    return f"{channel} Compensated Command"


def extra_signals(channel: str, comp: CompensatorCfg, unit: str, force_unit: str
                  ) -> list[tuple[str, str, str]]:
    """(name, dimension, unit) of the signals that show a law's inner values."""
    if comp.type == "inverse" and comp.adaptive:
        return [(f"{channel} Compensator Alpha", "Unitless", ""),
                (f"{channel} Tracking Indicator", "Unitless", f"{unit}^2" if unit else "")]
    if comp.type == "ats":
        return [(f"{channel} Compensator a0", "Unitless", ""),
                (f"{channel} Compensator a1", "Time", "s"),
                (f"{channel} Compensator a2", "Unitless", "s^2")]
    if comp.type == "force-rate":
        return [(f"{channel} Force Rate", "Unitless", f"{force_unit}/s" if force_unit else "")]
    return []


def lagrange_weights(order: int, alpha: float) -> list[float]:
    """Weights c_j of x(k + alpha) = sum c_j x(k - j), j = 0..order (Horiuchi et al. 1999).

    The Lagrange polynomial through the last order + 1 samples, evaluated alpha ticks ahead;
    at alpha = 0 the weights are exactly (1, 0, ...).
    """
    out = []
    for j in range(order + 1):
        w = 1.0
        for m in range(order + 1):
            if m != j:
                w *= (alpha + m) / (m - j)
        out.append(w)
    return out


def tustin_lead(rate: float) -> tuple[float, float, float]:
    """(b0, b1, a1) of the benchmark lead by Tustin at ``rate``: y = b0 x + b1 x1 - a1 y1."""
    b, c = BENCHMARK_LEAD
    k = 2.0 * rate
    den = k + c
    return (b * k + c) / den, (c - b * k) / den, (c - k) / den


def _solve3(m: list[list[float]], r: list[float]) -> list[float] | None:
    """Gaussian elimination with partial pivoting; None when singular or not finite."""
    a = [[*row, r[i]] for i, row in enumerate(m)]
    for col in range(3):
        piv = max(range(col, 3), key=lambda i: abs(a[i][col]))
        if not abs(a[piv][col]) > 0.0:
            return None
        a[col], a[piv] = a[piv], a[col]
        for i in range(col + 1, 3):
            f = a[i][col] / a[col][col]
            for j in range(col, 4):
                a[i][j] -= f * a[col][j]
    x = [0.0, 0.0, 0.0]
    for i in (2, 1, 0):
        x[i] = (a[i][3] - sum(a[i][j] * x[j] for j in range(i + 1, 3))) / a[i][i]
    return x if all(math.isfinite(v) for v in x) else None


def ats_update(s00: float, s01: float, s02: float, s11: float, s12: float, s22: float,
               c0: float, c1: float, c2: float, a0: float, a1: float, a2: float,
               seconds: float) -> tuple[float, float, float]:
    """One ATS step: least squares of the command on [x_m, x_m', x_m''] over the window.

    A small ridge toward the current values keeps directions the window does not excite;
    each coefficient then moves by at most ``ATS_RATES`` x ``seconds`` and stays inside
    ``ATS_BOUNDS`` (plant-models.md §3.3).  A degenerate window changes nothing.
    """
    cur = (a0, a1, a2)
    if not (s00 > 0.0 and s11 >= 0.0 and s22 >= 0.0):
        return cur
    d = (s00 * ATS_RIDGE, s11 * ATS_RIDGE, s22 * ATS_RIDGE)
    m = [[s00 + d[0], s01, s02], [s01, s11 + d[1], s12], [s02, s12, s22 + d[2]]]
    sol = _solve3(m, [c0 + d[0] * a0, c1 + d[1] * a1, c2 + d[2] * a2])
    if sol is None:
        return cur
    out = []
    for new, old, (lo, hi), rate in zip(sol, cur, ATS_BOUNDS, ATS_RATES, strict=True):
        step = rate * seconds
        new = min(max(new, old - step), old + step)
        out.append(min(max(new, lo), hi))
    return out[0], out[1], out[2]


def _butter_sos(cutoff: float, rate: float) -> list[tuple[float, ...]]:
    """The ATS derivative filter: a 6th-order Butterworth low-pass as second-order sections."""
    from scipy.signal import butter  # build time only, for ats

    return [tuple(float(v) for v in s) for s in butter(BUTTER_ORDER, cutoff, fs=rate,
                                                        output="sos")]


def _lit(v: float) -> str:
    return repr(float(v))


class CompensatorCode:
    """Generates one compensator's state and tick code for each channel it acts on."""

    def __init__(self, gen: TickGenerator, comp: CompensatorCfg):
        self.gen = gen
        self.comp = comp
        self.rate = float(gen.cfg.system_rate)
        self.sos = (_butter_sos(comp.cutoff, self.rate)
                    if comp.type == "ats" and comp.cutoff > 0 else [])
        if comp.type == "ats":
            gen.ns["_ats_update"] = ats_update

    def gain(self, ch: ChannelInfo) -> float:
        """force-rate: the channel's own gain from ``gains`` (port DOF order), else ``gain``.

        One gain cannot suit DOFs in different units (mm and kN against rad and kN*mm), so
        ``gains`` gives each port DOF its own (docs/compensation.md).
        """
        if not self.comp.gains:
            return self.comp.gain
        order = self.gen.cfg.compensated_channels()
        return self.comp.gains[order.index(ch.cfg.name)]

    def names(self, ch: ChannelInfo) -> Names:
        return Names(ch.prefix, COMP_FIELDS)

    def state(self, ch: ChannelInfo) -> None:
        """The law's slots, named for the dump (``vcontroller check --dump-source``)."""
        comp, k = self.comp, self.names(ch)
        what = f'compensator ({comp.type}) of control channel "{ch.cfg.name}"'

        def sv(field: str, value, note: str) -> None:
            self.gen.state_var(getattr(k, field), value, f"{what}: {note}")

        sv("kf", True, "first tick")
        typ = comp.type
        hist = {"polynomial": comp.order, "inverse": 2 if comp.adaptive else 1, "ats": 2,
                "feedforward": 3, "benchmark": 1}.get(typ, 0)
        for j in range(1, hist + 1):
            sv(f"kx{j}", 0.0, f"command {j} tick(s) ago")
        if typ == "benchmark":
            sv("ky1", 0.0, "last output")
        if typ == "inverse" and comp.adaptive:
            sv("kal", comp.alpha, "alpha")
            sv("kti", 0.0, "tracking indicator")
            sv("kin", 0.0, "integral of the tracking indicator")
            sv("kfb", 0.0, "last feedback")
        if typ == "force-rate":
            sv("kF1", 0.0, "last force")
            sv("klp", 0.0, "filtered force rate")
        if typ == "ats":
            n = max(8, round(comp.window * self.rate))
            init = (1.0, comp.delay, comp.delay * comp.delay / 2.0)
            for j, (v, (lo, hi)) in enumerate(zip(init, ATS_BOUNDS, strict=True)):
                sv(f"ka{j}", min(max(v, lo), hi), f"a{j}")
            sv("kc1", 0.0, "last output")
            sv("kmp", 0.0, "last filtered feedback")
            sv("kmv", 0.0, "last rate of the filtered feedback")
            for f, note in (("kbx", "feedback"), ("kbv", "its rate"), ("kba", "its 2nd rate"),
                            ("kbc", "command")):
                sv(f, [0.0] * n, f"window of the filtered {note}")
            sv("kbi", 0, "window index")
            sv("kbn", 0, "window ticks filled")
            sv("kcnt", 0, "ticks since the last update")
            for f in ("ks00", "ks01", "ks02", "ks11", "ks12", "ks22", "ksc0", "ksc1", "ksc2"):
                sv(f, 0.0, "window sum " + f[2:])
            for j in range(2 * len(self.sos)):
                sv(f"kzm{j}", 0.0, "Butterworth state (feedback)")
                sv(f"kzc{j}", 0.0, "Butterworth state (command)")

    def emit(self, t: int, ch: ChannelInfo, x: str, fb: str, out: str,
             force: str | None, extra: list[str]) -> None:
        """Tick code: ``out`` from the command ``x`` (and the feedback ``fb``, the force)."""
        e, comp, k = self.gen.emit, self.comp, self.names(ch)
        r = self.rate
        e(t, f"# compensator ({comp.type}): command -> compensated command "
             "(docs/compensation.md)")
        typ = comp.type
        if typ == "polynomial":
            w = lagrange_weights(comp.order, comp.delay * r)
            hs = [f"k{x1}" for x1 in ("x1", "x2", "x3")[: comp.order]]
            e(t, f"if {k.kf}:")
            e(t + 1, " = ".join(getattr(k, h) for h in hs) + f" = {x}")
            e(t + 1, f"{k.kf} = False")
            terms = [f"{_lit(w[0])} * {x}"] + [f"{_lit(c)} * {getattr(k, h)}"
                                               for c, h in zip(w[1:], hs, strict=True) if c]
            e(t, f"{out} = " + (x if w[0] == 1.0 and len(terms) == 1 else " + ".join(terms)))
            for j in range(len(hs) - 1, 0, -1):
                e(t, f"{getattr(k, hs[j])} = {getattr(k, hs[j - 1])}")
            e(t, f"{k.kx1} = {x}")
        elif typ == "inverse" and not comp.adaptive:
            a = comp.alpha
            e(t, f"if {k.kf}:")
            e(t + 1, f"{k.kx1} = {x}")
            e(t + 1, f"{k.kf} = False")
            e(t, f"{out} = " + (x if a == 1.0 else
                                f"{_lit(a)} * {x} - {_lit(a - 1.0)} * {k.kx1}"))
            e(t, f"{k.kx1} = {x}")
        elif typ == "inverse":
            self._adaptive_inverse(t, k, x, fb, out, extra)
        elif typ == "feedforward":
            a0, a1, a2, a3 = comp.a
            e(t, f"if {k.kf}:")
            e(t + 1, f"{k.kx1} = {k.kx2} = {k.kx3} = {x}")
            e(t + 1, f"{k.kf} = False")
            terms = []
            if a0:
                terms.append(f"{_lit(a0)} * {x}")
            if a1:
                terms.append(f"{_lit(a1 * r)} * ({x} - {k.kx1})")
            if a2:
                terms.append(f"{_lit(a2 * r * r)} * ({x} - 2.0 * {k.kx1} + {k.kx2})")
            if a3:
                terms.append(f"{_lit(a3 * r ** 3)} * ({x} - 3.0 * {k.kx1} + 3.0 * {k.kx2} - "
                             f"{k.kx3})")
            e(t, f"{out} = " + (" + ".join(terms) if terms else "0.0"))
            e(t, f"{k.kx3} = {k.kx2}")
            e(t, f"{k.kx2} = {k.kx1}")
            e(t, f"{k.kx1} = {x}")
        elif typ == "benchmark":
            b0, b1, a1 = tustin_lead(r)
            e(t, f"if {k.kf}:")
            e(t + 1, f"{k.kx1} = {k.ky1} = {x}")
            e(t + 1, f"{k.kf} = False")
            e(t, f"{out} = {_lit(b0)} * {x} + {_lit(b1)} * {k.kx1} - {_lit(a1)} * {k.ky1}")
            e(t, f"{k.kx1} = {x}")
            e(t, f"{k.ky1} = {out}")
        elif typ == "force-rate":
            self._force_rate(t, ch, k, x, out, force, extra)
        elif typ == "ats":
            self._ats(t, k, x, fb, out, extra)
        else:  # pragma: no cover - validated in typed.py
            raise AssertionError(typ)

    def _adaptive_inverse(self, t: int, k: Names, x: str, fb: str, out: str,
                          extra: list[str]) -> None:
        """Chen & Ricles (2010): alpha = alpha0 + kp TI + ki integral(TI), bounded.

        TI (Mercan & Ricles 2007, plant-models.md §3.2) compares the command one tick back
        with the feedback read now (its response), so a loop without lag gives TI = 0.  Its
        sign is taken so that a lagging actuator gives TI > 0 (the area the synchronisation
        subspace plot encloses, x_t dx_m - x_m dx_t summed), and alpha then grows.
        """
        e, comp = self.gen.emit, self.comp
        dt = 1.0 / self.rate
        e(t, f"if {k.kf}:")
        e(t + 1, f"{k.kx1} = {k.kx2} = {x}")
        e(t + 1, f"{k.kfb} = {fb}")
        e(t + 1, f"{k.kf} = False")
        e(t, f"if {fb} == {fb} and {k.kfb} == {k.kfb}:")  # INVALID feedback: no adaptation
        e(t + 1, f"{k.kti} += 0.5 * ({k.kx1} + {k.kx2}) * ({fb} - {k.kfb}) - 0.5 * ({fb} + "
                 f"{k.kfb}) * ({k.kx1} - {k.kx2})")
        e(t + 1, f"_cin = {k.kin} + {k.kti} * {_lit(dt)}")
        e(t + 1, f"_cal = {_lit(comp.alpha)} + {_lit(comp.kp)} * {k.kti} + {_lit(comp.ki)} * _cin")
        e(t + 1, f"if _cal > {_lit(comp.alpha_max)}:")
        e(t + 2, f"{k.kal} = {_lit(comp.alpha_max)}")
        e(t + 1, f"elif _cal < {_lit(comp.alpha_min)}:")
        e(t + 2, f"{k.kal} = {_lit(comp.alpha_min)}")
        e(t + 1, "elif _cal == _cal:")  # inside the bounds: integrate (anti-windup)
        e(t + 2, f"{k.kal} = _cal")
        e(t + 2, f"{k.kin} = _cin")
        e(t, f"{k.kfb} = {fb}")
        e(t, f"{out} = {k.kal} * {x} - ({k.kal} - 1.0) * {k.kx1}")
        e(t, f"{k.kx2} = {k.kx1}")
        e(t, f"{k.kx1} = {x}")
        e(t, f"{extra[0]} = {k.kal}")
        e(t, f"{extra[1]} = {k.kti}")

    def _force_rate(self, t: int, ch: ChannelInfo, k: Names, x: str, out: str,
                    force: str | None, extra: list[str]) -> None:
        """command + gain x low-passed d(force)/dt (rehearsal-paper.md, method 2)."""
        e, comp, r = self.gen.emit, self.comp, self.rate
        if force is None:  # a channel without a port DOF force: nothing to follow
            e(t, f"{out} = {x}")
            e(t, f"{extra[0]} = 0.0")
            return
        e(t, f"_cF = {force}")
        e(t, f"if {k.kf}:")
        e(t + 1, f"{k.kF1} = _cF")
        e(t + 1, f"{k.kf} = False")
        e(t, f"if _cF == _cF and {k.kF1} == {k.kF1}:")  # INVALID force: hold the correction
        rate_expr = f"(_cF - {k.kF1}) * {_lit(r)}"
        if comp.cutoff > 0:
            a = 1.0 - math.exp(-2.0 * math.pi * comp.cutoff / r)
            e(t + 1, f"{k.klp} += {_lit(a)} * ({rate_expr} - {k.klp})")
        else:
            e(t + 1, f"{k.klp} = {rate_expr}")
        e(t, f"{k.kF1} = _cF")
        e(t, f"{out} = {x} + {_lit(self.gain(ch))} * {k.klp}")
        e(t, f"{extra[0]} = {k.klp}")

    def _sos(self, t: int, k: Names, which: str, src: str, dst: str) -> None:
        """``dst`` = the Butterworth of ``src`` (direct form II transposed sections)."""
        e = self.gen.emit
        cur = src
        for j, (b0, b1, b2, _a0, a1, a2) in enumerate(self.sos):
            z0, z1 = getattr(k, f"kz{which}{2 * j}"), getattr(k, f"kz{which}{2 * j + 1}")
            e(t, f"_cy = {_lit(b0)} * {cur} + {z0}")
            e(t, f"{z0} = {_lit(b1)} * {cur} - {_lit(a1)} * _cy + {z1}")
            e(t, f"{z1} = {_lit(b2)} * {cur} - {_lit(a2)} * _cy")
            e(t, f"{dst} = _cy")
            cur = dst
        if not self.sos:
            e(t, f"{dst} = {src}")

    def _ats(self, t: int, k: Names, x: str, fb: str, out: str, extra: list[str]) -> None:
        """Chae et al. (2013): command = a0 x + a1 x' + a2 x'', [a0 a1 a2] by windowed LS."""
        e, comp, r = self.gen.emit, self.comp, self.rate
        n = max(8, round(comp.window * r))
        e(t, f"if {k.kf}:")
        e(t + 1, f"{k.kx1} = {k.kx2} = {k.kc1} = {x}")
        e(t + 1, f"{k.kf} = False")
        e(t, f"if {fb} == {fb}:")  # INVALID feedback: no adaptation
        t1 = t + 1
        # the command of the last tick and the feedback read now (its response), filtered alike
        self._sos(t1, k, "m", fb, "_cx")
        self._sos(t1, k, "c", k.kc1, "_cc")
        e(t1, f"if {k.kbn} == 0:")
        e(t1 + 1, f"{k.kmp} = _cx")
        e(t1, f"_cv = (_cx - {k.kmp}) * {_lit(r)}")
        e(t1, f"_ca = (_cv - {k.kmv}) * {_lit(r)} if {k.kbn} > 1 else 0.0")
        e(t1, f"{k.kmp} = _cx")
        e(t1, f"{k.kmv} = _cv")
        e(t1, f"_ci = {k.kbi}")
        e(t1, f"_ox = {k.kbx}[_ci]")
        e(t1, f"_ov = {k.kbv}[_ci]")
        e(t1, f"_oa = {k.kba}[_ci]")
        e(t1, f"_oc = {k.kbc}[_ci]")
        for s, p, q in (("ks00", "x", "x"), ("ks01", "x", "v"), ("ks02", "x", "a"),
                        ("ks11", "v", "v"), ("ks12", "v", "a"), ("ks22", "a", "a"),
                        ("ksc0", "c", "x"), ("ksc1", "c", "v"), ("ksc2", "c", "a")):
            e(t1, f"{getattr(k, s)} += _c{p} * _c{q} - _o{p} * _o{q}")
        e(t1, f"{k.kbx}[_ci] = _cx")
        e(t1, f"{k.kbv}[_ci] = _cv")
        e(t1, f"{k.kba}[_ci] = _ca")
        e(t1, f"{k.kbc}[_ci] = _cc")
        e(t1, f"{k.kbi} = _ci + 1 if _ci < {n - 1} else 0")
        e(t1, f"if {k.kbn} < {n}:")
        e(t1 + 1, f"{k.kbn} += 1")
        e(t1, f"{k.kcnt} += 1")
        e(t1, f"if {k.kcnt} >= {comp.update}:")
        e(t1 + 1, f"{k.kcnt} = 0")
        e(t1 + 1, f"if {k.kbn} >= {n} and _fabs({fb}) > {_lit(comp.threshold)}:")
        sums = ", ".join(getattr(k, s) for s in ("ks00", "ks01", "ks02", "ks11", "ks12",
                                                  "ks22", "ksc0", "ksc1", "ksc2"))
        e(t1 + 2, f"_cr = _ats_update({sums}, {k.ka0}, {k.ka1}, {k.ka2}, "
                  f"{_lit(comp.update / r)})")
        for j in range(3):  # one assignment each: the tick stores back what it rebinds
            e(t1 + 2, f"{getattr(k, f'ka{j}')} = _cr[{j}]")
        e(t, f"{out} = {k.ka0} * {x} + {k.ka1} * (({x} - {k.kx1}) * {_lit(r)}) + {k.ka2} * "
             f"(({x} - 2.0 * {k.kx1} + {k.kx2}) * {_lit(r * r)})")
        e(t, f"{k.kx2} = {k.kx1}")
        e(t, f"{k.kx1} = {x}")
        e(t, f"{k.kc1} = {out}")
        for j in range(3):
            e(t, f"{extra[j]} = {getattr(k, f'ka{j}')}")
