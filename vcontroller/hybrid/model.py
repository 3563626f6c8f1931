"""Numerical substructure files (TOML) for rehearsals: read, override, validate.

The keys and their units are in docs/model-file.md.

A model file holds a linear MDOF numerical substructure (mass, stiffness, damping), the
integrator and its step, the excitation (a ground motion and/or initial conditions), which
model DOFs the station carries (``[[experimental]]``) and, optionally, the experimental
substructure's own matrices (``[reference]``) so the full structure can be solved as the
reference response.  Errors read like station-file errors: ``FILE:LINE: key 'x.y': why``,
an unknown key with the closest name suggested, an override named by its ``--set`` text.
"""

from __future__ import annotations

import math
import re
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vcontroller.station.overrides import Name, parse_override
from vcontroller.station.schema import shown_key
from vcontroller.station.toml_lines import key_lines, line_of
from vcontroller.text import did_you_mean, show

__all__ = [
    "INTEGRATOR_NAMES",
    "Excitation",
    "ExperimentalDof",
    "HybridModel",
    "IntegratorSpec",
    "ModelError",
    "Reference",
    "load_model",
    "load_model_text",
]

INTEGRATOR_NAMES = ("central-difference", "chen-ricles", "alpha-os", "kr-alpha", "newmark")

# keys of each table (docs/model-file.md); a value is a short description for messages
_KEYS: dict[str, tuple[str, ...]] = {
    "": ("model", "integrator", "excitation", "experimental", "reference"),
    "model": ("mass", "stiffness", "damping", "units"),
    "model.units": ("length", "force", "mass", "time"),
    "model.damping": ("rayleigh", "modal"),
    "model.damping.rayleigh": ("zeta", "modes", "freqs"),
    "integrator": ("type", "dt", "time_scale", "iterations", "alpha", "rho_inf"),
    "excitation": ("motion", "scale", "influence", "initial_displacement", "initial_velocity",
                   "duration"),
    "experimental": ("dof", "port_dof", "length_factor", "force_factor"),
    "reference": ("mass", "damping", "stiffness"),
}
MAX_DOFS = 1000  # a numerical substructure for a rehearsal: dense matrices, solved per step
MAX_VALUE = 1e100  # no physical entry is larger; beyond, dt^2 K and friends overflow
MAX_STEPS = 50_000_000  # steps of one run (a 40 s record at 4096 Hz is 164k)
G_IN = {"m": 9.80665, "mm": 9806.65, "cm": 980.665, "in": 386.08858, "ft": 32.174049}


class ModelError(ValueError):
    """A model-file problem: ``FILE:LINE: key 'integrator.type': why`` (line where known)."""


@dataclass(frozen=True)
class ExperimentalDof:
    """One model DOF the station carries, and the port DOF it maps to."""

    dof: int                 # model DOF, 0-based
    port_dof: int            # the station port's DOF (index into the port's [[ports.dofs]])
    length_factor: float | None = None   # None: the station port's own factor/unit
    force_factor: float | None = None


@dataclass(frozen=True)
class IntegratorSpec:
    """``[integrator]``: which scheme, its step and parameters (docs/model-file.md)."""

    type: str
    dt: float
    time_scale: float = 1.0  # station seconds per model second
    iterations: int = 1      # newmark: trial/measure passes per step
    alpha: float = 1.0       # alpha-os (OpenSees AlphaOS convention, 2/3..1)
    rho_inf: float = 1.0     # kr-alpha


@dataclass(frozen=True, eq=False)
class Excitation:
    """Ground acceleration at every model step (scaled, model units) and initial conditions."""

    accel: np.ndarray | None
    influence: np.ndarray
    initial_displacement: np.ndarray
    initial_velocity: np.ndarray
    duration: float
    motion: str | None = None
    scale: float = 1.0


@dataclass(frozen=True, eq=False)
class Reference:
    """The experimental substructure's own M/C/K at the experimental DOFs (k x k)."""

    mass: np.ndarray
    damping: np.ndarray
    stiffness: np.ndarray


