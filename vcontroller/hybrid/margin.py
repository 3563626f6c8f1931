"""A hybrid test's delay margin, predicted from its linearised loop (docs/margin.md).

Per experimental DOF the coupled loop is the numerical substructure's receptance H11(ω) at
that DOF, the experimental substructure's dynamic stiffness g(ω) (the model's
``[reference]``, else the station's ``[specimen]``) and the station's command -> achieved
displacement response G(ω), measured here by a short periodic-noise test on the port DOF's
control channel in the fast clock (the table command source tune and characterize use,
vcontroller/tune/measure.py).  The loop gain is L = g·H11·G; with an extra pure delay τ the
characteristic equation is 1 + L(ω)·e^{-iωτ} = 0 on the imaginary axis: |L(ω)| = 1 and
e^{-iωτ} = -1/L (plant-models.md §5.2, generalised to a measured G).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from vcontroller.api import Station
    from vcontroller.hybrid.model import HybridModel

__all__ = [
    "DIRECT_MAX",
    "GRID_POINTS",
    "REPEATS",
    "REPEAT_S",
    "DofMargin",
    "Margin",
    "MarginError",
    "Response",
    "check_with_python_control",
    "crossings",
    "experimental_stiffness",
    "measure_response",
    "predict_margin",
    "receptance",
]

REPEAT_S = 2.0  # one period of the periodic noise: the FRF's resolution is 1 / REPEAT_S Hz
REPEATS = 4  # the first (transient, fade-in) and the last (fade-out) are not used
GRID_POINTS = 4000  # log-spaced frequencies the crossings are looked for on
S_MIN = 0.05  # |g H11| below which no measured G of a servo loop (|G| <~ 3) can cross 1
F_MIN_HZ = 0.01
DIRECT_MAX = 40  # model DOFs up to which the receptance is solved at each frequency


class MarginError(ValueError):
    """The model and the station do not make a loop to analyse (bad input: exit status 1)."""


@dataclass
class Response:
    """The station's command -> achieved displacement FRF at the measured bins.

    Parameters
    ----------
    f : numpy.ndarray
        The bins' frequencies (Hz), increasing, above 0.
    G : numpy.ndarray
        The complex response at each, displacement over command (station units).
    band_hz : tuple of float
        The band it holds (lowest bin, top), Hz.
    amplitude : float
        The test's noise peak (station length units).
    source : str
        What the test was.
    coherence : numpy.ndarray, optional
        Each bin's coherence over the periods (what a fit weighs it by).
    """

    f: np.ndarray  # Hz, from 1 / REPEAT_S up to the band's top
    G: np.ndarray
    band_hz: tuple[float, float]
    amplitude: float
    source: str
    coherence: np.ndarray | None = None

    def phase(self, f: np.ndarray) -> np.ndarray:
        """The unwrapped phase at f, 0 at DC (the lowest bin's is a small lag).

        Parameters
        ----------
        f : numpy.ndarray
            Frequencies, Hz.

        Returns
        -------
        numpy.ndarray
            The phase, rad (interpolated linearly between the bins).
        """
        phase = np.unwrap(np.angle(self.G))
        if phase[0] > math.pi / 2:
            phase -= 2 * math.pi
        return np.interp(np.asarray(f, float), np.concatenate(([0.0], self.f)),
                         np.concatenate(([0.0], phase)))

    def at(self, f: np.ndarray) -> np.ndarray:
        """G at any frequency in [0, band top].

        Parameters
        ----------
        f : numpy.ndarray
            Frequencies, Hz.

        Returns
        -------
        numpy.ndarray
            |G| and the unwrapped phase interpolated linearly; below the first bin a
            constant equivalent delay and the first bin's |G|.
        """
        f = np.asarray(f, float)
        mag = np.interp(f, np.concatenate(([0.0], self.f)),
                        np.concatenate(([abs(self.G[0])], np.abs(self.G))))
        return mag * np.exp(1j * self.phase(f))

    def fitted(self, rate: float) -> Response:
        """The response of a discrete filter plus a pure delay fitted to this one.

        Parameters
        ----------
        rate : float
            The station's system rate (the filter's sample rate), Hz.

        Returns
        -------
        Response
            The fit's response on a 0.05 Hz grid over the same band (identify's fit:
            Sanathanan-Koerner, then Levenberg-Marquardt; order by BIC;
            docs/identification.md).

        Raises
        ------
        MarginError
            No stable fit.
        """
        from vcontroller.ident import estimate as est
        from vcontroller.ident.data import IdentError

        coh = np.minimum(self.coherence, 0.9999) if self.coherence is not None else \
            np.full(len(self.f), 0.99)
        frf = est.FRF(self.f, self.G, coh, 2, "periodic noise", round(rate / self.f[0]))
        try:
            fit, _ = est.select_order(frf, est.fit_bins(frf, np.ones(len(self.f), bool)),
                                      rate, None, None)
        except IdentError as exc:
            raise MarginError(f"no filter fits the measured response: {exc}") from None
        step = 0.05
        f = np.arange(1, int(self.band_hz[1] / step) + 1) * step
        G = est.model_frf(fit.num, fit.den, fit.delay, f, rate)
        return Response(f, G, (step, self.band_hz[1]), self.amplitude,
                        f"{self.source}, fitted: {fit.nb}/{fit.na} filter and a "
                        f"{fit.delay * 1e3:.3f} ms delay")

    def delay(self, f: float) -> float:
        """The equivalent delay at a frequency.

        Parameters
        ----------
        f : float
            Hz, above 0.

        Returns
        -------
        float
            -phase / ω, seconds.
        """
        return float(-self.phase(np.array([f]))[0] / (2 * math.pi * f))


@dataclass
class DofMargin:
    """One experimental DOF's prediction (the figures None: no crossing, stable for any
    delay).

    Parameters
    ----------
    name : str
        The port DOF's control channel.
    model_dof : int
        The model DOF (0-based).
    port_dof : int
        The station port's DOF (0-based).
    critical_delay_s : float or None
        The total pure delay at which the test turns unstable, s.
    frequency_hz : float or None
        The frequency it would, Hz.
    present_delay_s : float or None
        The station's equivalent delay there, s.
    delay_margin_s : float or None
        critical minus present, s (negative: unstable as it is).
    crossings : list of dict
        Every frequency where |L| = 1, with the same four figures, smallest margin first.
    peak_loop_gain : float
        The largest |L| over the band.
    band_hz : tuple of float
        The band analysed, Hz.
    python_control : dict or None
        python-control's reading of the same loop gain (`check_with_python_control`):
        ``phase_margin_deg``, ``crossover_hz`` and ``delay_margin_s`` (PM / ω at the
        crossing with the least), None without a crossing.
    """

    name: str  # the port DOF's control channel
    model_dof: int
    port_dof: int
    critical_delay_s: float | None
    frequency_hz: float | None
    present_delay_s: float | None  # the station's equivalent delay at that frequency
    delay_margin_s: float | None
    crossings: list[dict[str, float]] = field(default_factory=list)
    peak_loop_gain: float = 0.0  # max |L| over the analysed band
    band_hz: tuple[float, float] = (0.0, 0.0)
    python_control: dict[str, float] | None = None  # the same loop's margins, its check

    def as_dict(self) -> dict[str, Any]:
        """The ``dofs`` entry of the JSON document (docs/margin.md)."""
        return {"name": self.name, "model_dof": self.model_dof, "port_dof": self.port_dof,
                "critical_delay_s": self.critical_delay_s, "frequency_hz": self.frequency_hz,
                "present_delay_s": self.present_delay_s,
                "delay_margin_s": self.delay_margin_s, "peak_loop_gain": self.peak_loop_gain,
                "band_hz": list(self.band_hz), "crossings": self.crossings,
                "python_control": self.python_control}


@dataclass
class Margin:
    """Every experimental DOF's prediction, the most critical first.

    Parameters
    ----------
    dofs : list of DofMargin
        One per experimental DOF, the smallest margin first.
    station : str
        The station's name.
    wall_s : float
        Wall time of the prediction, s.
    warnings : list of str
        What the prediction could not see (a crossing above the band).
    responses : list of str
        Each DOF's G: the test it came from, and the fit when one was asked.
    """

    dofs: list[DofMargin]
    station: str
    wall_s: float
    warnings: list[str] = field(default_factory=list)
    responses: list[str] = field(default_factory=list)

    @property
    def critical(self) -> DofMargin:
        """The most critical DOF."""
        return self.dofs[0]

    def summary(self) -> dict[str, Any]:
        """The ``--json`` document (docs/margin.md), the model's path aside."""
        c = self.critical
        return {"critical_delay_s": c.critical_delay_s, "frequency_hz": c.frequency_hz,
                "delay_margin_s": c.delay_margin_s, "present_delay_s": c.present_delay_s,
                "critical_dof": c.name, "station": self.station, "wall_s": self.wall_s,
                "warnings": self.warnings, "responses": self.responses,
                "dofs": [d.as_dict() for d in self.dofs]}

    def lines(self) -> list[str]:
        """The human lines: a header, then one per DOF, the most critical first."""
        out = [f"delay margin on {self.station}: {len(self.dofs)} experimental DOF(s), "
               f"{self.wall_s:.1f} s wall"]
        for d in self.dofs:
            if d.critical_delay_s is None:
                out.append(f'  "{d.name}": no crossing (|L| <= {d.peak_loop_gain:.3g} up to '
                           f"{d.band_hz[1]:g} Hz): stable for any delay")
                continue
            out.append(f'  "{d.name}": critical delay {d.critical_delay_s * 1e3:.2f} ms at '
                       f"{d.frequency_hz:.3f} Hz, present {d.present_delay_s * 1e3:.2f} ms, "
                       f"margin {d.delay_margin_s * 1e3:.2f} ms")
        out.extend(f"  warning: {w}" for w in self.warnings)
        return out


