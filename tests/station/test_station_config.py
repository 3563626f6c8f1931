"""Station files: every problem names the file, the line and the dotted key; --set overrides;
`vcontroller check station.toml` checks the station and every script it uses.

Expected line numbers are found in the text the test wrote (``line_of``), not taken from the
code under test.
"""

from __future__ import annotations

import re

import pytest
from station_helpers import (
    STATIONS,
    header,
    line_of,
    make_runtime,
    run_cli,
    valve_loop,
    write_station,
)

from vcontroller.station.build import StationBuildError, build_station
from vcontroller.station.config import StationConfigError, load_station


def problems_of(path, overrides=None) -> list[str]:
    """Every problem load_station + build_station report (the two stages of a station)."""
    try:
        cfg = load_station(path, overrides)
        build_station(cfg)
    except StationConfigError as exc:
        return exc.problems
    except StationBuildError as exc:
        return exc.problems
    raise AssertionError("the station was accepted")


def one(problems: list[str], *fragments: str) -> str:
    """The single problem containing every fragment."""
    hits = [p for p in problems if all(f in p for f in fragments)]
    assert len(hits) == 1, f"{fragments} in {problems}"
    return hits[0]


# ------------------------------------------------------------------ schema problems
def test_wrong_types_unknown_and_missing_keys_name_the_line_and_key(tmp_path, scripts):
    text = header() + valve_loop(scripts, P=1.0) + """
[[channels]]
  [[channels.modes]]
  name = "Force"
"""
    text = text.replace("system_rate = 1000", 'system_rate = "fast"')
    text = text.replace("seed = 0", "sed = 3")
    text = text.replace("P = 1.0", 'P = "high"')
    text = text.replace('balance = 0.0', 'balance = 0.0\nbalanse = 1.0')
    path = write_station(tmp_path, text)
    probs = problems_of(path)
    f = str(path)
    # wrong types
    rate = one(probs, "station.system_rate")
    assert rate.startswith(f"{f}:{line_of(text, 'system_rate')}: ")
    assert "integer" in rate and '"fast"' in rate
    p = one(probs, "channels[0].modes[0].P")
    assert p.startswith(f"{f}:{line_of(text, 'P = ')}: ") and '"high"' in p
    # unknown keys, with the closest known key suggested
    sed = one(probs, "station.sed")
    assert sed.startswith(f"{f}:{line_of(text, 'sed = 3')}: ")
    assert "unknown key 'sed'" in sed and "did you mean 'seed'" in sed
    bal = one(probs, "channels[0].balanse")
    assert bal.startswith(f"{f}:{line_of(text, 'balanse')}: ") and "'balance'" in bal
    # missing required keys: the table they are missing from, at its header line
    second = line_of(text, "[[channels]]", start=line_of(text, "[[calculated]]"))
    name = one(probs, "channels[1]", "missing required key 'name'")
    assert name.startswith(f"{f}:{second}: ")
    fb = one(probs, "channels[1].modes[0]", "missing required key 'feedback'")
    assert fb.startswith(f"{f}:{second + 1}: ")
    # all of them at once
    assert len(probs) == 6, probs


def test_missing_station_table_and_required_station_keys(tmp_path):
    path = write_station(tmp_path, '[station]\nname = "x"\n')
    assert any("station" in p and "missing required key 'system_rate'" in p
               for p in problems_of(path))
    path = write_station(tmp_path, "[hydraulics]\nstartup = 'off'\n", name="nostation.toml")
    assert any("missing required key 'station'" in p for p in problems_of(path))


def test_bad_values_name_line_and_key(tmp_path, scripts):
    text = header() + valve_loop(scripts, P=1.0) + """
[[limits]]
signal = "Pos"
upper = 1.0
lower = 2.0
upper_action = "explode"
"""
    text = text.replace('startup = "off"', 'startup = "medium"')
    path = write_station(tmp_path, text)
    probs = problems_of(path)
    f = str(path)
    act = one(probs, "limits[0].upper_action")
    assert act.startswith(f"{f}:{line_of(text, 'upper_action')}: ")
    assert '"explode"' in act and "interlock" in act  # lists the actions there are
    order = one(probs, "limits[0].upper:")
    assert order.startswith(f"{f}:{line_of(text, 'upper = 1.0')}: ")
    hsm = one(probs, "hydraulics.startup")
    assert hsm.startswith(f"{f}:{line_of(text, 'startup')}: ") and '"medium"' in hsm


