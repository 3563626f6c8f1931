"""Tune one control channel: measure on the station, fit the plant, design, verify.

1. Measure (fast clock), as the 793's tuning panel does: a square wave (the step response a
   technician reads) and a sine sweep through the channel's table command source.  If the loop
   is unstable with its gains (it trips or diverges), P is halved until it holds.
2. Fit the plant valve Output -> feedback (vcontroller/tune/plantfit.py): from the sweep's
   FRF, then refined until the loop model replays the measured square wave, ramp and sweep.
3. Design P, I, D and the forward-loop filter on the exact discrete loop
   (vcontroller/tune/loop.py): the widest bandwidth whose step and 0.05 s ramp overshoot stay
   at the target and whose margins hold (python-control checks the one chosen).  F stays 0: a
   feed-forward on the command's rate kicks the valve at every square-wave edge.
4. Verify on a fresh copy of the station with the new gains (step, ramp, sweep); while its
   measured overshoot exceeds the target, lower P and verify again.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vcontroller.api import Station
from vcontroller.ident.characterize import CharacterizeError
from vcontroller.ident.data import IdentError
from vcontroller.ident.excitation import make_excitation
from vcontroller.station.control import StationError
from vcontroller.tune import loop as lp
from vcontroller.tune import measure
from vcontroller.tune.plantfit import fit_plant, indirect_frf, refine_in_loop

__all__ = [
    "FREQS_HZ", "FULL_SCALE_SHARE", "MIN_GM_DB", "MIN_PM_DEG", "SMOOTH_TICKS", "SQUARE_HZ",
    "SWEEP_BAND", "SWEEP_S", "VERIFY_ITERS", "Figures", "Target", "TuneError", "TuneResult",
    "design", "gain_overrides", "mode_key", "predict", "tune",
]

SWEEP_S = 4.0
SWEEP_BAND = (1.0, 150.0)
SQUARE_HZ = 2.0
MIN_GM_DB = 6.0  # the least gain margin a design may have
MIN_PM_DEG = 30.0  # ... and phase margin, unless --phase-margin asks for more
VERIFY_ITERS = 6
RAMP_REPEATS = 4  # verification ramps averaged
FULL_SCALE_SHARE = 0.002  # default test amplitude: 0.2 % of the feedback's full-scale span


class TuneError(Exception):
    """The channel cannot be tuned, or the target cannot be met: the message says why."""


@dataclass
class Target:
    overshoot_pct: float = 5.0
    bandwidth_hz: float | None = None
    phase_margin_deg: float | None = None

    def check(self, integrator: bool) -> None:
        if not (math.isfinite(self.overshoot_pct) and self.overshoot_pct >= 0):
            raise TuneError(f"--overshoot must be a percentage >= 0, not {self.overshoot_pct:g}")
        if self.overshoot_pct == 0 and integrator:
            raise TuneError("--overshoot 0 with an integrator (I > 0): a loop with an "
                            "integrator on an integrating plant always overshoots a step; "
                            "allow some overshoot or set I = 0")
        if self.bandwidth_hz is not None and not (math.isfinite(self.bandwidth_hz)
                                                  and self.bandwidth_hz > 0):
            raise TuneError(f"--bandwidth must be a positive frequency, not "
                            f"{self.bandwidth_hz:g} Hz")
        if self.phase_margin_deg is not None and not (0 < self.phase_margin_deg < 90):
            raise TuneError(f"--phase-margin must be between 0 and 90 degrees, not "
                            f"{self.phase_margin_deg:g}")


@dataclass
class Figures:
    """Before/after figures of one loop (measured on the station or predicted by the model)."""

    overshoot_pct: float  # of a step (the square wave's first edge)
    ramp_overshoot_pct: float  # of the 0.05 s ramp
    rise_ms: float
    bandwidth_hz: float | None
    gain_margin_db: float
    phase_margin_deg: float
    delay_ms: float  # lag of the feedback behind the ramp command, at half its height
    sensitivity_peak: float | None = None

    def as_dict(self) -> dict[str, Any]:
        def clean(v):
            return None if v is None or not math.isfinite(v) else round(float(v), 4)

        return {k: clean(getattr(self, k)) for k in (
            "overshoot_pct", "ramp_overshoot_pct", "rise_ms", "bandwidth_hz", "gain_margin_db",
            "phase_margin_deg", "delay_ms", "sensitivity_peak")}


@dataclass
class TuneResult:
    channel: str
    mode: str
    unit: str
    before: lp.Gains
    after: lp.Gains
    plant: lp.Plant
    measured_before: Figures
    predicted: Figures
    measured_after: Figures
    amplitude: float
    iterations: int
    measured_at_P: float
    notes: list[str] = field(default_factory=list)
    square_before: tuple[np.ndarray, np.ndarray] | None = None
    square_after: tuple[np.ndarray, np.ndarray] | None = None

    def to_json(self) -> dict[str, Any]:
        m = self.measured_after.as_dict()
        return {
            "P": self.after.P, "I": self.after.I, "D": self.after.D, "F": self.after.F,
            "lowpass_hz": self.after.lowpass,
            "overshoot_pct": m["overshoot_pct"], "bandwidth_hz": m["bandwidth_hz"],
            "gain_margin_db": m["gain_margin_db"], "phase_margin_deg": m["phase_margin_deg"],
            "delay_ms": m["delay_ms"],
            "channel": self.channel, "control_mode": self.mode, "amplitude": self.amplitude,
            "unit": self.unit, "iterations": self.iterations,
            "before": {**self.before.as_dict(), **self.measured_before.as_dict()},
            "predicted": self.predicted.as_dict(), "measured": m,
            "plant": {"num": [float(v) for v in self.plant.num],
                      "den": [float(v) for v in self.plant.den],
                      "delay_ticks": self.plant.delay_ticks, "rate_hz": self.plant.rate,
                      "convention": "Output -> feedback: z^-delay num(z^-1)/den(z^-1)"},
            "notes": self.notes,
        }


def _round(g: lp.Gains) -> lp.Gains:
    """Gains to 4 significant digits, as a technician types them (the station runs these)."""
    def r(v: float) -> float:
        return float(f"{v:.4g}")

    return lp.Gains(r(g.P), r(g.I), r(g.D), r(g.F), r(g.lowpass))


def mode_key(channel: str, mode: str, key: str) -> str:
    """The by-name --set key of a control mode's value (docs/station-file.md)."""
    return f'channels["{channel}"].modes["{mode}"].{key}'