@dataclass(frozen=True, eq=False)
class HybridModel:
    """A validated model file: the numerical substructure and how it meets the station."""

    path: Path | None
    units: dict[str, str]
    mass: np.ndarray
    damping: np.ndarray
    stiffness: np.ndarray
    integrator: IntegratorSpec
    excitation: Excitation
    experimental: tuple[ExperimentalDof, ...]
    reference: Reference | None
    _mi: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_mi", self.mass @ self.excitation.influence)

    @property
    def n(self) -> int:
        """Number of model DOFs."""
        return int(self.mass.shape[0])

    @property
    def nsteps(self) -> int:
        """Model steps of the run: round(duration / dt)."""
        return round(self.excitation.duration / self.integrator.dt)

    def external_force(self, step: int) -> np.ndarray:
        """-M @ influence * accel[step] (zeros without a ground motion)."""
        accel = self.excitation.accel
        if accel is None:
            return np.zeros(self.n)
        return -self._mi * accel[step]

    def external_forces(self) -> np.ndarray:
        """Every step's external force at once, (nsteps + 1, n): what integrators precompute."""
        accel = self.excitation.accel
        if accel is None:
            return np.zeros((self.nsteps + 1, self.n))
        return -np.outer(accel[: self.nsteps + 1], self._mi)

    def full_structure(self) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """(M, C, K) of numerical + reference substructure, or None without ``[reference]``."""
        if self.reference is None:
            return None
        idx = np.array([e.dof for e in self.experimental])
        out = []
        for own, ref in ((self.mass, self.reference.mass),
                         (self.damping, self.reference.damping),
                         (self.stiffness, self.reference.stiffness)):
            full = own.copy()
            full[np.ix_(idx, idx)] += ref
            out.append(full)
        return out[0], out[1], out[2]


