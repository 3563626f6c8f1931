"""`vcontroller keys STATION.toml`: every key --set accepts, with its value, unit and meaning.

Each listed line is ``KEY=VALUE  UNIT  meaning``; the round trip sets every listed key to its
listed value on every shipped station and reads the same value back.
"""

from __future__ import annotations

import re
import tomllib

import pytest
from station_helpers import STATIONS, run_cli

from vcontroller.station.build import build_station
from vcontroller.station.config import load_station
from vcontroller.station.keys import settable_keys
from vcontroller.station.overrides import get_value

SHIPPED = sorted(STATIONS.glob("*.toml"))
assert len(SHIPPED) >= 3  # a glob that finds nothing must not pass as "every station"


def listed(station, *sets: str) -> list[tuple[str, str, str]]:
    """(KEY, VALUE literal, rest of the line) of each line `vcontroller keys` prints."""
    args = [a for s in sets for a in ("--set", s)]
    proc = run_cli("keys", station, *args)
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    out = []
    for line in proc.stdout.splitlines():
        if line.startswith("#"):
            continue
        # KEY=VALUE is everything up to the first run of two spaces outside quotes
        m = re.match(r'((?:[^"\s]|"(?:[^"\\]|\\.)*"|\s(?!\s))+)(.*)$', line)
        assert m, line
        key, _, value = _split(m.group(1))
        out.append((key, value, m.group(2).strip()))
    return out


def _split(pair: str) -> tuple[str, str, str]:
    """KEY=VALUE at the first = outside quotes."""
    quote = False
    i = 0
    while i < len(pair):
        ch = pair[i]
        if ch == "\\" and quote:
            i += 2
            continue
        if ch == '"':
            quote = not quote
        elif ch == "=" and not quote:
            return pair[:i], "=", pair[i + 1 :]
        i += 1
    raise AssertionError(pair)


@pytest.mark.parametrize("station", SHIPPED, ids=lambda p: p.name)
def test_every_listed_key_round_trips_through_set(station):
    lines = listed(station)
    assert len(lines) > 20
    keys = [k for k, _, _ in lines]
    assert len(keys) == len(set(keys)), "a key listed twice"
    base = load_station(station)
    for key, literal, rest in lines:
        value = tomllib.loads(f"v = {literal}")["v"]
        cfg = load_station(station, [f"{key}={literal}"])  # accepted, with every check
        assert get_value(cfg.raw, key) == value, key
        if rest.endswith("[default]"):  # a default the file leaves out
            with pytest.raises(KeyError):
                get_value(base.raw, key)
        else:  # unchanged: the file's own value
            assert get_value(base.raw, key) == value, key
    # all at once still builds the same station
    program = build_station(load_station(station, [f"{k}={v}" for k, v, _ in lines]))
    assert program.recorded == build_station(base).recorded


def test_keys_are_by_name_with_units_and_the_scripts_param_text():
    by_key = {k: (v, rest) for k, v, rest in listed(STATIONS / "uniaxial.toml")}
    value, rest = by_key['calculated["Swivel friction"].params.fc']
    assert value == "2.5"
    assert rest.split(None, 1) == ["kN", "Coulomb friction force"]  # its @param line
    value, rest = by_key['channels["Ch 1"].modes["Displacement"].P']
    mode = tomllib.loads((STATIONS / "uniaxial.toml").read_text())["channels"][0]["modes"][0]
    assert value == repr(mode["P"]) and rest.startswith("V/mm ")
    assert by_key['channels["Ch 1"].modes["Force"].P'][1].startswith("V/kN ")
    value, rest = by_key['sensors["Ch 1 Force"].noise']
    assert value == "0.05" and rest.startswith("kN ")
    assert by_key['limits["Ch 1 Displacement"].upper'][1].startswith("mm ")
    # a parameter the file leaves out: the script's default, marked
    value, rest = by_key['calculated["Swivel friction"].params.sigma0']
    assert value == "125.0" and rest.endswith("[default]")
    assert by_key['calculated["Servovalve"].bind."Valve Command"'][0] == '"Ch 1 Output"'
    assert not any(re.search(r"\w\[\d+\]", k) for k in by_key if not k.startswith("ports["))


def test_keys_with_set_lists_the_overridden_station():
    by_key = {k: v for k, v, _ in listed(STATIONS / "uniaxial.toml",
                                         'calculated["Swivel friction"].params.fc=5.0')}
    assert by_key['calculated["Swivel friction"].params.fc'] == "5.0"


def test_keys_reports_a_bad_set_and_exits_1():
    proc = run_cli("keys", STATIONS / "uniaxial.toml", "--set", 'channels["Ch 2"].mode=x')
    assert proc.returncode == 1
    assert 'no channels["Ch 2"]' in proc.stderr and '"Ch 1"' in proc.stderr
    assert "Traceback" not in proc.stderr


def test_settable_keys_of_the_ideal_station_follow_its_file():
    cfg = load_station(STATIONS / "ideal.toml")
    keys = {k.key: k for k in settable_keys(cfg)}
    assert keys['ports[0].dofs["DOF 1"].length_unit'].value == "mm"
    assert 'ports[0].dofs["DOF 1"].length_factor' not in keys  # one or the other, not both
    assert keys['channels["DOF 6"].dof'].value == 6


def test_keys_of_a_station_that_does_not_build_still_lists_them_and_exits_1():
    """The listing is how to fix it: the problem goes to stderr, the keys to stdout."""
    proc = run_cli("keys", STATIONS / "uniaxial.toml",
                   "--set", 'channels["Ch 1"].modes["Force"].feedback="Ch 1 Forse"')
    assert proc.returncode == 1
    assert 'no signal "Ch 1 Forse" (did you mean "Ch 1 Force"?)' in proc.stderr
    assert 'channels["Ch 1"].modes["Force"].feedback="Ch 1 Forse"' in proc.stdout
    assert "Traceback" not in proc.stderr