def test_unknown_signals_suggest_the_closest(tmp_path, scripts):
    text = header() + valve_loop(scripts, P=1.0) + """
[[sensors]]
signal = "Measured"
input = "Ch Comand"

[[limits]]
signal = "Ch Eror"
upper = 1.0
"""
    text = text.replace('feedback = "Pos"', 'feedback = "Poss"')
    text = text.replace('"Valve" = "Ch Output"', '"Valve" = "Ch Outptu"')
    path = write_station(tmp_path, text)
    probs = problems_of(path)
    f = str(path)
    for key, fragment, wrong, right in (
        ("channels[0].modes[0].feedback", "feedback = ", "Poss", "Pos"),
        ("calculated[0].bind.Valve", "bind = ", "Ch Outptu", "Ch Output"),
        ("sensors[0].input", 'input = "Ch Comand"', "Ch Comand", "Ch Command"),
        ("limits[0].signal", 'signal = "Ch Eror"', "Ch Eror", "Ch Error"),
    ):
        p = one(probs, key)
        assert p.startswith(f"{f}:{line_of(text, fragment)}: "), p
        assert f'no signal "{wrong}"' in p and f'did you mean "{right}"' in p, p


def test_unknown_channels_and_bad_references(tmp_path, scripts):
    text = header() + valve_loop(scripts, P=1.0) + """
[specimen]
stiffness = [[1.0]]
channels = ["Chh"]

[[ports]]
protocol = "genericclient"
port = 8090
  [[ports.dofs]]
  channel = "CH 1"
  displacement = "Pos"
  force = "Pos"
"""
    text = text.replace("kv = 10.0", 'kv = "@specimen.stifness"')
    path = write_station(tmp_path, text)
    probs = problems_of(path)
    f = str(path)
    spec = one(probs, "specimen.channels[0]")
    assert spec.startswith(f"{f}:{line_of(text, 'Chh')}: ") and '"Chh"' in spec
    dof = one(probs, "ports[0].dofs[0].channel")
    assert dof.startswith(f"{f}:{line_of(text, 'CH 1')}: ") and '"CH 1"' in dof
    ref = one(probs, "calculated[0].params.kv")
    assert ref.startswith(f"{f}:{line_of(text, '@specimen.stifness')}: ")
    assert "specimen.stifness" in ref


def test_missing_script_names_key_and_line(tmp_path, scripts):
    text = header() + valve_loop(scripts, P=1.0)
    text = text.replace(str(scripts["valve"]), str(tmp_path / "nothere.calc"))
    path = write_station(tmp_path, text)
    p = one(problems_of(path), "calculated[0].script")
    assert p.startswith(f"{path}:{line_of(text, 'nothere.calc')}: ") and "nothere.calc" in p


def test_two_producers_of_one_signal_is_an_error(tmp_path, scripts):
    text = header() + valve_loop(scripts, P=1.0) + """
[[sensors]]
signal = "Pos"
input = "Ch Command"
"""
    path = write_station(tmp_path, text)
    p = one(problems_of(path), '"Pos"', "produced by both")
    assert "sensor" in p and '"Valve"' in p  # names both producers


def test_a_channel_signal_cannot_be_written_by_a_script(tmp_path, scripts):
    text = header() + valve_loop(scripts, P=1.0)
    text = text.replace('"Position" = "Pos"', '"Position" = "Ch Command"')
    path = write_station(tmp_path, text)
    probs = problems_of(path)
    assert any('"Ch Command"' in p for p in probs), probs


# ------------------------------------------------------------------ --set
def test_set_overrides_any_value_by_its_dotted_path(tmp_path, scripts):
    path = write_station(tmp_path, header() + valve_loop(scripts, P=1.0))
    cfg = load_station(path, [
        "channels[0].modes[0].P=2.5",
        "channels.0.modes.0.I=0.5",  # the dotted form of the index
        'channels[0].polarity="invert"',
        "station.system_rate=2048",
        "hydraulics.turn_on_time=0.25",
        'calculated[0].params.kv=3.0',
        'channels[0].command={type="cyclic", shape="square", amplitude=2.0, frequency=4.0}',
        'record.decimation=4',  # a table the file does not have
    ])
    m = cfg.channels[0].modes[0]
    assert (m.P, m.I) == (2.5, 0.5)
    assert cfg.channels[0].polarity == -1
    assert cfg.system_rate == 2048
    assert cfg.hydraulics.turn_on_time == 0.25
    assert cfg.calculated[0].params["kv"] == 3.0
    c = cfg.channels[0].command
    assert (c.type, c.shape, c.amplitude, c.frequency) == ("cyclic", "square", 2.0, 4.0)
    assert cfg.record.decimation == 4