# ------------------------------------------------------------------ loading
def load_model(path: str | Path, overrides: Sequence[str] = ()) -> HybridModel:
    """Read, override and validate a model file; raises ModelError naming key and line."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except (OSError, ValueError) as exc:  # ValueError: a NUL in the path
        why = getattr(exc, "strerror", None) or str(exc)
        raise ModelError(f"{path}: cannot read the model file: {why}") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ModelError(f"{path}: not UTF-8 text (byte {exc.start})") from None
    return load_model_text(text, base_dir=path.parent, name=str(path), overrides=overrides,
                           path=path)


def load_model_text(text: str, base_dir: str | Path = ".", name: str = "<model>",
                    overrides: Sequence[str] = (), path: Path | None = None) -> HybridModel:
    """``load_model`` for text in hand: ``name`` in messages, a motion relative to ``base_dir``."""
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ModelError(f"{name}: invalid TOML: {exc}") from None
    lines = key_lines(text)
    origins = _apply_overrides(raw, overrides)
    return _Builder(name, lines, origins, Path(base_dir)).build(raw, path)


def _apply_overrides(raw: dict, overrides: Sequence[str]) -> dict[str, str]:
    """Set each ``KEY=VALUE`` in the parsed file; returns dotted key -> ``--set`` text."""
    origins: dict[str, str] = {}
    for raw_text in overrides:
        given = shown_key(raw_text, 400)  # as messages show it
        try:
            parts, value = parse_override(raw_text)
        except ValueError as exc:
            raise ModelError(shown_key(str(exc), 600)) from None
        node: Any = raw
        shown: list[str] = []
        for depth, part in enumerate(parts):
            last = depth == len(parts) - 1
            if isinstance(part, Name):
                raise ModelError(f"--set {given}: model files address entries by index "
                                 f"(experimental[0]), not by name")
            if isinstance(part, int):
                if not isinstance(node, list) or not -len(node) <= part < len(node):
                    count = len(node) if isinstance(node, list) else 0
                    raise ModelError(f"--set {given}: no {'.'.join(shown)}[{part}] "
                                     f"(there are {count})")
                part = part % len(node)
                shown[-1] = f"{shown[-1]}[{part}]"
            else:
                if not isinstance(node, dict):
                    raise ModelError(f"--set {given}: {'.'.join(shown)} is not a table")
                shown.append(part)
            if last:
                node[part] = value
            else:
                if isinstance(part, str) and part not in node:
                    node[part] = {}
                node = node[part]
        origins[".".join(shown)] = f"--set {given}"
    return origins


def _dotted(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def _describe(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return show(value)
    if isinstance(value, dict):
        return "a table"
    if isinstance(value, list):
        return "an array"
    return repr(value)


def _is_num(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


class _Builder:
    """Validates the parsed file table by table and builds the HybridModel."""

    def __init__(self, name: str, lines: dict[str, int], origins: dict[str, str],
                 base_dir: Path) -> None:
        self.name = name
        self.lines = lines
        self.origins = origins
        self.base_dir = base_dir

    # -- messages
    def fail(self, key: str, why: str) -> ModelError:
        origin = next((o for p, o in self.origins.items()
                       if key == p or key.startswith(p + ".") or key.startswith(p + "[")
                       or p.startswith(key + ".") or p.startswith(key + "[")), None)
        shown = shown_key(key)
        if origin is not None:
            return ModelError(f"{origin}: key '{shown}': {why}")
        line = line_of(self.lines, key)
        where = f"{self.name}:{line}" if line else self.name
        return ModelError(f"{where}: key '{shown}': {why}")

    def table(self, value: Any, path: str, kind: str | None = None,
              required: tuple[str, ...] = ()) -> dict:
        if not isinstance(value, dict):
            raise self.fail(path, f"expected a table, got {_describe(value)}")
        allowed = _KEYS[path if kind is None else kind]
        for key in value:
            if key not in allowed:
                hint = did_you_mean(key, allowed)
                hint = f"; {hint}" if hint else ""
                where = f"[{path}]" if path else "the model file"
                raise self.fail(_dotted(path, key),
                                f"unknown key in {where}{hint} (allowed: {', '.join(allowed)})")
        for key in required:
            if key not in value:
                raise self.fail(_dotted(path, key) if path else key, "required key missing")
        return value

    def number(self, value: Any, key: str, *, positive: bool = False,
               lo: float | None = None, hi: float | None = None) -> float:
        if not _is_num(value) or not math.isfinite(value):
            raise self.fail(key, f"expected a finite number, got {_describe(value)}")
        x = float(value)
        if positive and x <= 0:
            raise self.fail(key, f"must be > 0, got {x:g}")
        if (lo is not None and x < lo) or (hi is not None and x > hi):
            raise self.fail(key, f"must be in [{lo:g}, {hi:g}], got {x:g}")
        return x

    def integer(self, value: Any, key: str, lo: int, hi: int | None = None) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(key, f"expected an integer, got {_describe(value)}")
        if value < lo or (hi is not None and value > hi):
            top = f"..{hi}" if hi is not None else " or more"
            raise self.fail(key, f"must be {lo}{top}, got {value}")
        return value

    def vector(self, value: Any, key: str, n: int) -> np.ndarray:
        if n == 1 and _is_num(value):
            value = [value]
        if not isinstance(value, list) or not all(_is_num(x) for x in value):
            raise self.fail(key, f"expected an array of {n} numbers, got {_describe(value)}")
        if len(value) != n:
            raise self.fail(key, f"expected {n} values (one per model DOF), got {len(value)}")
        arr = np.array(value, dtype=float)
        if not np.all(np.isfinite(arr)) or np.any(np.abs(arr) > MAX_VALUE):
            raise self.fail(key, f"values must be finite (|x| <= {MAX_VALUE:g})")
        return arr

    def matrix(self, value: Any, key: str, n: int | None = None) -> np.ndarray:
        if _is_num(value):
            value = [[value]]
        if (not isinstance(value, list) or not value
                or not all(isinstance(row, list) for row in value)):
            raise self.fail(key, f"expected a square matrix (an array of rows), got "
                                 f"{_describe(value)}")
        size = len(value)
        if size > MAX_DOFS:
            raise self.fail(key, f"{size} rows; at most {MAX_DOFS} DOFs are supported")
        for i, row in enumerate(value):
            if len(row) != size:
                raise self.fail(key, f"not square: row {i} has {len(row)} values, "
                                     f"there are {size} rows")
            for x in row:
                if not _is_num(x) or not math.isfinite(x) or abs(x) > MAX_VALUE:
                    raise self.fail(key, f"row {i}: expected finite numbers (|x| <= "
                                         f"{MAX_VALUE:g}), got {_describe(x)}")
        if n is not None and size != n:
            raise self.fail(key, f"is {size} x {size}; expected {n} x {n}")
        return np.array(value, dtype=float)

    def symmetric(self, m: np.ndarray, key: str, *, definite: bool) -> None:
        scale = float(np.max(np.abs(m))) or 1.0
        unit = m / scale  # compared at unit scale (no overflow near the float limit)
        if np.max(np.abs(unit - unit.T)) > 1e-9:
            i, j = np.unravel_index(np.argmax(np.abs(unit - unit.T)), m.shape)
            raise self.fail(key, f"not symmetric: [{i}][{j}] = {m[i, j]:g} but "
                                 f"[{j}][{i}] = {m[j, i]:g}")
        if definite:
            try:
                np.linalg.cholesky(0.5 * (unit + unit.T))
            except np.linalg.LinAlgError:
                low = scale * float(np.min(np.linalg.eigvalsh(0.5 * (unit + unit.T))))
                raise self.fail(key, f"not positive definite (smallest eigenvalue "
                                     f"{low:g})") from None

    # -- tables
    def build(self, raw: dict, path: Path | None) -> HybridModel:
        self.table(raw, "", required=("model", "integrator", "experimental"))
        mtab = self.table(raw["model"], "model", required=("mass", "stiffness"))
        mass = self.matrix(mtab["mass"], "model.mass")
        n = mass.shape[0]
        self.symmetric(mass, "model.mass", definite=True)
        stiffness = self.matrix(mtab["stiffness"], "model.stiffness", n)
        units = self._units(mtab.get("units", {}))
        damping = self._damping(mtab.get("damping"), mass, stiffness)
        spec = self._integrator(raw["integrator"])
        experimental = self._experimental(raw["experimental"], n)
        excitation = self._excitation(raw.get("excitation", {}), n, spec.dt, units)
        reference = None
        if "reference" in raw:
            reference = self._reference(raw["reference"], len(experimental))
        return HybridModel(path, units, mass, damping, stiffness, spec, excitation,
                           experimental, reference)

    def _reference(self, value: Any, k: int) -> Reference:
        tab = self.table(value, "reference")
        if not tab:
            raise self.fail("reference", "empty: give mass, damping and/or stiffness (k x k "
                                         "at the experimental DOFs)")
        mats = []
        for name in ("mass", "damping", "stiffness"):
            key = f"reference.{name}"
            if name not in tab:
                mats.append(np.zeros((k, k)))
                continue
            mat = self.matrix(tab[name], key, k)
            self.symmetric(mat, key, definite=False)
            mats.append(mat)
        return Reference(mats[0], mats[1], mats[2])

    def _units(self, value: Any) -> dict[str, str]:
        tab = self.table(value, "model.units")
        out = {}
        for key, unit in tab.items():
            if not isinstance(unit, str) or not unit.strip() or len(unit) > 40:
                raise self.fail(f"model.units.{key}", f"expected a unit name such as \"m\", "
                                                      f"got {_describe(unit)}")
            out[key] = unit
        return out

    def _damping(self, value: Any, mass: np.ndarray, stiffness: np.ndarray) -> np.ndarray:
        n = mass.shape[0]
        key = "model.damping"
        if value is None:
            return np.zeros((n, n))
        if not isinstance(value, dict):
            damping = self.matrix(value, key, n)
            self.symmetric(damping, key, definite=False)
            return damping
        tab = self.table(value, key)
        if len(tab) != 1:
            raise self.fail(key, "give one of rayleigh = {...} or modal = [...]"
                            if tab else "empty table: give rayleigh = {...} or modal = [...]")
        freqs_w, modes = _modes(mass, stiffness)
        if "modal" in tab:
            zetas = self.vector(tab["modal"], f"{key}.modal", n)
            if np.any(zetas < 0):
                raise self.fail(f"{key}.modal", "damping ratios must be >= 0")
            # C = M Phi diag(2 zeta w) Phi^T M with mass-normalised Phi
            mphi = mass @ modes
            return mphi @ np.diag(2.0 * zetas * freqs_w) @ mphi.T
        rkey = f"{key}.rayleigh"
        ray = self.table(tab["rayleigh"], rkey, required=("zeta",))
        if ("modes" in ray) == ("freqs" in ray):
            raise self.fail(rkey, "give exactly one of modes = [i, j] (1-based) or "
                                  "freqs = [f1, f2] (Hz)")
        zeta_v = ray["zeta"]
        zeta = (self.vector(zeta_v, f"{rkey}.zeta", 2) if isinstance(zeta_v, list)
                else np.full(2, self.number(zeta_v, f"{rkey}.zeta", lo=0.0, hi=10.0)))
        if np.any(zeta < 0):
            raise self.fail(f"{rkey}.zeta", "damping ratios must be >= 0")
        if "modes" in ray:
            picked = ray["modes"]
            if (not isinstance(picked, list) or len(picked) != 2
                    or not all(isinstance(i, int) and not isinstance(i, bool) for i in picked)):
                raise self.fail(f"{rkey}.modes", f"expected two mode numbers (1-based), got "
                                                 f"{_describe(picked)}")
            for i in picked:
                if not 1 <= i <= n:
                    raise self.fail(f"{rkey}.modes", f"mode {i} out of range 1..{n}")
            if picked[0] == picked[1]:
                raise self.fail(f"{rkey}.modes", "the two modes must differ")
            w = freqs_w[np.array(picked) - 1]
            if np.any(w <= 0):
                raise self.fail(f"{rkey}.modes", "a chosen mode has zero frequency (the "
                                                 "stiffness is singular there)")
        else:
            w = 2 * math.pi * self.vector(ray["freqs"], f"{rkey}.freqs", 2)
            if np.any(w <= 0) or w[0] == w[1]:
                raise self.fail(f"{rkey}.freqs", "two different frequencies > 0 (Hz)")
        # zeta_i = a0 / (2 w_i) + a1 w_i / 2
        a = np.array([[1 / (2 * w[0]), w[0] / 2], [1 / (2 * w[1]), w[1] / 2]])
        a0, a1 = np.linalg.solve(a, zeta)
        return a0 * mass + a1 * stiffness

    def _integrator(self, value: Any) -> IntegratorSpec:
        tab = self.table(value, "integrator", required=("type", "dt"))
        kind = tab["type"]
        if not isinstance(kind, str) or kind not in INTEGRATOR_NAMES:
            hint = did_you_mean(kind, INTEGRATOR_NAMES) if isinstance(kind, str) else ""
            hint = f"; {hint}" if hint else ""
            raise self.fail("integrator.type", f"unknown integrator {_describe(kind)}{hint} "
                                               f"(one of: {', '.join(INTEGRATOR_NAMES)})")
        dt = self.number(tab["dt"], "integrator.dt", positive=True)
        time_scale = self.number(tab.get("time_scale", 1.0), "integrator.time_scale",
                                 positive=True)
        iterations = self.integer(tab.get("iterations", 1), "integrator.iterations", 1, 100)
        alpha = self.number(tab.get("alpha", 1.0), "integrator.alpha", lo=2 / 3, hi=1.0)
        rho = self.number(tab.get("rho_inf", 1.0), "integrator.rho_inf", lo=0.0, hi=1.0)
        return IntegratorSpec(kind, dt, time_scale, iterations, alpha, rho)

    def _experimental(self, value: Any, n: int) -> tuple[ExperimentalDof, ...]:
        if isinstance(value, dict):
            value = [value]  # [experimental] written once as a table
        if not isinstance(value, list) or not value:
            raise self.fail("experimental", "expected [[experimental]] entries (at least one)")
        out: list[ExperimentalDof] = []
        seen: dict[int, int] = {}
        seen_port: dict[int, int] = {}
        for i, entry in enumerate(value):
            key = f"experimental[{i}]"
            tab = self.table(entry, key, kind="experimental", required=("dof", "port_dof"))
            dof = self.integer(tab["dof"], f"{key}.dof", 0)
            if dof >= n:
                raise self.fail(f"{key}.dof", f"model DOF {dof} out of range 0..{n - 1}")
            if dof in seen:
                raise self.fail(f"{key}.dof", f"model DOF {dof} is already carried by "
                                              f"experimental[{seen[dof]}]")
            port = self.integer(tab["port_dof"], f"{key}.port_dof", 0)
            if port in seen_port:
                raise self.fail(f"{key}.port_dof", f"port DOF {port} is already used by "
                                                   f"experimental[{seen_port[port]}]")
            seen[dof], seen_port[port] = i, i
            factors = []
            for name in ("length_factor", "force_factor"):
                factors.append(None if name not in tab else
                               self.number(tab[name], f"{key}.{name}", positive=True))
            out.append(ExperimentalDof(dof, port, factors[0], factors[1]))
        return tuple(out)

    def _excitation(self, value: Any, n: int, dt: float, units: dict[str, str]) -> Excitation:
        tab = self.table(value, "excitation")
        scale = self.number(tab.get("scale", 1.0), "excitation.scale")
        influence = (self.vector(tab["influence"], "excitation.influence", n)
                     if "influence" in tab else np.ones(n))
        d0 = (self.vector(tab["initial_displacement"], "excitation.initial_displacement", n)
              if "initial_displacement" in tab else np.zeros(n))
        v0 = (self.vector(tab["initial_velocity"], "excitation.initial_velocity", n)
              if "initial_velocity" in tab else np.zeros(n))
        motion = tab.get("motion")
        record: tuple[np.ndarray, np.ndarray] | None = None
        if motion is not None:
            if not isinstance(motion, str) or not motion.strip() or "\0" in motion:
                raise self.fail("excitation.motion", f"expected a file name, got "
                                                     f"{_describe(motion)}")
            record = self._motion(motion, units)
        if "duration" in tab:
            duration = self.number(tab["duration"], "excitation.duration", positive=True)
        elif record is not None:
            duration = float(record[0][-1])
        else:
            raise self.fail("excitation.duration" if "excitation" in self.lines
                            else "excitation", "required without a motion (free vibration: "
                                               "give duration = SECONDS)")
        steps = round(duration / dt)
        if steps < 1:
            raise self.fail("excitation.duration", f"{duration:g} s is less than one step "
                                                   f"(dt = {dt:g} s)")
        if steps > MAX_STEPS:
            raise self.fail("excitation.duration", f"{steps} steps of {dt:g} s; at most "
                                                   f"{MAX_STEPS} are supported")
        accel = None
        if record is not None:
            t = np.arange(steps + 1) * dt
            accel = scale * np.interp(t, record[0], record[1], left=0.0, right=0.0)
        return Excitation(accel, influence, d0, v0, duration,
                          motion if isinstance(motion, str) else None, scale)

    def _motion(self, motion: str, units: dict[str, str]) -> tuple[np.ndarray, np.ndarray]:
        key = "excitation.motion"
        file = self.base_dir / motion
        try:
            text = file.read_text(encoding="utf-8", errors="replace")
        except OSError as exc:
            raise self.fail(key, f"cannot read {show(str(file), 200)}: "
                                 f"{exc.strerror or exc}") from None
        try:
            if file.suffix.lower() == ".at2":
                length = units.get("length", "m")
                if length not in G_IN:
                    raise ValueError(f"a PEER .AT2 record is in g; model.units.length = "
                                     f"{show(length)} has no g conversion (one of "
                                     f"{', '.join(G_IN)})")
                t, a = _read_at2(text)
                a = a * G_IN[length]
            else:
                t, a = _read_csv(text)
        except ValueError as exc:
            raise self.fail(key, f"{show(str(file), 200)}: {exc}") from None
        return t, a


def _modes(mass: np.ndarray, stiffness: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Circular frequencies (ascending) and mass-normalised mode shapes of (K, M)."""
    chol = np.linalg.cholesky(mass)
    inv = np.linalg.inv(chol)
    sym = inv @ (0.5 * (stiffness + stiffness.T)) @ inv.T
    lam, vec = np.linalg.eigh(sym)
    w = np.sqrt(np.clip(lam, 0.0, None))
    return w, inv.T @ vec


