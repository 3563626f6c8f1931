"""--set by name: array entries addressed by their name as well as their index
(docs/station-file.md, "Changing values"), on the shipped uniaxial station and small stations.
"""

from __future__ import annotations

import re
import shlex

import pytest
from station_helpers import (
    ROOT,
    STATIONS,
    header,
    make_runtime,
    run_cli,
    valve_loop,
    write_station,
)

from vcontroller.station.config import StationConfigError, load_station
from vcontroller.station.overrides import Name, format_key, get_value, parse_key

UNIAXIAL = STATIONS / "uniaxial.toml"


def problems(path, overrides) -> list[str]:
    with pytest.raises(StationConfigError) as exc:
        load_station(path, overrides)
    return exc.value.problems


def calc(cfg, name):
    return next(c for c in cfg.calculated if c.name == name)


def test_the_documented_by_name_keys_set_what_they_name():
    cfg = load_station(UNIAXIAL, [
        'calculated["Swivel friction"].params.fc=5.0',
        'channels["Ch 1"].modes["Displacement"].P=2.0',
        'channels["Ch 1"].modes["Force"].I=0.03',
        'sensors["Ch 1 Force"].noise=0.0',
        'limits["Ch 1 Error"].upper=7.5',
        'signals["Ch 1 Force"].max=600.0',
        'calculated["Servovalve"].bind."Load Pressure"=0.0',
        'ports[0].dofs["Ch 1"].force_factor=0.001',
    ])
    assert calc(cfg, "Swivel friction").params["fc"] == 5.0
    modes = {m.name: m for m in cfg.channels[0].modes}
    assert (modes["Displacement"].P, modes["Force"].I) == (2.0, 0.03)
    assert next(s for s in cfg.sensors if s.signal == "Ch 1 Force").noise == 0.0
    assert next(lim for lim in cfg.limits if lim.signal == "Ch 1 Error").upper == 7.5
    assert next(s for s in cfg.signals if s.name == "Ch 1 Force").max == 600.0
    assert calc(cfg, "Servovalve").bind["Load Pressure"] == 0.0
    assert cfg.ports[0].dofs[0].force_factor == 0.001
    # the index form sets the same values
    base = load_station(UNIAXIAL)
    i = next(i for i, c in enumerate(base.calculated) if c.name == "Swivel friction")
    by_index = load_station(UNIAXIAL, [f"calculated[{i}].params.fc=5.0"])
    assert calc(by_index, "Swivel friction").params == calc(cfg, "Swivel friction").params


def test_a_by_name_value_is_the_value_the_station_runs(tmp_path, scripts):
    path = write_station(tmp_path, header() + valve_loop(scripts, P=1.0))
    rt = make_runtime(path, ['channels["Ch"].modes["Displacement"].P=4.0',
                             'channels["Ch"].setpoint=0.25'])
    rt.run(1)
    assert rt.value("Ch Output") == 4.0 * 0.25


def test_an_unknown_name_names_the_key_and_suggests_the_closest():
    (p,) = problems(UNIAXIAL, ['calculated["Swivel fricton"].params.fc=5.0'])
    assert p.startswith('--set calculated["Swivel fricton"].params.fc=5.0: ')
    assert 'no calculated["Swivel fricton"]' in p
    assert 'did you mean "Swivel friction"' in p
    (p,) = problems(UNIAXIAL, ['channels["Ch 1"].modes["Displacment"].P=1'])
    assert 'no channels["Ch 1"].modes["Displacment"]' in p and '"Displacement"' in p
    (p,) = problems(UNIAXIAL, ['sensors["Ch 9 Force"].noise=0'])
    assert 'no sensors["Ch 9 Force"] (no entry with signal = "Ch 9 Force")' in p
    assert '"Ch 1 Force"' in p


