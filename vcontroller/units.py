"""Dimensions and units, and conversion to the station's system units.

The station computes in one coherent unit system: mm, kN, s (so stiffness is kN/mm, stress
kN/mm², mass kN·s²/mm), rad, °C, V.  Clients such as the CSI interface speak whatever units the
lab's ``.mtscs`` DimensionUnitSet names ("in", "kip", "Sec", "in/Sec^2", "kip-Sec/in", ...).

Rather than list every spelling of every compound unit, a unit is parsed as a product of
*atoms* (``in``, ``kip``, ``Sec``, ``Sq.in``, ``MPa``, ...) with ``*``, ``-`` or ``·`` for
products, ``/`` for quotients (a product binds tighter: ``kip-Sec/in`` = (kip·Sec)/in, and
``in/in/Sec`` = (in/in)/Sec), ``^n`` (n may be negative or fractional), ``²``/``³`` and
parentheses.  Each dimension knows its system unit; a unit belongs to a dimension when its
parsed physical dimension matches, which catches a Force unit given for Length.

Temperatures are the one affine case: ``deg_F`` under ``Temperature`` has an offset, while in
compound units (``deg_F/Sec``) and under ``Temp_Tolerance`` it is a temperature difference.

Unknown dimensions and units raise ``UnitError`` (a ``ValueError``) naming both.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from fractions import Fraction
from functools import lru_cache

from vcontroller.text import did_you_mean

__all__ = [
    "UnitError",
    "canonical_dimension",
    "convert",
    "dimensions",
    "factor",
    "from_system",
    "is_valid",
    "system_unit",
    "to_system",
    "units",
]


class UnitError(ValueError):
    """An unknown dimension or unit, or a unit that does not belong to the dimension."""


# Base quantities of the internal vector, in internal base units:
# length mm, force kN, time s, angle rad, temperature difference K (= °C), voltage V,
# current A, count (cycles / segments), decade (logarithmic frequency).
_BASES = ("L", "F", "T", "A", "K", "V", "I", "N", "D")
_Vec = tuple[Fraction, ...]


def _v(**exps: float) -> _Vec:
    return tuple(Fraction(exps.get(b, 0)) for b in _BASES)


_ZERO = _v()

_KG = 1e-6  # 1 kg = 1 N·s²/m = 1e-3 kN·s² / 1e3 mm
_MASS = _v(F=1, T=2, L=-1)
_PA = 1e-9  # 1 N/m² in kN/mm²
_PRESS = _v(F=1, L=-2)
_PSI = 6.894757293168361e-6  # lbf/in² in kN/mm² (0.45359237 kg · 9.80665 m/s² / 0.0254² m²)
_LBF = 4.4482216152605e-3  # kN (exact definition: 0.45359237 kg × 9.80665 m/s²)
_GAL = 3785411.784  # US gallon in mm³

# atom -> (scale to internal base units, dimension vector)
_ATOMS: dict[str, tuple[float, _Vec]] = {
    # length
    "mm": (1.0, _v(L=1)),
    "cm": (10.0, _v(L=1)),
    "m": (1000.0, _v(L=1)),
    "km": (1e6, _v(L=1)),
    "um": (1e-3, _v(L=1)),
    "µm": (1e-3, _v(L=1)),
    "μm": (1e-3, _v(L=1)),
    "micron": (1e-3, _v(L=1)),
    "nm": (1e-6, _v(L=1)),
    "in": (25.4, _v(L=1)),
    "inch": (25.4, _v(L=1)),
    "mil": (0.0254, _v(L=1)),
    "ft": (304.8, _v(L=1)),
    "yd": (914.4, _v(L=1)),
    # area / volume spellings used by MTS
    "Sq.mm": (1.0, _v(L=2)),
    "Sq.cm": (100.0, _v(L=2)),
    "Sq.m": (1e6, _v(L=2)),
    "Sq.in": (645.16, _v(L=2)),
    "Sq.ft": (92903.04, _v(L=2)),
    "Cu.mm": (1.0, _v(L=3)),
    "Cu.cm": (1000.0, _v(L=3)),
    "Cu.m": (1e9, _v(L=3)),
    "Cu.in": (16387.064, _v(L=3)),
    "Cu.ft": (28316846.592, _v(L=3)),
    "L": (1e6, _v(L=3)),
    "l": (1e6, _v(L=3)),
    "mL": (1e3, _v(L=3)),
    "ml": (1e3, _v(L=3)),
    "gal": (_GAL, _v(L=3)),
    "gpm": (_GAL / 60.0, _v(L=3, T=-1)),
    "lpm": (1e6 / 60.0, _v(L=3, T=-1)),
    # force
    "kN": (1.0, _v(F=1)),
    "N": (1e-3, _v(F=1)),
    "mN": (1e-6, _v(F=1)),
    "MN": (1e3, _v(F=1)),
    "lbf": (_LBF, _v(F=1)),
    "kip": (_LBF * 1e3, _v(F=1)),
    "kips": (_LBF * 1e3, _v(F=1)),
    "klbf": (_LBF * 1e3, _v(F=1)),
    "kgf": (9.80665e-3, _v(F=1)),
    # time
    "s": (1.0, _v(T=1)),
    "sec": (1.0, _v(T=1)),
    "Sec": (1.0, _v(T=1)),
    "ms": (1e-3, _v(T=1)),
    "msec": (1e-3, _v(T=1)),
    "us": (1e-6, _v(T=1)),
    "µs": (1e-6, _v(T=1)),
    "min": (60.0, _v(T=1)),
    "Min": (60.0, _v(T=1)),
    "hr": (3600.0, _v(T=1)),
    "h": (3600.0, _v(T=1)),
    # frequency
    "Hz": (1.0, _v(T=-1)),
    "kHz": (1e3, _v(T=-1)),
    "rpm": (2.0 * math.pi / 60.0, _v(A=1, T=-1)),
    "decade": (1.0, _v(D=1)),
    "decades": (1.0, _v(D=1)),
    "octave": (math.log10(2.0), _v(D=1)),
    "octaves": (math.log10(2.0), _v(D=1)),
    # angle
    "rad": (1.0, _v(A=1)),
    "mrad": (1e-3, _v(A=1)),
    "deg": (math.pi / 180.0, _v(A=1)),
    "°": (math.pi / 180.0, _v(A=1)),
    "rev": (2.0 * math.pi, _v(A=1)),
    # temperature (differences; Temperature adds the offsets)
    "deg_C": (1.0, _v(K=1)),
    "degC": (1.0, _v(K=1)),
    "°C": (1.0, _v(K=1)),
    "K": (1.0, _v(K=1)),
    "deg_F": (5.0 / 9.0, _v(K=1)),
    "degF": (5.0 / 9.0, _v(K=1)),
    "°F": (5.0 / 9.0, _v(K=1)),
    # electrical
    "V": (1.0, _v(V=1)),
    "mV": (1e-3, _v(V=1)),
    "uV": (1e-6, _v(V=1)),
    "µV": (1e-6, _v(V=1)),
    "kV": (1e3, _v(V=1)),
    "A": (1.0, _v(I=1)),
    "mA": (1e-3, _v(I=1)),
    "uA": (1e-6, _v(I=1)),
    "µA": (1e-6, _v(I=1)),
    "ohm": (1.0, _v(V=1, I=-1)),
    "ohms": (1.0, _v(V=1, I=-1)),
    "Ω": (1.0, _v(V=1, I=-1)),
    "kohm": (1e3, _v(V=1, I=-1)),
    "Wb": (1.0, _v(V=1, T=1)),
    # pressure / stress
    "Pa": (_PA, _PRESS),
    "kPa": (_PA * 1e3, _PRESS),
    "MPa": (_PA * 1e6, _PRESS),
    "GPa": (_PA * 1e9, _PRESS),
    "bar": (_PA * 1e5, _PRESS),
    "psi": (_PSI, _PRESS),
    "ksi": (_PSI * 1e3, _PRESS),
    # energy / power
    "J": (1.0, _v(F=1, L=1)),
    "kJ": (1e3, _v(F=1, L=1)),
    "W": (1.0, _v(F=1, L=1, T=-1)),
    "kW": (1e3, _v(F=1, L=1, T=-1)),
    # mass (coherent station unit is kN·s²/mm)
    "kg": (_KG, _MASS),
    "g": (_KG * 1e-3, _MASS),
    "t": (_KG * 1e3, _MASS),
    "lb": (_KG * 0.45359237, _MASS),
    "lbm": (_KG * 0.45359237, _MASS),
    "slug": (_KG * 14.593902937206364, _MASS),
    # linear density (fibres)
    "tex": (_KG * 1e-9, _v(F=1, T=2, L=-2)),  # 1 g/km = 1e-3 kg / 1e6 mm
    "dtex": (_KG * 1e-10, _v(F=1, T=2, L=-2)),
    "denier": (_KG * 1e-9 / 9.0, _v(F=1, T=2, L=-2)),  # 1 g / 9 km
    # counts
    "cycle": (1.0, _v(N=1)),
    "cycles": (1.0, _v(N=1)),
    "segment": (1.0, _v(N=1)),
    "segments": (1.0, _v(N=1)),
    "count": (1.0, _v(N=1)),
    "counts": (1.0, _v(N=1)),
    # dimensionless
    "unitless": (1.0, _ZERO),
    "unity": (1.0, _ZERO),
    "none": (1.0, _ZERO),
    "%": (0.01, _ZERO),
    "ppm": (1e-6, _ZERO),
    "ue": (1e-6, _ZERO),
    "µe": (1e-6, _ZERO),
    "µε": (1e-6, _ZERO),
    "με": (1e-6, _ZERO),
    "microstrain": (1e-6, _ZERO),
}

# Absolute temperatures: unit -> (scale, offset) so that °C = value·scale + offset.
_TEMPERATURE_ABS: dict[str, tuple[float, float]] = {
    "deg_C": (1.0, 0.0),
    "degC": (1.0, 0.0),
    "°C": (1.0, 0.0),
    "K": (1.0, -273.15),
    "deg_F": (5.0 / 9.0, -32.0 * 5.0 / 9.0),
    "degF": (5.0 / 9.0, -32.0 * 5.0 / 9.0),
    "°F": (5.0 / 9.0, -32.0 * 5.0 / 9.0),
}

_G = 9806.65  # standard gravity in mm/s²


@dataclass(frozen=True, slots=True)
class _Dimension:
    name: str
    system_unit: str
    listed: tuple[str, ...]
    extras: tuple[tuple[str, float], ...] = ()  # units outside the atom algebra: (unit, scale)
    affine: bool = False


def _d(name: str, system: str, *listed: str, extras: tuple[tuple[str, float], ...] = ()):
    return _Dimension(name, system, (system, *[u for u in listed if u != system]), extras)


_DIMENSION_LIST: tuple[_Dimension, ...] = (
    _d("Acceleration", "mm/s^2", "m/s^2", "in/s^2", "in/Sec^2", "g", extras=(("g", _G),)),
    _d("Acceleration_Linear", "mm/s^2", "m/s^2", "in/Sec^2", "g", extras=(("g", _G),)),
    _d("Acceleration_LinearRate", "mm/s^3", "m/s^3", "in/Sec^3", "g/s", extras=(("g/s", _G),)),
    _d("Acceleration_Rotary", "rad/s^2", "deg/s^2", "deg/Sec^2"),
    _d("Acceleration_RotaryRate", "rad/s^3", "deg/s^3", "deg/Sec^3"),
    _d("AccelerationRate", "mm/s^3", "m/s^3", "in/Sec^3", "g/s", extras=(("g/s", _G),)),
    _d("Angle", "rad", "deg", "mrad", "rev"),
    _d("AngleRate", "rad/s", "deg/s", "deg/Sec", "rpm"),
    _d("Area", "mm^2", "cm^2", "m^2", "in^2", "Sq.in"),
    _d("AreaRate", "mm^2/s", "in^2/Sec"),
    _d("Compliance", "mm^2/kN", "in^2/kip", "m^2/N"),
    _d("CrackGrowthRate", "mm/cycle", "m/cycle", "in/cycle"),
    _d("Damping", "kN*s/mm", "N*s/m", "kN*s/m", "kip-Sec/in"),
    _d("Damping_Angular", "kN*mm*s/rad", "N*m*s/rad", "in-kip-Sec/deg"),
    _d("Damping_Linear", "kN*s/mm", "N*s/m", "kN*s/m", "kip-Sec/in"),
    _d("Density", "kN/mm^3", "N/m^3", "kN/m^3", "kip/in^3", "lbf/in^3"),
    _d("ElectricCurrent", "A", "mA"),
    _d("ElectricResistance", "ohm", "ohms", "kohm"),
    _d("Energy", "J", "kJ", "kN*mm", "N*m", "in-kip", "ft-lbf"),
    _d("Energy/Mass", "J/kg", "in-kip/lb"),
    _d("Energy/UnitArea", "J/mm^2", "J/m^2", "in-kip/in^2"),
    _d("Energy/UnitVolume", "J/mm^3", "J/m^3", "in-kip/in^3"),
    _d("EPA", "J/mm^2", "J/m^2", "kip-in/Sq.in"),
    _d("EPV", "J/mm^3", "J/m^3", "in-kip/Cu.in"),
    _d("FiberDimension", "kg/m", "g/m", "lb/in", "tex", "denier"),
    _d("FiberStress", "N/tex", "lbf/denier"),
    _d("Force", "kN", "N", "MN", "lbf", "kip"),
    _d("ForceRate", "kN/s", "N/s", "lbf/Sec", "kip/Sec"),
    _d("Frequency", "Hz", "kHz"),
    _d("FrequencyExponentialRate", "decade/s", "decade/Sec", "octave/s"),
    _d("FrequencyRate", "Hz/s", "Hz/Sec"),
    _d("InverseLength", "1/mm", "1/m", "1/in"),
    _d("InverseStiffness", "mm/kN", "m/N", "in/kip"),
    _d("Length", "mm", "cm", "m", "in", "ft"),
    _d("LengthRate", "mm/s", "m/s", "in/Sec"),
    _d("MagneticFlux", "Wb"),
    _d("MagneticFluxDensity", "Wb/mm^2", "Wb/m^2", "T", extras=(("T", 1e-6),)),
    _d("Mass", "kN*s^2/mm", "kg", "t", "lb", "kip*s^2/in"),
    _d("Percent", "%"),
    _d("PercentRate", "%/s", "%/Sec"),
    _d("Power", "W", "kW", "kN*mm/s"),
    _d("Pressure", "kN/mm^2", "MPa", "kPa", "Pa", "bar", "psi", "ksi"),
    _d("PressureRate", "kN/mm^2/s", "MPa/s", "psi/Sec", "ksi/Sec"),
    _d("Ratio", "unity", "%"),
    _d("RatioRate", "unity/s", "unity/Sec"),
    _d("SegmentCount", "segments"),
    _d("SegmentNumber", "segment"),
    _d("Sensitivity", "V/V", "mV/V"),
    _d("Stiffness", "kN/mm", "N/mm", "kN/m", "N/m", "kip/in", "lbf/in"),
    _d("Stiffness_Angular", "kN*mm/rad", "N*m/rad", "in-kip/deg"),
    _d("Stiffness_Linear", "kN/mm", "N/mm", "kN/m", "kip/in", "lbf/in"),
    _d("Strain", "mm/mm", "m/m", "in/in", "%", "ue"),
    _d("StrainRate", "mm/mm/s", "in/in/Sec", "%/s"),
    _d("Stress", "kN/mm^2", "MPa", "kPa", "Pa", "psi", "ksi"),
    _d("StressIntensity", "kN/mm^1.5", "MPa*m^0.5", "kip/in^1.5", "ksi*in^0.5"),
    _d("StressIntensityRate", "kN/mm^1.5/s", "MPa*m^0.5/s", "kip/in^1.5/Sec"),
    _d("StressRate", "kN/mm^2/s", "MPa/s", "kip/in^2/Sec", "ksi/Sec"),
    _d("Temp_Tolerance", "deg_C", "K", "deg_F"),
    _Dimension("Temperature", "deg_C", ("deg_C", "K", "deg_F"), affine=True),
    _d("TemperatureRate", "deg_C/s", "K/s", "deg_F/Sec"),
    _d("Thermal_Expansion_Strain", "(mm/mm)/deg_C", "1/K", "(in/in)/deg_F"),
    _d("Time", "s", "Sec", "ms", "min", "hr"),
    _d("Torque", "kN*mm", "N*m", "kN*m", "in-kip", "in-lbf", "ft-lbf"),
    _d("TorqueRate", "kN*mm/s", "N*m/s", "in-kip/Sec"),
    _d("Unitless", "unitless"),
    _d("Velocity", "mm/s", "m/s", "in/s", "in/Sec"),
    _d("Voltage", "V", "mV"),
    _d("VoltageRate", "V/s", "V/Sec"),
    _d("Volume", "mm^3", "cm^3", "m^3", "L", "in^3", "Cu.in"),
    _d("VolumeRate", "mm^3/s", "L/min", "lpm", "in^3/Sec", "gpm"),
)

_DIMENSIONS: dict[str, _Dimension] = {d.name: d for d in _DIMENSION_LIST}

# Other spellings of dimension names: MTS writes "Volts"; the station writes "Voltage".
_ALIASES: dict[str, str] = {
    "volts": "Voltage",
    "voltsrate": "VoltageRate",
    "voltagerate": "VoltageRate",
    "current": "ElectricCurrent",
    "resistance": "ElectricResistance",
    "temp_tolerance": "Temp_Tolerance",
}
_BY_FOLDED: dict[str, str] = {name.casefold(): name for name in _DIMENSIONS}
_BY_FOLDED.update(_ALIASES)

# ------------------------------------------------------------------ unit expressions

_TOKEN = re.compile(
    r"\s*(?:"
    r"(?P<num>\d+(?:\.\d+)?)"
    r"|(?P<name>[A-Za-z_%µμ°Ωε][A-Za-z0-9_.%µμ°Ωε]*)"
    r"|(?P<op>[-*·/^()²³+])"
    r")"
)


class _ParseFail(Exception):
    """A unit expression that does not parse (turned into a UnitError with context)."""


def _tokenize(text: str) -> list[tuple[str, str]]:
    out: list[tuple[str, str]] = []
    pos = 0
    text = text.strip()
    while pos < len(text):
        m = _TOKEN.match(text, pos)
        if m is None or m.end() == pos:
            raise _ParseFail(f"unexpected character {text[pos]!r}")
        kind = m.lastgroup
        assert kind is not None
        out.append((kind, m.group(kind)))
        pos = m.end()
    return out


class _Parser:
    """Recursive descent: quotient := product ('/' product)*; product := power ('*' power)*.

    ``-`` and ``·`` are products too; ``^n``, ``²`` and ``³`` are powers.
    """

    def __init__(self, text: str) -> None:
        self.toks = _tokenize(text)
        self.i = 0

    def peek(self) -> tuple[str, str] | None:
        return self.toks[self.i] if self.i < len(self.toks) else None

    def take(self) -> tuple[str, str]:
        tok = self.peek()
        if tok is None:
            raise _ParseFail("unexpected end of unit")
        self.i += 1
        return tok

    def parse(self) -> tuple[float, _Vec]:
        result = self.quotient()
        if self.peek() is not None:
            raise _ParseFail(f"unexpected {self.peek()[1]!r}")  # type: ignore[index]
        return result

    def quotient(self) -> tuple[float, _Vec]:
        scale, vec = self.product()
        while self.peek() == ("op", "/"):
            self.take()
            s2, v2 = self.product()
            scale /= s2
            vec = tuple(a - b for a, b in zip(vec, v2, strict=True))
        return scale, vec

    def product(self) -> tuple[float, _Vec]:
        scale, vec = self.power()
        while self.peek() in (("op", "*"), ("op", "-"), ("op", "·")):
            self.take()
            s2, v2 = self.power()
            scale *= s2
            vec = tuple(a + b for a, b in zip(vec, v2, strict=True))
        return scale, vec

    def power(self) -> tuple[float, _Vec]:
        scale, vec = self.atom()
        while True:
            tok = self.peek()
            if tok == ("op", "^"):
                self.take()
                sign = 1
                if self.peek() in (("op", "-"), ("op", "+")):
                    sign = -1 if self.take()[1] == "-" else 1
                kind, text = self.take()
                if kind != "num":
                    raise _ParseFail(f"exponent expected after '^', got {text!r}")
                exp = sign * Fraction(text)
            elif tok in (("op", "²"), ("op", "³")):
                self.take()
                exp = Fraction(2 if tok[1] == "²" else 3)
            else:
                return scale, vec
            scale = scale ** float(exp)
            vec = tuple(a * exp for a in vec)

    def atom(self) -> tuple[float, _Vec]:
        kind, text = self.take()
        if kind == "num":
            return float(text), _ZERO
        if kind == "name":
            if text not in _ATOMS:
                raise _ParseFail(f"unknown unit {text!r}")
            return _ATOMS[text]
        if text == "(":
            inner = self.quotient()
            if self.take() != ("op", ")"):
                raise _ParseFail("')' expected")
            return inner
        raise _ParseFail(f"unexpected {text!r}")


@lru_cache(maxsize=1024)
def _parse(unit: str) -> tuple[float, _Vec] | str:
    """(scale, vector) of a unit expression, or the reason it does not parse."""
    try:
        return _Parser(unit).parse()
    except _ParseFail as exc:
        return str(exc)


def _dimension(name: str) -> _Dimension:
    if not isinstance(name, str):
        raise UnitError(f"dimension must be a string, not {type(name).__name__}")
    if name in _DIMENSIONS:
        return _DIMENSIONS[name]
    canon = _BY_FOLDED.get(name.strip().casefold())
    if canon is not None:
        return _DIMENSIONS[canon]
    hint = did_you_mean(name, _DIMENSIONS, n=3, quote="", sep=", ")
    hint = f"; {hint}" if hint else ""
    raise UnitError(f"unknown dimension {name!r}{hint}")


def _dimension_of(vec: _Vec) -> str | None:
    for d in _DIMENSION_LIST:
        parsed = _parse(d.system_unit)
        if isinstance(parsed, tuple) and parsed[1] == vec:
            return d.name
    return None


@lru_cache(maxsize=1024)
def _affine(dimension: str, unit: str) -> tuple[float, float]:
    """(scale, offset) so that system value = value·scale + offset."""
    dim = _dimension(dimension)
    if not isinstance(unit, str):
        raise UnitError(f"unit must be a string, not {type(unit).__name__}")
    unit_s = unit.strip()
    if dim.affine and unit_s in _TEMPERATURE_ABS:
        return _TEMPERATURE_ABS[unit_s]
    for name, scale in dim.extras:
        if unit_s == name:
            return scale, 0.0
    sys_parsed = _parse(dim.system_unit)
    assert isinstance(sys_parsed, tuple), dim.system_unit
    sys_scale, sys_vec = sys_parsed
    parsed = _parse(unit_s)
    if isinstance(parsed, str):
        reason = "" if parsed == f"unknown unit {unit_s!r}" else f"{parsed}; "
        raise UnitError(
            f"unknown unit {unit!r} for dimension {dim.name!r} ({reason}"
            f"system unit {dim.system_unit}; e.g. {', '.join(dim.listed)})"
        )
    scale, vec = parsed
    if vec != sys_vec:
        other = _dimension_of(vec)
        what = f"a {other} unit" if other else "not a unit of that dimension"
        raise UnitError(
            f"unit {unit!r} is {what}, not a {dim.name} unit "
            f"(system unit {dim.system_unit}; e.g. {', '.join(dim.listed)})"
        )
    # (a compound temperature unit such as deg_F/Sec is a difference: no offset)
    return scale / sys_scale, 0.0


# ------------------------------------------------------------------ public API


def dimensions() -> list[str]:
    """Canonical names of all known dimensions, sorted."""
    return sorted(_DIMENSIONS)


def canonical_dimension(dimension: str) -> str:
    """The canonical spelling of a dimension name ("volts" -> "Voltage")."""
    return _dimension(dimension).name


def system_unit(dimension: str) -> str:
    """The station's (system) unit of a dimension, e.g. "mm" for Length."""
    return _dimension(dimension).system_unit