def _read_csv(text: str) -> tuple[np.ndarray, np.ndarray]:
    """Two columns time, accel; '#' comments and one header line are skipped."""
    times, values = [], []
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        cells = [c.strip() for c in re.split(r"[,;\s]+", line) if c.strip()]
        try:
            nums = [float(c) for c in cells]
        except ValueError:
            if not times:
                continue  # a header line
            raise ValueError(f"line {lineno}: not numbers: {show(raw, 60)}") from None
        if len(nums) < 2:
            raise ValueError(f"line {lineno}: expected two columns time, accel")
        times.append(nums[0])
        values.append(nums[1])
    return _checked(np.array(times), np.array(values))


def _read_at2(text: str) -> tuple[np.ndarray, np.ndarray]:
    """A PEER NGA .AT2 record: 4 header lines (NPTS and DT on the 4th), values in g."""
    lines = text.splitlines()
    if len(lines) < 5:
        raise ValueError("too short for a PEER .AT2 record (4 header lines, then values)")
    head = lines[3].upper()
    npts = re.search(r"NPTS\s*=?\s*(\d+)", head)
    dt = re.search(r"DT\s*=?\s*([0-9.Ee+-]+)", head)
    if not npts or not dt:
        raise ValueError("the 4th line does not give NPTS= and DT= (a PEER .AT2 header)")
    try:
        values = np.array([float(x) for x in " ".join(lines[4:]).split()])
        step = float(dt.group(1))
    except ValueError:
        raise ValueError("values after the header are not all numbers") from None
    count = int(npts.group(1))
    if len(values) < count:
        raise ValueError(f"NPTS = {count} but {len(values)} values follow")
    if not step > 0:
        raise ValueError(f"DT = {step:g} must be > 0")
    values = values[:count]
    return _checked(np.arange(count) * step, values)


def _checked(t: np.ndarray, a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    if len(t) < 2:
        raise ValueError("fewer than two samples")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(a))):
        raise ValueError("non-finite values")
    if np.any(np.diff(t) <= 0):
        i = int(np.argmax(np.diff(t) <= 0))
        raise ValueError(f"time does not increase at sample {i + 1} ({t[i + 1]:g} s)")
    return t, a
