"""The generated tick function a maintainer can read: --dump-source, linecache, the layout.

``vcontroller check --dump-source`` prints valid Python with each state slot and each line
that touches a signal commented with the signal's name; the source is in ``linecache`` under
``<station NAME>`` so a traceback through the tick shows its lines; station/layout.py names the
slots both the generator and the runtime use.
"""

from __future__ import annotations

import linecache
import re
import tomllib
import traceback

import pytest
from api_helpers import IDEAL, STATIONS, UNIAXIAL, vcontroller

from vcontroller import Station, StationConfigError
from vcontroller.station import layout as L
from vcontroller.station.build import build_station
from vcontroller.station.codegen import comment_text
from vcontroller.station.config import load_station


def test_dump_source_is_valid_python_naming_every_signal() -> None:
    out = vcontroller("check", "--dump-source", str(UNIAXIAL))
    assert out.returncode == 0, out.stderr
    source = out.stdout
    compile(source, "<dump>", "exec")  # valid Python
    assert "def _run(_S, _k0, _n, _REC, _roff, _every, _pack, _ev):" in source
    assert "uniaxial.toml: ok" in out.stderr  # the report goes to stderr
    program = build_station(load_station(UNIAXIAL))
    assert source == program.source
    for sig in program.signals.values():  # each signal's slot carries its name
        assert re.search(rf'^\s*{sig.ident},  # S\[\d+\] "{re.escape(sig.name)}"', source,
                         re.M), sig.name
    for i, ident in enumerate(program.layout):  # each slot's index is named once
        assert re.search(rf"^\s*{ident},  # S\[{i}\]", source, re.M), ident
    # a line that computes a signal names it
    force = program.signals["Specimen Force"].ident
    assert re.search(rf'^\s*{force} = .*# {force} "Specimen Force"', source, re.M)


def test_dump_source_of_a_broken_station_prints_only_the_report(tmp_path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[station]\nname = 3\n")
    out = vcontroller("check", "--dump-source", str(bad))
    assert out.returncode == 1
    assert out.stdout == ""
    assert "error" in out.stderr or "expected" in out.stderr


def test_a_traceback_through_the_tick_shows_its_source() -> None:
    program = build_station(load_station(UNIAXIAL))
    fn = program.make_function()
    filename = fn.__code__.co_filename
    assert filename == "<station Uniaxial actuator on a linear specimen>"
    lines = program.source.splitlines()
    for n in (1, len(lines) // 2, len(lines)):  # what pdb's `list` reads
        assert linecache.getline(filename, n) == lines[n - 1] + "\n"
    try:
        fn([], 0, 1, None, 0, 1, None, [])  # an empty state list: the unpacking fails
    except ValueError as exc:
        text = "".join(traceback.format_exception(exc))
    else:
        pytest.fail("the tick ran on an empty state list")
    assert f'File "{filename}", line' in text
    assert re.search(r"\(  # _S\[0:\d+\] unpacked into these locals", text)  # from linecache


def test_two_stations_of_one_name_keep_their_own_source() -> None:
    one = build_station(load_station(IDEAL, ["specimen.stiffness=[[100.0]]"]))
    two = build_station(load_station(IDEAL, ["specimen.stiffness=[[250.0]]"]))
    assert one.source != two.source
    f1, f2 = one.make_function(), two.make_function()
    name1, name2 = f1.__code__.co_filename, f2.__code__.co_filename
    assert name1 != name2
    assert "".join(linecache.getlines(name1)) == one.source
    assert "".join(linecache.getlines(name2)) == two.source


def test_names_in_comments_cannot_end_a_line() -> None:
    assert comment_text("a\nb\rc\u2028d") == "a\\nb\\rc\\u2028d"
    d = tomllib.loads(IDEAL.read_text())
    d["station"]["name"] = 'Evil\nraise SystemExit("injected")'
    # a station file refuses control characters in names before any code is generated; the
    # escaping above is the second line of defence, for names that reach a comment
    with pytest.raises(StationConfigError, match=r"station\.name"):
        Station.from_dict(d, base_dir=STATIONS, overrides=["specimen.stiffness=[[1.0]]"],
                          log=lambda _m: None)
    d["station"]["name"] = "Evil \\ \u2028 # name"
    st = Station.from_dict(d, base_dir=STATIONS, overrides=["specimen.stiffness=[[1.0]]"],
                           log=lambda _m: None)
    assert "\u2028" not in st.source
    st.run(ticks=3)  # the name stayed in its comment
    assert st.tick == 3


def test_generator_and_runtime_share_the_layout() -> None:
    program = build_station(load_station(UNIAXIAL))
    index = program.index()
    for slot in (*L.HSM_SLOTS, L.RECORDING):
        assert slot in index
    for ch in program.channels:
        assert ch.prefix == L.channel_prefix(ch.index)
        for field in L.CHANNEL_FIELDS:
            assert ch.prefix + field in index
    for i, _lim in enumerate(program.cfg.limits):
        for field in L.LIMIT_FIELDS:
            assert L.limit_prefix(i) + field in index
    for u in program.units:
        assert u.prefix + L.UNIT_ON in index
    assert [s.ident for s in program.state.slots] == program.layout
    with pytest.raises(AttributeError, match="no field 'nope'"):
        _ = L.Names("c0_", L.CHANNEL_FIELDS).nope
    assert f"{L.TWO_OVER_PI!r}" == "0.6366197723675814"


def test_a_tick_function_s_source_leaves_linecache_with_it() -> None:
    import gc

    program = build_station(load_station(IDEAL, ["specimen.stiffness=[[7.0]]"]))
    fn = program.make_function()
    filename = fn.__code__.co_filename
    assert linecache.getline(filename, 1)
    del fn
    gc.collect()
    assert filename not in linecache.cache


def test_the_default_operation_budget_is_named_once() -> None:
    from dataclasses import fields

    from vcontroller.calc.compiler import DEFAULT_BUDGET
    from vcontroller.station.config import StationConfig

    default = next(f.default for f in fields(StationConfig) if f.name == "calc_budget")
    assert L.DEFAULT_OPERATION_BUDGET == DEFAULT_BUDGET == default


def test_pdb_steps_through_the_tick_source() -> None:
    import subprocess

    from api_helpers import PY, REPO, SUBPROCESS_TIMEOUT, env

    script = (
        "import pdb\n"
        "from vcontroller import Station\n"
        "st = Station.from_file('stations/ideal.toml', log=lambda m: None)\n"
        "rt = st.runtime\n"
        "pdb.Pdb(nosigint=True).runcall(rt.fn, rt.S, 0, 1, None, 0, 1, None, [])\n"
        "print('tick done', rt.S[0] == 0.0)\n"
    )
    out = subprocess.run([PY, "-c", script], input="l\nc\n", cwd=REPO, env=env(),
                         capture_output=True, text=True, timeout=SUBPROCESS_TIMEOUT)
    assert out.returncode == 0, out.stderr
    assert "> <station Ideal virtual test system>(" in out.stdout
    assert "-> _sqrt = _H_sqrt" in out.stdout  # the current line, from linecache
    assert "def _run(_S, _k0, _n, _REC, _roff, _every, _pack, _ev):" in out.stdout  # `l`
    assert "tick done True" in out.stdout