def units(dimension: str) -> tuple[str, ...]:
    """Commonly used units of a dimension, system unit first (others also parse)."""
    return _dimension(dimension).listed


def is_valid(dimension: str, unit: str) -> bool:
    """True when ``unit`` is a known unit of ``dimension``."""
    try:
        _affine(dimension, unit)
    except UnitError:
        return False
    return True


def factor(dimension: str, unit: str) -> float:
    """Multiplier taking a value in ``unit`` to system units (UnitError for offset units)."""
    scale, offset = _affine(dimension, unit)
    if offset != 0.0:
        raise UnitError(
            f"unit {unit!r} of dimension {canonical_dimension(dimension)!r} has an offset; "
            "use to_system()/from_system()"
        )
    return scale


def to_system(value: float, dimension: str, unit: str) -> float:
    """Convert ``value`` given in ``unit`` to the dimension's system unit."""
    scale, offset = _affine(dimension, unit)
    if scale == 1.0 and offset == 0.0:
        return float(value)
    return value * scale + offset


def from_system(value: float, dimension: str, unit: str) -> float:
    """Convert ``value`` in the dimension's system unit to ``unit``."""
    scale, offset = _affine(dimension, unit)
    if scale == 1.0 and offset == 0.0:
        return float(value)
    return (value - offset) / scale


def convert(value: float, dimension: str, from_unit: str, to_unit: str) -> float:
    """Convert ``value`` between two units of one dimension (exact when they are equal)."""
    if from_unit == to_unit:
        _affine(dimension, from_unit)  # still reject unknown units
        return float(value)
    return from_system(to_system(value, dimension, from_unit), dimension, to_unit)