def gain_overrides(channel: str, mode: str, g: lp.Gains) -> list[str]:
    return [f"{mode_key(channel, mode, k)}={v!r}" for k, v in g.as_dict().items()]


class _Rig:
    """Fresh station copies (a test that trips leaves its copy behind) with given overrides."""

    def __init__(self, path: str | Path, overrides: list[str], channel: str, mode: str | None):
        self.path, self.overrides, self.channel, self.mode = path, overrides, channel, mode
        self.events: list[str] = []

    def station(self, extra: list[str] = ()) -> Station:
        sets = list(self.overrides) + list(extra)
        if self.mode is not None:
            sets.append(f'channels["{self.channel}"].mode="{self.mode}"')
        try:
            return Station.from_file(self.path, overrides=sets, log=self.events.append)
        except Exception as exc:  # StationConfigError / StationBuildError: their message
            raise TuneError(str(exc)) from None


def _channel_info(st: Station, channel: str):
    try:
        ch = st.runtime.channel(channel)
    except StationError as exc:
        raise TuneError(str(exc)) from None
    mode = st.control_mode(channel)
    m = next(md for md in ch.cfg.modes if md.name == mode)
    return ch.cfg, m


def _tests(rate: int, amp: float):
    square = make_excitation("square", rate, amp, 2.0 / SQUARE_HZ, frequency=SQUARE_HZ).values
    sweep = make_excitation("sweep", rate, amp / 2, SWEEP_S, band=SWEEP_BAND).values
    ramp = lp.step_input(rate, amp, lp.RAMP_S, 0.5)
    return square, sweep, ramp