def test_set_changes_what_the_station_does(tmp_path, scripts):
    """P from --set is the P the loop runs: first tick Output = P * setpoint."""
    path = write_station(tmp_path, header() + valve_loop(scripts, P=1.0))
    for p in (1.0, 3.0):
        rt = make_runtime(path, [f"channels[0].modes[0].P={p}", "channels[0].setpoint=0.5"])
        rt.run(1)
        assert rt.value("Ch Output") == p * 0.5


def test_set_gets_the_same_validation(tmp_path, scripts):
    path = write_station(tmp_path, header() + valve_loop(scripts, P=1.0))
    probs = problems_of(path, ['channels[0].modes[0].P="fast"'])
    p = one(probs, "channels[0].modes[0].P")
    assert p.startswith('--set channels[0].modes[0].P="fast"') and '"fast"' in p
    p = one(problems_of(path, ['hydraulics.startup="medium"']), "hydraulics.startup")
    assert '"medium"' in p and p.startswith("--set ")
    p = one(problems_of(path, ["signals[0].value=nan"]), "signals[0].value")
    assert "finite" in p
    # a value that makes a reference break is reported like one in the file
    p = one(problems_of(path, ['channels[0].modes[0].feedback="Poss"']), "feedback")
    assert 'no signal "Poss"' in p and 'did you mean "Pos"' in p


@pytest.mark.parametrize(("override", "unknown"), [
    ("channels[0].modes[0].Q=1", "'Q'"),
    ("channels[0].bogus.x=1", "'bogus'"),
    ("nosuchtable.x=1", "'nosuchtable'"),
    ("station.sed=3", "'sed'"),
])
def test_set_unknown_key_is_an_error_naming_it(tmp_path, scripts, override, unknown):
    path = write_station(tmp_path, header() + valve_loop(scripts, P=1.0))
    p = one(problems_of(path, [override]), unknown)
    assert p.startswith(f"--set {override}") and "unknown key" in p


def test_set_bad_index_and_bad_syntax(tmp_path, scripts):
    path = write_station(tmp_path, header() + valve_loop(scripts, P=1.0))
    p = one(problems_of(path, ["channels[3].P=1"]), "channels[3]")
    assert "there are 1" in p
    assert any("KEY=VALUE" in p for p in problems_of(path, ["station.name"]))


def test_run_reports_set_errors_and_exits_1(tmp_path, scripts):
    path = write_station(tmp_path, header() + valve_loop(scripts, P=1.0))
    proc = run_cli("run", path, "--clock", "fast", "--duration", "0.01", "--no-ports", "-q",
                   "--set", "channels[0].modes[0].Q=1")
    assert proc.returncode == 1
    assert "--set channels[0].modes[0].Q=1" in proc.stderr and "'Q'" in proc.stderr
    assert "Traceback" not in proc.stderr


# ------------------------------------------------------------------ vcontroller check
def test_check_good_stations_exit_0():
    files = sorted(STATIONS.glob("*.toml"))
    assert len(files) >= 3
    proc = run_cli("check", *files)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    for f in files:
        assert f"{f}: ok" in proc.stdout


def test_check_reports_station_problems_and_exits_1(tmp_path, scripts):
    text = header() + valve_loop(scripts, P=1.0)
    text = text.replace('feedback = "Pos"', 'feedback = "Poss"')
    path = write_station(tmp_path, text)
    proc = run_cli("check", path)
    assert proc.returncode == 1
    assert f"{path}:{line_of(text, 'feedback')}: channels[0].modes[0].feedback" in proc.stdout
    assert "Traceback" not in proc.stdout + proc.stderr