def test_a_name_two_entries_share_asks_for_the_index(tmp_path, scripts):
    text = header() + valve_loop(scripts, P=1.0) + """
[[limits]]
signal = "Pos"
upper = 5.0

[[limits]]
signal = "Pos"
lower = -5.0
"""
    path = write_station(tmp_path, text)
    (p,) = problems(path, ['limits["Pos"].upper=6.0'])
    assert 'limits["Pos"] names 2 entries ([0], [1]); use the index' in p
    assert load_station(path, ["limits[1].lower=-6.0"]).limits[1].lower == -6.0


def test_a_calculated_signal_without_a_name_goes_by_its_script(tmp_path, scripts):
    text = header() + valve_loop(scripts, P=1.0).replace('name = "Valve"\n', "")
    path = write_station(tmp_path, text)
    cfg = load_station(path, ['calculated["valve"].params.kv=2.5'])
    assert cfg.calculated[0].name == "valve" and cfg.calculated[0].params["kv"] == 2.5


def test_params_and_bind_tables_the_file_leaves_out_are_made(tmp_path, scripts):
    text = header() + valve_loop(scripts, P=1.0).replace("params = { kv = 10.0, v0 = 0.0 }\n",
                                                         "")
    path = write_station(tmp_path, text)
    cfg = load_station(path, ['calculated["Valve"].params.v0=0.5'])
    assert cfg.calculated[0].params == {"v0": 0.5}


def test_names_with_quotes_dots_brackets_and_equals_signs(tmp_path, scripts):
    odd = 'Ch "A".b[1]=x'
    text = header() + valve_loop(scripts, P=1.0)
    text = text.replace('name = "Ch"', 'name = "Ch \\"A\\".b[1]=x"')
    text = text.replace('"Ch Output"', '"Ch \\"A\\".b[1]=x Output"')
    path = write_station(tmp_path, text)
    key = format_key(["channels", Name(odd), "modes", Name("Displacement"), "P"])
    assert key == 'channels["Ch \\"A\\".b[1]=x"].modes["Displacement"].P'
    assert parse_key(key) == ["channels", Name(odd), "modes", Name("Displacement"), "P"]
    cfg = load_station(path, [f"{key}=3.0"])
    assert cfg.channels[0].name == odd and cfg.channels[0].modes[0].P == 3.0
    assert get_value(cfg.raw, key) == 3.0


def test_single_quotes_and_spaces_inside_the_brackets():
    cfg = load_station(UNIAXIAL, ["channels[ 'Ch 1' ].modes['Force'].P=0.05"])
    assert {m.name: m.P for m in cfg.channels[0].modes}["Force"] == 0.05


def test_brackets_on_a_table_name_its_key_and_an_index_on_a_table_is_refused():
    assert load_station(UNIAXIAL, ['station["name"]="x"']).name == "x"
    (p,) = problems(UNIAXIAL, ["hydraulics[0].startup=off"])
    assert "hydraulics is a table, not an array" in p


def doc_commands() -> list[str]:
    """The commands in the ```sh blocks of docs/station-file.md."""
    text = (ROOT / "docs" / "station-file.md").read_text()
    blocks = re.findall(r"```sh\n(.*?)```", text, flags=re.S)
    return [line for b in blocks for line in b.splitlines() if line.startswith("vcontroller ")]


def test_the_docs_show_commands_and_each_ends_with_status_0():
    commands = doc_commands()
    assert len(commands) >= 3  # the what-if examples are there to be run
    assert any("--set 'calculated[\"Swivel friction\"].params.fc=5.0'" in c for c in commands)
    for command in commands:
        proc = run_cli(*shlex.split(command)[1:], timeout=300)
        assert proc.returncode == 0, (command, proc.stderr[-2000:])
        assert "Traceback" not in proc.stderr


@pytest.mark.parametrize("override", [
    "x" * 5000 + "=1",
    'channels["' + "c" * 5000 + '"].mode="M"',
    'channels["Ch\0 1"].mode="M"',  # a real NUL in the argument
])
def test_a_hostile_set_key_gets_a_short_clean_message(override):
    (p,) = problems(UNIAXIAL, [override])
    assert p.startswith("--set ") and len(p) < 700
    assert "\0" not in p
