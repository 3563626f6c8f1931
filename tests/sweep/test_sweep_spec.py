"""--vary SPECs and designs (vcontroller/hybrid/sweep_spec.py): what each form expands to,
the Latin hypercube seeded and stratified, and every bad SPEC a message naming its key."""

from __future__ import annotations

import math
from statistics import NormalDist

import pytest

from vcontroller.hybrid.sweep_spec import SpecError, case_overrides, case_table, parse_vary


def test_a_list_holds_toml_values_and_bare_words() -> None:
    v = parse_vary('compensator.type="polynomial",none,"benchmark"')
    assert v.key == "compensator.type" and v.kind == "list"
    assert v.values == ("polynomial", "none", "benchmark") and not v.numeric
    w = parse_vary("model.excitation.initial_displacement=[0.005],[0.01, 2]")
    assert w.values == ([0.005], [0.01, 2])
    assert parse_vary('calculated["Swivel friction"].params.fc=1,2.5').values == (1, 2.5)


def test_ranges_are_linear_or_geometric_with_the_ends_as_given() -> None:
    assert parse_vary("actuator.delay=0:0.01:5").values == (0.0, 0.0025, 0.005, 0.0075, 0.01)
    log = parse_vary("actuator.delay=0.001:0.1:3:log")
    assert log.kind == "log" and log.values[0] == 0.001 and log.values[-1] == 0.1
    assert log.values[1] == pytest.approx(0.01, rel=1e-12)
    assert parse_vary("x.y=2:2:1").values == (2.0,)


def test_a_grid_has_every_combination_in_order() -> None:
    a, b = parse_vary("a.x=1,2"), parse_vary("b.y=0:1:3")
    assert case_table([a, b], "grid", None, 0) == [
        (1, 0.0), (1, 0.5), (1, 1.0), (2, 0.0), (2, 0.5), (2, 1.0)]


def test_a_latin_hypercube_is_seeded_and_has_one_case_per_stratum() -> None:
    varies = [parse_vary("a.x=uniform(0,10)"), parse_vary("b.y=normal(5,0.5)"),
              parse_vary("c.z=1:100:2:log"), parse_vary('d.w="p","q"')]
    first = case_table(varies, "lhs", 20, 7)
    assert first == case_table(varies, "lhs", 20, 7)  # the same seed, the same cases
    assert first != case_table(varies, "lhs", 20, 8)
    xs = sorted(c[0] for c in first)
    assert [math.floor(x / 0.5) for x in xs] == list(range(20))  # one per twentieth
    assert all(1 <= c[2] <= 100 for c in first)
    assert {c[3] for c in first} == {"p", "q"}
    ps = sorted(NormalDist(5, 0.5).cdf(c[1]) for c in first)  # the normal's quantiles
    assert [math.floor(p * 20) for p in ps] == list(range(20))


def test_case_overrides_split_station_and_model_keys() -> None:
    st, mo = case_overrides(["actuator.delay", "model.excitation.scale", "compensator.type"],
                            (0.004, 2, "none"))
    assert st == ["actuator.delay=0.004", 'compensator.type="none"']
    assert mo == ["excitation.scale=2"]


@pytest.mark.parametrize(("spec", "message"), [
    ("actuator.delay=0:0.01", "actuator.delay=0:0.01: a range is a:b:n"),
    ("actuator.delay=1:2:0", "actuator.delay=1:2:0: a range needs n >= 1"),
    ("actuator.delay=0:1:3:log", "actuator.delay=0:1:3:log: a log range needs positive ends"),
    ("actuator.delay=normal(0,-1)", "actuator.delay=normal(0,-1): normal(mu, sigma) needs"),
    ("actuator.delay=uniform(2,1)", "actuator.delay=uniform(2,1): uniform(a, b) needs a < b"),
    ("actuator.delay=gauss(0,1)", "actuator.delay=gauss(0,1): unknown distribution"),
    ("actuator.delay=1,,2", "actuator.delay: an empty value in the list"),
    ('actuator.delay="open', "actuator.delay: '\"open' is not a TOML value"),
    ("actuator.delay=", "actuator.delay: no values after '='"),
    ("actuator.delay", "'actuator.delay': expected KEY=SPEC"),
])
def test_a_bad_spec_names_its_key(spec: str, message: str) -> None:
    with pytest.raises(SpecError) as info:
        parse_vary(spec)
    assert message in str(info.value)


def test_design_problems_name_the_key() -> None:
    dist = parse_vary("actuator.delay=normal(0.01,0.001)")
    with pytest.raises(SpecError, match=r"actuator.delay=normal\(0.01,0.001\): a distribution "
                       "needs --design lhs"):
        case_table([dist], "grid", None, 0)
    with pytest.raises(SpecError, match="--design lhs needs --samples N"):
        case_table([dist], "lhs", None, 0)
    with pytest.raises(SpecError, match=r"--vary a\.x: given twice"):
        case_table([parse_vary("a.x=1"), parse_vary("a.x=2")], "grid", None, 0)