def test_check_shows_a_script_error_with_file_line_col_and_caret(tmp_path, scripts):
    bad = tmp_path / "broken.calc"
    bad.write_text('// a plant with a typo\nreal x;\nx = x + * 2.0;\n"Position" = x;\n')
    # the broken script is the second calculation: check must look at every script
    text = header() + valve_loop(scripts, P=1.0) + f"""
[[calculated]]
name = "Broken"
script = "{bad}"
bind = {{ "Position" = "Other" }}
"""
    path = write_station(tmp_path, text)
    proc = run_cli("check", path)
    assert proc.returncode == 1
    out = proc.stdout
    # the '*' on line 3 is at column 9
    assert f"{bad}:3:9: error:" in out, out
    lines = out.splitlines()
    i = next(i for i, line in enumerate(lines) if "x = x + * 2.0;" in line)
    src, caret = lines[i], lines[i + 1]
    assert caret.index("^") - src.index("x = x") == 8  # under column 9
    # a semantic error in a script: an unknown signal, shown the same way
    bad.write_text('real x;\nx = "Nope" + 1.0;\n"Position" = x;\n')
    proc = run_cli("check", path)
    assert proc.returncode == 1
    assert f"{bad}:2:5: error:" in proc.stdout and '"Nope"' in proc.stdout
    assert re.search(r"\n\s+\|\s+\^~+", proc.stdout)


def test_check_of_a_station_with_a_missing_script(tmp_path, scripts):
    text = header() + valve_loop(scripts, P=1.0)
    text = text.replace(str(scripts["valve"]), "gone.calc")
    path = write_station(tmp_path, text)
    proc = run_cli("check", path)
    assert proc.returncode == 1
    assert f"{path}:{line_of(text, 'gone.calc')}: calculated[0].script" in proc.stdout


# ------------------------------------------------------------------ hostile strings
HOSTILE = [
    ("station.name", 'name = "test station"', 'name = "test\\u0000station"', "NUL"),
    ("calculated[0].script", 'script = "{valve}"', 'script = "va\\u0000lve.calc"', "NUL"),
    ("calculated[0].script", 'script = "{valve}"', 'script = "{long}"', "5000 characters long"),
    ("calculated[0].script", 'script = "{valve}"', 'script = "{longpath}"', "characters long"),
    ("calculated[0].script", 'script = "{valve}"', 'script = "{part}.calc"', "path component"),
    ("signals[0].name", 'name = "Pos"', 'name = "Pos\\u0000"', "NUL"),
    ("signals[0].name", 'name = "Pos"', 'name = "{longname}"', "characters long"),
    ("station.description", "seed = 0", 'seed = 0\ndescription = "a\\u0000b"', "NUL"),
    ("calculated[0].bind.Valve", '"Valve" = "Ch Output"', '"Valve" = "Ch\\u001bOutput"',
     "U+001B"),
    ("record.signals[0]", "seed = 0", 'seed = 0\n[record]\nsignals = ["Pos\\u0000"]', "NUL"),
]


def _hostile_text(scripts, old: str, new: str) -> str:
    fill = {"valve": scripts["valve"], "long": "a" * 5000, "longpath": "a/" * 2500,
            "part": "a" * 300, "longname": "P" * 300}
    return (header() + valve_loop(scripts, P=1.0)).replace(old.format(**fill),
                                                           new.format(**fill), 1)


@pytest.mark.parametrize(("key", "old", "new", "why"), HOSTILE,
                         ids=[f"{h[0]}-{h[3]}" for h in HOSTILE])
def test_nul_control_characters_and_overlong_strings_are_refused_naming_the_key(
        tmp_path, scripts, key, old, new, why):
    text = _hostile_text(scripts, old, new)
    path = write_station(tmp_path, text)
    p = one(problems_of(path), f": {key}: ")
    assert why in p
    assert len(p) < 400  # the 5,000 characters are shortened in the message
    assert "\0" not in p and "\x1b" not in p


@pytest.mark.parametrize("which", [0, 2])  # a NUL in the name, a 5,000-character script path
def test_check_and_run_refuse_a_hostile_station_without_a_traceback(tmp_path, scripts, which):
    key, old, new, why = HOSTILE[which]
    path = write_station(tmp_path, _hostile_text(scripts, old, new))
    proc = run_cli("check", path)
    assert proc.returncode == 1 and f": {key}: " in proc.stdout and why in proc.stdout
    proc = run_cli("run", path, "--clock", "fast", "--duration", "0.01", "--no-ports", "-q")
    assert proc.returncode == 1 and f": {key}: " in proc.stderr
    assert "Traceback" not in proc.stderr


def test_a_set_value_with_a_nul_is_refused_like_one_in_the_file(tmp_path, scripts):
    path = write_station(tmp_path, header() + valve_loop(scripts, P=1.0))
    p = one(problems_of(path, ['station.name="a\\u0000b"']), "station.name")
    assert p.startswith("--set ") and "NUL" in p


