"""Units: conversions to the station's mm/kN/s system and the errors for bad input."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from vcontroller import units
from vcontroller.csi.config import load

EXAMPLES = Path(__file__).resolve().parents[2] / "examples" / "csi"


@pytest.mark.parametrize(
    ("dimension", "unit", "expected"),
    [
        ("Length", "mm", 1.0),
        ("Length", "m", 1000.0),
        ("Length", "cm", 10.0),
        ("Length", "in", 25.4),
        ("Length", "ft", 304.8),
        ("Force", "kN", 1.0),
        ("Force", "N", 1e-3),
        ("Force", "lbf", 4.4482216152605e-3),
        ("Force", "kip", 4.4482216152605),
        ("Force", "MN", 1e3),
        ("Time", "s", 1.0),
        ("Time", "Sec", 1.0),
        ("Time", "ms", 1e-3),
        ("Time", "min", 60.0),
        ("Angle", "rad", 1.0),
        ("Angle", "deg", math.pi / 180.0),
        ("Velocity", "in/Sec", 25.4),
        ("Acceleration", "in/Sec^2", 25.4),
        ("Acceleration", "g", 9806.65),
        ("Stiffness", "kN/mm", 1.0),
        ("Stiffness", "kip/in", 4.4482216152605 / 25.4),
        ("Stiffness", "N/m", 1e-6),
        ("Stress", "MPa", 1e-3),
        ("Stress", "kPa", 1e-6),
        ("Pressure", "psi", 6.894757293168361e-6),
        ("Pressure", "ksi", 6.894757293168361e-3),
        ("Strain", "in/in", 1.0),
        ("Strain", "%", 0.01),
        ("Strain", "ue", 1e-6),
        ("Unitless", "unitless", 1.0),
        ("Percent", "%", 1.0),
        ("Volts", "V", 1.0),
        ("Voltage", "mV", 1e-3),
        ("Frequency", "Hz", 1.0),
        ("Mass", "kg", 1e-6),  # 1 kg = 1e-6 kN·s²/mm
        ("Mass", "t", 1e-3),
        ("Area", "in^2", 645.16),
        ("Area", "Sq.in", 645.16),
        ("Volume", "Cu.in", 16387.064),
        ("Damping", "kip-Sec/in", 4.4482216152605 / 25.4),
        ("Torque", "in-kip", 25.4 * 4.4482216152605),
        ("Energy", "J", 1.0),
        ("StressIntensity", "MPa*m^0.5", 1e-3 * math.sqrt(1000.0)),
        ("Thermal_Expansion_Strain", "(in/in)/deg_F", 1.8),
        ("Area", "mm²", 1.0),
    ],
)
def test_factor(dimension: str, unit: str, expected: float) -> None:
    assert units.factor(dimension, unit) == pytest.approx(expected, rel=1e-12)
    assert units.to_system(2.0, dimension, unit) == pytest.approx(2.0 * expected, rel=1e-12)


def test_system_units_are_exact_identity() -> None:
    for dim in units.dimensions():
        sys_unit = units.system_unit(dim)
        assert units.factor(dim, sys_unit) == 1.0
        assert units.to_system(0.1, dim, sys_unit) == 0.1
        assert units.from_system(0.1, dim, sys_unit) == 0.1


def test_every_listed_unit_parses() -> None:
    for dim in units.dimensions():
        assert units.units(dim)[0] == units.system_unit(dim)
        for unit in units.units(dim):
            assert units.is_valid(dim, unit), (dim, unit)


def test_temperature_has_an_offset() -> None:
    assert units.to_system(32.0, "Temperature", "deg_F") == pytest.approx(0.0, abs=1e-12)
    assert units.to_system(212.0, "Temperature", "deg_F") == pytest.approx(100.0)
    assert units.to_system(273.15, "Temperature", "K") == pytest.approx(0.0, abs=1e-12)
    assert units.from_system(40.0, "Temperature", "deg_F") == pytest.approx(104.0)
    # a temperature difference has none
    assert units.to_system(9.0, "Temp_Tolerance", "deg_F") == pytest.approx(5.0)
    assert units.to_system(9.0, "TemperatureRate", "deg_F/Sec") == pytest.approx(5.0)
    with pytest.raises(ValueError, match="offset"):
        units.factor("Temperature", "deg_F")


def test_dimension_aliases_and_case() -> None:
    assert units.canonical_dimension("Volts") == "Voltage"
    assert units.canonical_dimension("VoltsRate") == "VoltageRate"
    assert units.canonical_dimension("length") == "Length"
    assert units.system_unit("Force") == "kN"
    assert units.system_unit("Stiffness") == "kN/mm"


def test_unknown_dimension_names_it() -> None:
    with pytest.raises(ValueError, match=r"unknown dimension 'Lenght'.*Length"):
        units.to_system(1.0, "Lenght", "mm")


def test_unknown_unit_names_unit_and_dimension() -> None:
    with pytest.raises(ValueError, match=r"unknown unit 'furlong' for dimension 'Length'"):
        units.to_system(1.0, "Length", "furlong")
    with pytest.raises(ValueError, match=r"unknown unit 'in\^' for dimension 'Length'"):
        units.factor("Length", "in^")
    with pytest.raises(units.UnitError):
        units.factor("Force", "")


def test_unit_of_another_dimension_is_refused() -> None:
    with pytest.raises(ValueError, match=r"'kip' is a Force unit, not a Length unit"):
        units.to_system(1.0, "Length", "kip")
    with pytest.raises(ValueError, match="not a Stress unit"):
        units.factor("Stress", "kN/mm")
    assert not units.is_valid("Velocity", "in")


def test_unit_must_be_a_string() -> None:
    with pytest.raises(ValueError, match="string"):
        units.to_system(1.0, "Length", 25.4)  # type: ignore[arg-type]


def test_all_example_dimension_units_are_understood() -> None:
    paths = sorted(EXAMPLES.glob("*.mtscs"))
    assert [p.name for p in paths] == ["OpenFresco_mNEES.mtscs", "TwoActuators_2DOF.mtscs"]
    for path in paths:
        dimension_units = list(load(path).dimensionUnits)
        assert dimension_units, path.name
        for du in dimension_units:
            assert units.is_valid(du.dimension, du.unit), (path.name, du)


@given(
    st.floats(allow_nan=False, allow_infinity=False, min_value=-1e12, max_value=1e12),
    st.sampled_from(
        [
            ("Length", "in"),
            ("Force", "kip"),
            ("Stress", "ksi"),
            ("Temperature", "deg_F"),
            ("Angle", "deg"),
            ("Mass", "lb"),
            ("Damping", "kip-Sec/in"),
        ]
    ),
)
def test_round_trip(value: float, dim_unit: tuple[str, str]) -> None:
    dim, unit = dim_unit
    back = units.from_system(units.to_system(value, dim, unit), dim, unit)
    assert back == pytest.approx(value, rel=1e-12, abs=1e-9)


@given(st.floats(allow_nan=False, allow_infinity=False))
def test_convert_same_unit_is_exact(value: float) -> None:
    assert units.convert(value, "Length", "in", "in") == value
    assert units.convert(value, "Length", "mm", "mm") == value


def test_convert_between_units() -> None:
    assert units.convert(1.0, "Length", "in", "mm") == 25.4
    assert units.convert(1.0, "Force", "kip", "lbf") == pytest.approx(1000.0)
    assert units.convert(100.0, "Temperature", "deg_C", "deg_F") == pytest.approx(212.0)