def _diverged(cap: measure.Capture, amp: float) -> bool:
    if not cap.completed or not np.all(np.isfinite(cap.feedback)):
        return True
    err = np.abs(cap.command - cap.feedback)
    h = len(err) // 4  # two cycles: four half periods, each must end settled
    ends = [err[max(0, h * (i + 1) - h // 8):h * (i + 1)] for i in range(4)]
    return bool(max(float(np.max(e)) for e in ends if len(e)) > 0.25 * amp)


def _measure_station(rig: _Rig, extra: list[str], g: lp.Gains, amp: float,
                     scale_p: float = 1.0):
    """Square, ramp and sweep on a fresh copy; (captures) or None when it is unstable."""
    st = rig.station(extra)
    square, sweep, ramp = _tests(st.system_rate, amp)
    try:
        if scale_p != 1.0:
            st.set_gains(rig.channel, P=g.P * scale_p)
        sigs = measure.prepare(st, rig.channel, rig.events)
        caps = []
        for x, post in ((square, 0), (ramp, 0), (sweep, 256)):
            c = (_play_ramps(st, sigs, x, rig.events) if x is ramp
                 else measure.play(st, sigs, x, rig.events, post=post))
            if _diverged(c, amp) if x is square else not c.completed:
                return None
            caps.append(c)
    except CharacterizeError as exc:
        raise TuneError(str(exc)) from None
    except StationError as exc:
        raise TuneError(str(exc)) from None
    return caps


FREQS_HZ = np.geomspace(0.05, 511.0, 700)  # the design's grid (scaled to the rate)
SMOOTH_TICKS = 9  # centred moving average over the sensor noise before reading a peak


def _square_step(sq: measure.Capture, amp: float, rate: float) -> lp.StepMetrics:
    """The square wave's step response as the tuning display averages it: each edge's
    response normalised by its step (the first from the held command, amp; the others from
    the level before, 2 amp) and the edges averaged, the peak read after the moving average
    (the sensor noise of one edge moves a few per cent of overshoot by a few tenths)."""
    half = round(rate / SQUARE_HZ / 2)
    edges = []
    for k in range(len(sq.command) // half):
        sign = 1.0 if k % 2 == 0 else -1.0
        start = sq.center if k == 0 else sq.center - sign * amp
        size = amp if k == 0 else 2.0 * amp
        edges.append(sign * (sq.feedback[k * half:(k + 1) * half] - start) / size)
    mean = np.mean(edges, axis=0)
    return lp.step_metrics(np.ones(half), _smooth(mean), rate, 1.0)


def _play_ramps(st: Station, sigs, ramp: np.ndarray, events: list[str]) -> measure.Capture:
    """The verification ramp played RAMP_REPEATS times, the feedback averaged (as a lab reads
    a repeated ramp on the tuning display); incomplete as soon as one play is."""
    caps = []
    for _ in range(RAMP_REPEATS):
        c = measure.play(st, sigs, ramp, events)
        caps.append(c)
        if not c.completed:
            return c
    fb = np.mean([c.feedback for c in caps], axis=0)
    return measure.Capture(caps[-1].command, caps[-1].output, fb, True, "", caps[-1].center)


def _records(g: lp.Gains, caps) -> list[tuple[lp.Gains, np.ndarray, np.ndarray]]:
    """(gains, command, feedback) about the held command of each test measured with g."""
    return [(g, c.command - c.center, c.feedback - c.center) for c in caps if c is not None]


def _smooth(y: np.ndarray) -> np.ndarray:
    k = SMOOTH_TICKS
    pad = np.pad(np.asarray(y, float), (k // 2, k // 2), mode="edge")
    return np.convolve(pad, np.ones(k) / k, mode="valid")


class _Verifier:
    """The copy of the station the new gains are verified on: built once per forward-loop
    filter (the tick function has the filter only if a mode had one when it was built), the
    gains changed in place between iterations as the console changes them; the sweep runs
    only once the square wave and the ramp meet the target."""

    def __init__(self, rig: _Rig, amp: float):
        self.rig, self.amp = rig, amp
        self.st: Station | None = None
        self.sigs = None
        self.lowpass: float | None = None

    def run(self, channel: str, mode: str, g: lp.Gains, limit: float):
        rig = self.rig
        try:
            if self.st is None or self.lowpass != g.lowpass:
                self.st = rig.station(gain_overrides(channel, mode, g))
                self.sigs = measure.prepare(self.st, channel, rig.events)
                self.lowpass = g.lowpass
            else:
                self.st.set_gains(channel, P=g.P, I=g.I, D=g.D, F=g.F)
            square, sweep, ramp = _tests(self.st.system_rate, self.amp)
            sq = measure.play(self.st, self.sigs, square, rig.events)
            if _diverged(sq, self.amp):
                self.st = None
                return None, None
            rp = _play_ramps(self.st, self.sigs, ramp, rig.events)
            rate = self.st.system_rate
            over = max(_square_step(sq, self.amp, rate).overshoot_pct,
                       lp.step_metrics(rp.command, _smooth(rp.feedback), rate, self.amp,
                                       rp.center).overshoot_pct)
            if over > limit:
                return [sq, rp, None], over
            sw = measure.play(self.st, self.sigs, sweep, rig.events, post=256)
            if not (rp.completed and sw.completed):
                self.st = None
                return None, None
        except (CharacterizeError, StationError) as exc:
            raise TuneError(str(exc)) from None
        return [sq, rp, sw], over


def _figures_measured(caps, g: lp.Gains, plant: lp.Plant | None, amp: float, rate: float,
                      polarity: float) -> Figures:
    sq, rp, sw = caps
    s = _square_step(sq, amp, rate)
    r = lp.step_metrics(rp.command, _smooth(rp.feedback), rate, amp, rp.center)
    # the closed loop command -> feedback through the sweep; the loop gain from the measured
    # plant and the exact controller
    frf_t = indirect_frf([(sw.command, sw.command, sw.feedback)], rate, 512)
    ok = (frf_t.coh >= 0.8) & (frf_t.f <= SWEEP_BAND[1])
    bw = lp.bandwidth(frf_t.f[ok], frf_t.H[ok]) if ok.sum() > 3 else None
    dy = np.diff(sw.feedback, prepend=sw.feedback[0])
    frf_g = indirect_frf([(sw.command, sw.output, dy)], rate, 512)
    okg = (frf_g.coh >= 0.8) & (frf_g.f >= SWEEP_BAND[0]) & (frf_g.f <= SWEEP_BAND[1])
    f = frf_g.f[okg]
    z1 = np.exp(-2j * np.pi * f / rate)
    G = frf_g.H[okg] / (1.0 - z1)
    ny, dy_ = lp.controller_polys(g, rate, "y")
    C = np.polyval(ny[::-1], z1) / np.polyval(dy_[::-1], z1)
    gm, pm, _, _ = lp.margins_from_frf(f, polarity * C * z1 * G) if len(f) > 3 else (
        math.inf, math.inf, 0, 0)
    return Figures(s.overshoot_pct, r.overshoot_pct, s.rise_s * 1e3, bw, gm, pm, r.lag_s * 1e3)


def predict(plant: lp.Plant, g: lp.Gains, polarity: float, amp: float = 1.0,
            with_control: bool = False) -> Figures:
    """The model's figures; ``with_control``: margins, step info and the sensitivity peak
    from python-control (the design's check)."""
    loop = lp.Loop(plant, g, polarity)
    rate = plant.rate
    if not loop.stable():
        return Figures(math.inf, math.inf, math.inf, None, -math.inf, -math.inf, math.inf)
    r = lp.step_input(rate, 1.0, 0.0, 0.5)
    s = lp.step_metrics(r, loop.response(r), rate, 1.0)
    rr = lp.step_input(rate, 1.0, lp.RAMP_S, 0.5)
    m = lp.step_metrics(rr, loop.response(rr), rate, 1.0)
    f = FREQS_HZ * (rate / 1024.0) if with_control is False else np.geomspace(
        0.05, rate / 2 * 0.999, 3000)
    bw = lp.bandwidth(f, loop.closed_frf(f))
    Lf = loop.loop_frf(f)
    gm, pm, _, _ = lp.margins_from_frf(f, Lf)
    ms = float(np.max(np.abs(1.0 / (1.0 + Lf))))
    if with_control:
        import control

        L, T = loop.control_tfs()
        w = 2 * np.pi * f
        # python-control's check of the same loop: step overshoot and sensitivity peak
        # (its margins pick among crossings differently; the first crossings are reported)
        info = control.step_info(T, T=np.arange(round(lp.STEP_S * rate)) / rate)
        s = lp.StepMetrics(float(info["Overshoot"]), s.rise_s, s.lag_s)
        ms = float(np.max(np.abs(1.0 / (1.0 + L(np.exp(1j * w / rate))))))
        gm_c = float(control.stability_margins(control.frd(L, w))[0])
        if math.isfinite(gm) and gm_c > 0 and abs(20 * math.log10(gm_c) - gm) > 0.5:
            gm = min(gm, 20 * math.log10(gm_c))
    return Figures(s.overshoot_pct, m.overshoot_pct, s.rise_s * 1e3, bw, gm, pm,
                   m.lag_s * 1e3, ms)


def design(plant: lp.Plant, target: Target, polarity: float, integrator: bool,
           p_now: float) -> lp.Gains:
    """The widest-bandwidth PIDF (or, with a bandwidth target, the most robust one reaching
    it) whose predicted step and ramp overshoot and margins meet the target."""
    rate = plant.rate
    pm_min = target.phase_margin_deg if target.phase_margin_deg is not None else MIN_PM_DEG
    # the largest stable P for a P-only loop bounds the grid
    f = np.geomspace(0.05, rate / 2 * 0.999, 1500)
    Lp1 = lp.Loop(plant, lp.Gains(1.0), polarity).loop_frf(f)
    gm1, _, _, _ = lp.margins_from_frf(f, Lp1)
    p_max = 10 ** (gm1 / 20) if math.isfinite(gm1) else max(abs(p_now), 1e-6) * 100
    best: tuple[float, lp.Gains, Figures] | None = None

    def ok(g: lp.Gains) -> Figures | None:
        fig = predict(plant, g, polarity)
        good = (fig.overshoot_pct <= target.overshoot_pct
                and fig.ramp_overshoot_pct <= target.overshoot_pct
                and fig.gain_margin_db >= MIN_GM_DB and fig.phase_margin_deg >= pm_min
                and fig.bandwidth_hz is not None
                # the step is followed (reaches 90 %) within the test: a plant with a loop
                # of its own holds a steady error under a too slow integrator
                and math.isfinite(fig.rise_ms))
        return fig if good else None

    structures = [(td, flp, wi) for td in (0.0, 1e-3, 2e-3)
                  for flp in ((0.0,) if td == 0 else (0.0, 200.0))
                  for wi in ((0.5, 2.0, 8.0, 32.0, 128.0) if integrator else (0.0,))]
    for td, flp, wi in structures:
        def gains(p: float, td=td, flp=flp, wi=wi) -> lp.Gains:
            return lp.Gains(float(p), float(p * wi), float(p * td), 0.0, flp)

        # overshoot grows and margins shrink with P, and too small a P (with its integrator)
        # does not follow the step: the largest P of a coarse log grid that holds, then
        # bisection in log P up to the next
        grid = np.geomspace(p_max / 1000, p_max * 1.5, 9)
        held = [k for k, p in enumerate(grid) if ok(gains(p)) is not None]
        if not held:
            continue
        lo_p = float(grid[held[-1]])
        hi_p = float(grid[min(held[-1] + 1, len(grid) - 1)])
        for _ in range(10):
            mid = math.sqrt(lo_p * hi_p)
            if ok(gains(mid)) is None:
                hi_p = mid
            else:
                lo_p = mid
        p_best = lo_p
        if target.bandwidth_hz is not None:
            # the least P reaching the bandwidth (the most robust such loop)
            fig = ok(gains(p_best))
            if fig is None or fig.bandwidth_hz < target.bandwidth_hz:
                continue
            a, b = p_max / 1000, p_best
            for _ in range(10):
                mid = math.sqrt(a * b)
                f_mid = predict(plant, gains(mid), polarity)
                if f_mid.bandwidth_hz is not None and f_mid.bandwidth_hz >= target.bandwidth_hz:
                    b = mid
                else:
                    a = mid
            p_best = b
        fig = ok(gains(p_best))
        if fig is None:
            continue
        score = -p_best if target.bandwidth_hz is not None else fig.bandwidth_hz
        if best is None or score > best[0]:
            best = (score, gains(p_best), fig)
    if best is None:
        raise TuneError(_unreachable(plant, target, polarity, integrator, p_max, pm_min))
    return best[1]


def _unreachable(plant, target, polarity, integrator, p_max, pm_min) -> str:
    widest = None
    for p in np.geomspace(p_max / 300, p_max, 60):
        g = lp.Gains(float(p), float(p) if integrator else 0.0)
        fig = predict(plant, g, polarity)
        if (fig.overshoot_pct <= target.overshoot_pct and fig.gain_margin_db >= MIN_GM_DB
                and fig.phase_margin_deg >= pm_min and fig.bandwidth_hz):
            widest = max(widest or 0.0, fig.bandwidth_hz)
    want = []
    if target.bandwidth_hz is not None:
        want.append(f"bandwidth >= {target.bandwidth_hz:g} Hz")
    want.append(f"overshoot <= {target.overshoot_pct:g} %")
    want.append(f"phase margin >= {pm_min:g} deg, gain margin >= {MIN_GM_DB:g} dB")
    tail = (f"; the widest bandwidth meeting the rest here is about {widest:.3g} Hz"
            if widest else "")
    return "no PIDF meets " + ", ".join(want) + " on this plant" + tail


def tune(path: str | Path, channel: str, *, mode: str | None = None,
         overrides: list[str] | None = None, target: Target | None = None,
         amplitude: float | None = None,
         progress: Callable[[str], None] | None = None) -> TuneResult:
    """Tune one control channel of a station file (see the module doc)."""
    target = target or Target()
    say = progress or (lambda _m: None)
    rig = _Rig(path, list(overrides or []), channel, mode)
    st0 = rig.station()
    cfg, m = _channel_info(st0, channel)
    if mode is not None and m.name != mode:
        raise TuneError(f'control channel "{channel}" has no control mode "{mode}"')
    before = lp.Gains(m.P, m.I, m.D, m.F, m.lowpass)
    name = m.name
    if m.open_loop:
        raise TuneError(f'control channel "{channel}" in "{name}" is an open-loop mode '
                        "(Output = gain x command): it runs open loop (nothing closes a loop "
                        "to tune)")
    if before.P == 0 and before.I == 0 and before.D == 0:
        raise TuneError(f'control channel "{channel}" in "{name}" has P, I and D all 0: '
                        "it runs open loop (nothing closes a loop to tune)")
    target.check(before.I > 0)
    rate = st0.system_rate
    sig = st0.runtime.program.signals[m.feedback]
    unit = sig.unit
    lo, hi = st0.runtime.full_scale(m.feedback)
    amp = amplitude if amplitude is not None else FULL_SCALE_SHARE * (hi - lo)
    if not (math.isfinite(amp) and amp > 0):
        raise TuneError(f"the test amplitude must be positive, not {amp:g}")
    polarity = float(cfg.polarity)
    notes: list[str] = []
    # 1. measure (halving P while the loop does not hold; a default amplitude the station
    # cannot follow, e.g. one its actuator's force capacity saturates, made smaller first)
    amps = [amp] if amplitude is not None else [amp, amp / 4]
    scale, caps = 1.0, None
    for _ in range(8):
        for a in amps:
            say(f"measuring at P = {before.P * scale:g}, amplitude {a:g} {unit}")
            caps = _measure_station(rig, [], before, a, scale)
            if caps is not None:
                break
        if caps is not None:
            if a != amp:
                notes.append(f"the station does not follow a {amp:g} {unit} test: "
                             f"measured at {a:g} {unit}")
            amp = a
            break
        scale /= 2
    if caps is None:
        raise TuneError(f'"{m.feedback}" does not follow the command with any P tried: '
                        "the loop has no working feedback")
    if scale != 1.0:
        notes.append(f"the loop is unstable at P = {before.P:g}: measured at P = "
                     f"{before.P * scale:g}")
    sq, _rp, sw = caps
    if np.ptp(sw.feedback) < 0.05 * amp:
        raise TuneError(f'"{m.feedback}" does not move when the command does: no feedback')
    # 2. fit
    try:
        plant, _, _, integrating = fit_plant([(sw.command, sw.output, sw.feedback)],
                                             float(rate), SWEEP_BAND)
    except IdentError as exc:
        raise TuneError(f"the plant cannot be identified: {exc}") from None
    g_meas = lp.Gains(before.P * scale, before.I, before.D, before.F, before.lowpass)
    say("refining the plant in the loop")
    records = _records(g_meas, caps)
    plant = refine_in_loop(plant, polarity, records, integrating)
    measured_before = _figures_measured(caps, g_meas, plant, amp, rate, polarity)
    if scale != 1.0:
        measured_before = predict(plant, before, polarity)
    # 3. design
    say("designing")
    g = _round(design(plant, target, polarity, before.I > 0, before.P))
    # 4. verify; where the station overshoots more than the model, the model learns from
    # that loop's square wave and ramp and the design is redone (P lowered if it comes out
    # no lower); an unstable copy: every gain lowered
    after = None
    ver = _Verifier(rig, amp)
    limit = target.overshoot_pct + 1e-9
    caps_after = None
    for it in range(1, VERIFY_ITERS + 1):  # noqa: B007 (it: the iterations, after)
        say(f"verifying P = {g.P:.4g}")
        caps_after, over = ver.run(channel, name, g, limit)
        if caps_after is None:
            g = _round(lp.Gains(g.P * 0.8, g.I * 0.8, g.D * 0.8, g.F, g.lowpass))
            continue
        if over <= limit:
            after = _figures_measured(caps_after, g, plant, amp, rate, polarity)
            break
        records += _records(g, caps_after)
        plant = refine_in_loop(plant, polarity, records, integrating)
        lower = _round(lp.Gains(g.P * 0.9, g.I * 0.9, g.D * 0.9, g.F, g.lowpass))
        try:
            again = _round(design(plant, target, polarity, before.I > 0, before.P))
        except TuneError:
            again = lower
        g = again if again.P < g.P * 0.999 else lower
    if after is None:
        raise TuneError("the station does not meet the target with the designed gains after "
                        f"{VERIFY_ITERS} tries (last P = {g.P:.4g})")
    predicted = predict(plant, g, polarity, with_control=True)
    if it > 1:
        notes.append("the station overshot more than the model: the plant refined from its "
                     f"loop and the gains lowered over {it} verifications")
    half = round(rate / SQUARE_HZ / 2) * 2
    return TuneResult(channel, name, unit, before, g, plant, measured_before, predicted, after,
                      amp, it, before.P * scale, notes,
                      (sq.command[:half], sq.feedback[:half]),
                      (caps_after[0].command[:half], caps_after[0].feedback[:half]))