def experimental_stiffness(model: HybridModel, rt, dofs) -> Callable[[float], np.ndarray]:
    """The experimental substructure's k x k dynamic stiffness K - ω²M + iωC, model units.

    Parameters
    ----------
    model : HybridModel
        Its ``[reference]`` when it has one.
    rt : StationRuntime
        Else the station's ``[specimen]`` matrices (station units, converted with each
        port DOF's length and force factors).
    dofs : list
        The port DOFs, in the model's experimental order (with the model's factors).

    Returns
    -------
    callable
        ω (rad/s, an array) -> the matrices, shape (len(ω), k, k).

    Raises
    ------
    MarginError
        Neither knows the experimental substructure.
    """
    k = len(model.experimental)
    if model.reference is not None:
        ref = model.reference
        Km, Cm, Mm = (np.asarray(a, float) for a in (ref.stiffness, ref.damping, ref.mass))
    else:
        sp = rt.cfg.specimen
        names = [d.channel for d in dofs]
        missing = [c for c in names if c not in sp.channels]
        if sp.stiffness is None or missing:
            raise MarginError(
                "the experimental substructure is unknown: the model has no [reference] and "
                "the station's [specimen] has no stiffness for "
                + ", ".join(f'"{c}"' for c in (missing or names))
                + " (give the model a [reference], docs/model-file.md)")
        ix = [sp.channels.index(c) for c in names]
        conv = np.array([[dofs[b].length_factor / dofs[a].force_factor for b in range(k)]
                         for a in range(k)])

        def sub(m) -> np.ndarray:
            if m is None:
                return np.zeros((k, k))
            a = np.asarray(m, float)
            return a[np.ix_(ix, ix)] * conv

        Km, Cm, Mm = sub(sp.stiffness), sub(sp.damping), sub(sp.mass)

    def at(w: float | np.ndarray) -> np.ndarray:
        w = np.asarray(w, float)[..., None, None]
        return Km - w * w * Mm + 1j * w * Cm

    return at