def test_many_unknown_record_signals_are_reported_compactly(tmp_path):
    """100,000 unknown names: ten named (with suggestions), the rest counted."""
    names = [f"Ch 1 Forse {i}" for i in range(100_000)]
    path = STATIONS / "uniaxial.toml"
    probs = problems_of(path, ["record.signals=[" + ", ".join(f'"{n}"' for n in names) + "]"])
    assert len(probs) == 11, probs[:12]
    assert all('record.signals: no signal "Ch 1 Forse' in p for p in probs[:10])
    assert probs[10].endswith("record.signals: and 99990 more names that are not signals")


# ------------------------------------------------------------------ DOFs follow the specimen
@pytest.mark.parametrize("n", [1, 2, 6])
def test_the_ideal_station_has_as_many_channels_and_dofs_as_its_stiffness(n):
    K = [[float(10 * (i + 1) + (j + 1) if i == j else -(i + j + 1)) for j in range(n)]
         for i in range(n)]
    d = [0.5 * (i + 1) * (-1) ** i for i in range(n)]
    sets = [f"specimen.stiffness={K}"]
    sets += [f'channels["DOF {i + 1}"].setpoint={d[i]}' for i in range(n)]
    rt = make_runtime(STATIONS / "ideal.toml", sets)
    names = [f"DOF {i}" for i in range(1, n + 1)]
    assert [c.name for c in rt.program.cfg.channels] == names
    assert [dof.channel for dof in rt.program.cfg.ports[0].dofs] == names
    assert rt.program.cfg.specimen.channels == names
    recorded = rt.program.recorded
    assert f"DOF {n} Force" in recorded and f"DOF {n + 1} Force" not in recorded
    assert not any(s.startswith(f"DOF {n + 1}") for s in recorded)
    rt.run(2)
    line = rt.status_line()
    assert f"DOF {n}: " in line and f"DOF {n + 1}:" not in line
    force = [rt.value(f"DOF {i} Force") for i in range(1, n + 1)]
    expected = [sum(K[i][j] * d[j] for j in range(n)) for i in range(n)]
    assert force == pytest.approx(expected, rel=1e-12)
    # the signals say the units the DOF map declares the model to use
    sig = rt.program.signals
    assert (sig["DOF 1 Displacement"].unit, sig["DOF 1 Force"].unit) == ("mm", "kN")
    assert {(d.length_factor, d.force_factor) for d in rt.program.cfg.ports[0].dofs} == {(1.0, 1.0)}


def test_a_port_dof_declares_the_models_units(tmp_path):
    ideal = STATIONS / "ideal.toml"
    cfg = load_station(ideal, ['ports[0].dofs["DOF 1"].length_unit="m"',
                               'ports[0].dofs["DOF 1"].force_unit="N"'])
    assert (cfg.ports[0].dofs[0].length_factor, cfg.ports[0].dofs[0].force_factor) == (
        1000.0, 0.001)
    p = one(problems_of(ideal, ['ports[0].dofs["DOF 1"].length_unit="furlong"']),
            "length_unit")
    assert '"furlong" is not a unit of Length or Angle' in p and p.startswith("--set ")
    p = one(problems_of(ideal, ['ports[0].dofs["DOF 1"].length_factor=1000.0']), "length_unit")
    assert "give length_unit or length_factor, not both" in p


def test_a_dof_entry_needs_a_specimen_and_a_dof_number(tmp_path, scripts):
    text = header() + valve_loop(scripts, P=1.0).replace('name = "Ch"\n', 'name = "Ch"\ndof = 7\n')
    path = write_station(tmp_path, text)
    p = one(problems_of(path), "channels[0].dof")
    assert "a specimen DOF is 1 to 6, got 7" in p and p.startswith(f"{path}:")
    text = text.replace("dof = 7", "dof = 2")
    p = one(problems_of(write_station(tmp_path, text)), "channels[0].dof")
    assert "no [specimen]" in p


@pytest.mark.parametrize("name", ["a\0b.toml", "a" * 5000 + ".toml"])
def test_a_hostile_station_file_path_is_a_station_error(tmp_path, name):
    with pytest.raises(StationConfigError) as exc:
        load_station(tmp_path / name)
    (p,) = exc.value.problems
    assert "cannot read the station file" in p