def receptance(model: HybridModel, j: int, others: Callable[[np.ndarray], np.ndarray],
               method: str = "auto") -> Callable[[np.ndarray], np.ndarray]:
    """H11(ω) of experimental DOF j: the numerical substructure's receptance there.

    Parameters
    ----------
    model : HybridModel
        Its mass, damping and stiffness.
    j : int
        The experimental DOF (index into ``model.experimental``).
    others : callable
        The experimental dynamic stiffness (``experimental_stiffness``): the other DOFs'
        entries are added (they reach their commands exactly), DOF j's row and column not.
    method : str
        ``"solve"``: (K - ω²M + iωC)⁻¹ solved at each frequency; ``"modal"``: the
        state-space eigenvectors, decomposed once (a large model: O(n) per frequency);
        ``"auto"``: solve up to DIRECT_MAX DOFs.

    Returns
    -------
    callable
        ω (rad/s, an array) -> the complex receptance, model length per model force.
    """
    idx = [e.dof for e in model.experimental]
    n = model.n
    # the others' K - ω²M + iωC is a quadratic in ω: read its three matrices back
    e0, e1 = others(np.array([0.0]))[0], others(np.array([1.0]))[0]
    Ke, Ce, Me = e0.real, e1.imag, e0.real - e1.real
    mats = []
    for own, ex in ((model.mass, Me), (model.damping, Ce), (model.stiffness, Ke)):
        ex = ex.copy()
        ex[j, :] = 0.0
        ex[:, j] = 0.0
        full = np.array(own, dtype=float)
        full[np.ix_(idx, idx)] += ex
        mats.append(full)
    M, C, K = mats
    dof = idx[j]
    if method == "auto":
        method = "solve" if n <= DIRECT_MAX else "modal"
    if method == "solve":
        chunk = max(1, 2_000_000 // (n * n))
        rhs = np.zeros((n, 1))
        rhs[dof, 0] = 1.0

        def direct(w: np.ndarray) -> np.ndarray:
            w = np.asarray(w, float)
            out = np.empty(len(w), complex)
            for start in range(0, len(w), chunk):
                ws = w[start:start + chunk]
                Z = (K[None] - (ws * ws)[:, None, None] * M[None]
                     + 1j * ws[:, None, None] * C[None])
                out[start:start + chunk] = np.linalg.solve(
                    Z, np.broadcast_to(rhs, (len(ws), n, 1)))[:, dof, 0]
            return out

        return direct
    if method != "modal":
        raise ValueError(f'method must be "auto", "solve" or "modal", not "{method}"')
    Mi_K = np.linalg.solve(M, K)
    Mi_C = np.linalg.solve(M, C)
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-Mi_K, -Mi_C]])
    b = np.concatenate([np.zeros(n), np.linalg.solve(M, np.eye(n)[:, dof])])
    lam, V = np.linalg.eig(A)
    residue = V[dof, :] * np.linalg.solve(V, b)

    def modal(w: np.ndarray) -> np.ndarray:
        w = np.asarray(w, float)
        return (residue[None, :] / (1j * w[:, None] - lam[None, :])).sum(axis=1)

    return modal


def measure_response(station: Station, channel: str, displacement: str, band_hz: float,
                     amplitude: float, events: list[str], repeat_s: float = REPEAT_S) -> Response:
    """Measure the station's command -> displacement response with periodic noise.

    Parameters
    ----------
    station : Station
        The station (fast clock); the channel's command is taken over.
    channel : str
        The control channel the port DOF drives (its table source plays the noise, as a
        tune's tests).
    displacement : str
        The port DOF's displacement signal.
    band_hz : float
        The noise's top frequency (from 0), Hz.
    amplitude : float
        The noise's peak, station length units.
    events : list of str
        Where the station's log lines go.
    repeat_s : float
        One period, s (the resolution is its inverse).

    Returns
    -------
    Response
        G from the periods between the first and the last: the ratio of the period-averaged
        cross and auto spectra.

    Raises
    ------
    MarginError
        The test stopped (a trip) or the displacement is not finite.
    """
    from vcontroller.ident import characterize as chz
    from vcontroller.ident.excitation import make_excitation
    from vcontroller.tune import measure

    rate = station.system_rate
    ex = make_excitation("noise", rate, amplitude, repeat_s, band=(0.0, band_hz),
                         repeats=REPEATS)
    sigs = measure.prepare(station, channel, events)
    sigs = chz.ChannelSignals(sigs.channel, sigs.command, sigs.output, (displacement,),
                              sigs.active_mode)
    cap = measure.play(station, sigs, ex.values, events)
    if not cap.completed:
        raise MarginError(f'the response test on "{channel}" stopped: {cap.message}')
    n = ex.repeat_ticks
    use = slice(n, (REPEATS - 1) * n)
    u = (cap.command[use] - cap.center).reshape(REPEATS - 2, n)
    y = (cap.feedback[use] - cap.center).reshape(REPEATS - 2, n)
    if not np.all(np.isfinite(y)):
        raise MarginError(f'the response test on "{channel}": the displacement "{displacement}"'
                          " is not finite")
    U = np.fft.rfft(u, axis=1)
    Y = np.fft.rfft(y, axis=1)
    f = np.fft.rfftfreq(n, 1.0 / rate)
    keep = (f > 0) & (f <= band_hz)
    suu = np.sum(np.abs(U[:, keep]) ** 2, axis=0)
    suy = np.sum(np.conj(U[:, keep]) * Y[:, keep], axis=0)
    syy = np.sum(np.abs(Y[:, keep]) ** 2, axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        coh = np.nan_to_num(np.abs(suy) ** 2 / (suu * syy), nan=0.0)
    return Response(f[keep], suy / suu, (float(f[keep][0]), float(band_hz)), amplitude,
                    f'periodic noise 0-{band_hz:g} Hz on "{channel}"', coh)


def crossings(w: np.ndarray, L: Callable[[np.ndarray], np.ndarray]) -> list[float]:
    """Where |L| crosses 1.

    Parameters
    ----------
    w : numpy.ndarray
        An increasing grid, rad/s.
    L : callable
        ω array -> the loop gain.

    Returns
    -------
    list of float
        The crossings in the grid's span (rad/s), refined by bisection.
    """
    with np.errstate(divide="ignore"):  # |L| = 0 (a g or an H11 zero) is far below 1
        mag = np.log(np.abs(L(w)))
    out = []
    for i in np.flatnonzero(np.sign(mag[:-1]) * np.sign(mag[1:]) < 0):
        a, b = w[i], w[i + 1]
        fa = mag[i]
        for _ in range(50):
            m = 0.5 * (a + b)
            with np.errstate(divide="ignore"):
                fm = float(np.log(np.abs(L(np.array([m])))[0]))
            if (fm < 0) == (fa < 0):
                a, fa = m, fm
            else:
                b = m
        out.append(0.5 * (a + b))
    return out


def check_with_python_control(w: np.ndarray, Lw: np.ndarray) -> dict[str, float] | None:
    """The loop's delay margin as python-control reads it, a check on `crossings`.

    Parameters
    ----------
    w : numpy.ndarray
        An increasing grid, rad/s.
    Lw : numpy.ndarray
        The loop gain on it (1 + L = 0 on the stability boundary, as python-control's
        negative feedback).

    Returns
    -------
    dict or None
        ``phase_margin_deg``, ``crossover_hz`` and ``delay_margin_s`` = PM / ω at the gain
        crossing where that is least (python-control's ``stability_margins`` of the loop as a
        frequency-response data model, every crossing); None where |L| never crosses 1.
        The same figure as the prediction's critical minus present delay, the present delay
        being -phase(G) / ω.
    """
    import control

    _, pm, _, _, wgc, _ = control.stability_margins(control.frd(Lw, w), returnall=True)
    pm, wgc = np.atleast_1d(pm), np.atleast_1d(wgc)
    ok = np.isfinite(pm) & np.isfinite(wgc) & (wgc > 0)
    if not ok.any():
        return None
    dm = np.radians(pm[ok]) / wgc[ok]
    k = int(np.argmin(dm))
    return {"phase_margin_deg": float(pm[ok][k]), "crossover_hz": float(wgc[ok][k] / (2 * np.pi)),
            "delay_margin_s": float(dm[k])}


def _band(s: np.ndarray, f: np.ndarray, rate: float) -> float:
    """The top of the band G is measured over: twice the highest frequency where |g H11|
    reaches S_MIN, at least 10 Hz, at most 0.4 of the system rate."""
    hit = np.flatnonzero(s >= S_MIN)
    top = 2.0 * f[hit[-1]] if len(hit) else 10.0
    return float(min(max(top, 10.0), 0.4 * rate))


def predict_margin(station: Station, model: HybridModel, *, amplitude: float | None = None,
                   response: Response | None = None, fit: bool = False,
                   log: Callable[[str], None] | None = None) -> Margin:
    """Predict each experimental DOF's critical delay, its frequency and the delay margin.

    Parameters
    ----------
    station : Station
        Used for the response test (its channels' commands are taken over).
    model : HybridModel
        The numerical substructure and how it meets the station's port.
    amplitude : float, optional
        The noise's peak, station length units (default the smaller of 1 and 1 % of the
        displacement's full scale).
    response : Response, optional
        Analyse this G (for every DOF) instead of measuring one.
    fit : bool
        Use a discrete filter plus a delay fitted to the measured G (``Response.fitted``)
        rather than the measured bins themselves.
    log : callable, optional
        Where the human lines go as well.

    Returns
    -------
    Margin
        Every DOF's prediction, the most critical first.

    Raises
    ------
    MarginError
        The model does not fit the station, an unknown experimental substructure, a test
        that stopped.
    """
    from vcontroller.hybrid.rehearsal import RehearsalError, _port_cfg
    from vcontroller.ident.characterize import CharacterizeError
    from vcontroller.station.control import StationError

    wall0 = time.perf_counter()
    rt = station.runtime
    try:
        pcfg = _port_cfg(rt, model)
    except RehearsalError as exc:
        raise MarginError(str(exc)) from None
    n = model.n
    idx = [e.dof for e in model.experimental]
    if len(set(idx)) != len(idx) or not all(0 <= i < n for i in idx):
        raise MarginError(f"[[experimental]] dof values {idx} must be distinct model DOFs "
                          f"0 to {n - 1}")
    E = experimental_stiffness(model, rt, pcfg.dofs)
    rate = float(rt.system_rate)
    f_grid = np.geomspace(F_MIN_HZ, 0.4 * rate, GRID_POINTS)
    w_grid = 2 * np.pi * f_grid
    events: list[str] = []
    warnings: list[str] = []
    sources: list[str] = []
    results = []
    for j, (e, d) in enumerate(zip(model.experimental, pcfg.dofs, strict=True)):
        Hj = receptance(model, j, E)
        H = Hj(w_grid)
        g = E(w_grid)[:, j, j]
        s = np.abs(g * H)
        top = _band(s, f_grid, rate)
        resp = response
        if resp is None:
            lo, hi = rt.full_scale(d.displacement)
            amp = amplitude
            if amp is None:
                span = min(abs(lo), abs(hi))
                amp = min(1.0, 0.01 * span) if math.isfinite(span) and span > 0 else 1.0
            try:
                resp = measure_response(station, d.channel, d.displacement, top, amp, events)
            except (CharacterizeError, StationError) as exc:
                raise MarginError(f'the response test on "{d.channel}": {exc}') from None
        if fit:
            resp = resp.fitted(rate)
        sources.append(f'"{d.channel}": {resp.source}')
        f_top = float(resp.band_hz[1])
        sel = f_grid <= f_top
        w = w_grid[sel]

        def loop(ww: np.ndarray, j: int = j, resp: Response = resp,
                 Hj: Callable[[np.ndarray], np.ndarray] = Hj) -> np.ndarray:
            return E(ww)[:, j, j] * Hj(ww) * resp.at(ww / (2 * np.pi))

        Lw = loop(w)
        peak = float(np.max(np.abs(Lw)))
        if abs(Lw[-1]) >= 1.0:
            warnings.append(f'"{d.channel}": |L| = {abs(Lw[-1]):.3g} at the top of the '
                            f"measured band ({f_top:g} Hz): a crossing above it is not seen")
        found = []
        for wc in crossings(w, loop):
            wc_ = np.array([wc])
            z0 = -1.0 / (E(wc_)[0, j, j] * Hj(wc_)[0])
            total = float((-np.angle(z0)) % (2 * np.pi) / wc)
            fc = wc / (2 * np.pi)
            present = resp.delay(fc)
            found.append({"frequency_hz": fc, "critical_delay_s": total,
                          "present_delay_s": present, "delay_margin_s": total - present})
        found.sort(key=lambda c: c["delay_margin_s"])
        if found:
            c = found[0]
            results.append(DofMargin(d.channel, e.dof, e.port_dof, c["critical_delay_s"],
                                     c["frequency_hz"], c["present_delay_s"],
                                     c["delay_margin_s"], found, peak, (0.0, f_top),
                                     check_with_python_control(w, Lw)))
        else:
            results.append(DofMargin(d.channel, e.dof, e.port_dof, None, None, None, None,
                                     [], peak, (0.0, f_top)))
    results.sort(key=lambda r: math.inf if r.delay_margin_s is None else r.delay_margin_s)
    out = Margin(results, rt.name, time.perf_counter() - wall0, warnings, sources)
    if log is not None:
        for line in out.lines():
            log(line)
    return out
