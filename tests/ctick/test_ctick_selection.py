"""Which tick a runtime runs: the [station] tick key, VCONTROLLER_TICK, the fallbacks.

"auto" compiles when a C compiler is there and the translation succeeds, else runs the Python
tick with one log line saying why; "compiled" refuses to build without it; "python" never
compiles.  The build cache is keyed by the C text, compiler and flags and reused.
"""

from __future__ import annotations

import dataclasses
import os

import pytest
from ctick_helpers import STATIONS, make, tick_env

from vcontroller.station.build import build_station
from vcontroller.station.config import StationConfigError, load_station
from vcontroller.station.ctick import DEFAULT_TICK, CompiledTick, select_tick, translate
from vcontroller.station.runtime import StationRuntime
from vcontroller.station.signals import StationBuildError

IDEAL = STATIONS / "ideal.toml"


def compiled(rt: StationRuntime) -> bool:
    return isinstance(rt.fn, CompiledTick)


def test_the_default_is_python_and_auto_compiles():
    assert DEFAULT_TICK == "python"
    rt = make(IDEAL, None)  # VCONTROLLER_TICK unset
    assert rt.cfg.tick == "python"
    assert not compiled(rt)
    rt = make(IDEAL, "auto")
    assert compiled(rt)
    assert rt.log_lines == []


@pytest.mark.parametrize(("value", "is_compiled"), [("python", False), ("compiled", True),
                                                    ("auto", True)])
def test_the_station_key_selects_the_engine(value, is_compiled):
    rt = make(IDEAL, None, [f"station.tick={value}"])
    assert rt.cfg.tick == value
    assert compiled(rt) is is_compiled
    rt.run(100)
    assert rt.tick == 100


def test_a_bad_key_value_is_refused():
    with pytest.raises(StationConfigError) as err:
        load_station(IDEAL, ["station.tick=fast"])
    assert 'station.tick: expected one of "auto", "compiled", "python", got "fast"' \
        in str(err.value)


def test_the_environment_overrides_the_key():
    assert compiled(make(IDEAL, "compiled", ["station.tick=python"]))
    assert not compiled(make(IDEAL, "python", ["station.tick=compiled"]))


def test_a_bad_environment_value_is_a_build_error():
    with pytest.raises(StationBuildError, match="VCONTROLLER_TICK='fast'"):
        make(IDEAL, "fast")


@pytest.mark.parametrize("how", ["path", "cc"])
def test_without_a_compiler_auto_runs_python_and_says_why_once(how, tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    if how == "path":
        (tmp_path / "bin").mkdir()
        monkeypatch.setenv("PATH", str(tmp_path / "bin"))
        monkeypatch.delenv("CC", raising=False)
    else:
        monkeypatch.setenv("CC", str(tmp_path / "nowhere" / "cc"))
    rt = make(IDEAL, "auto")
    assert not compiled(rt)
    assert len(rt.log_lines) == 1
    assert "running the Python tick (no C compiler" in rt.log_lines[0]
    rt.run(50)
    assert rt.tick == 50
    with pytest.raises(StationBuildError, match="the tick cannot be compiled: no C compiler"):
        make(IDEAL, "compiled")


def test_the_build_cache_is_reused(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    cache = tmp_path / "vcontroller" / "ticks"
    assert compiled(make(IDEAL, "compiled"))
    libs = sorted(cache.iterdir())
    assert len(libs) == 1 and libs[0].suffix == ".so"
    before = libs[0].stat()
    assert compiled(make(IDEAL, "compiled"))
    assert compiled(make(IDEAL, "compiled", ["station.tick=python"]))
    after = sorted(cache.iterdir())
    assert after == libs  # no second library, no temporary left behind
    assert (libs[0].stat().st_mtime_ns, libs[0].stat().st_ino) == (before.st_mtime_ns,
                                                                   before.st_ino)
    # another station (other C text) is another library
    assert compiled(make(STATIONS / "uniaxial.toml", "compiled"))
    assert len(list(cache.iterdir())) == 2


def refused_program():
    """The ideal station with a tick statement the translation does not cover (a power)."""
    program = build_station(load_station(IDEAL))
    loop = "    for _k in range(_k0, _k0 + _n):\n"
    assert loop in program.source
    source = program.source.replace(loop, loop + "        _pw = _k0 ** 2\n")
    return dataclasses.replace(program, source=source)


def test_a_tick_the_translation_refuses_runs_in_python_under_auto():
    program = refused_program()
    lines: list[str] = []
    with tick_env("auto"):
        fn = select_tick(program, program.make_function(), lines.append)
    assert not isinstance(fn, CompiledTick)
    assert len(lines) == 1
    assert "running the Python tick (operator Pow" in lines[0]
    with tick_env("auto"):
        rt = StationRuntime(program, log=lines.append)
    rt.run(20)
    assert rt.tick == 20


def test_a_tick_the_translation_refuses_is_an_error_when_compiled_is_asked():
    program = refused_program()
    with tick_env("compiled"), pytest.raises(StationBuildError, match="operator Pow"):
        StationRuntime(program, log=lambda _m: None)


def test_the_c_text_carries_no_comment_of_the_python_source():
    """Only validated identifiers and literal values reach C (the station's name and the
    signal names live in the Python source's comments)."""
    program = build_station(load_station(STATIONS / "uniaxial.toml"))
    c = translate(program.source, list(program.initial)).csource
    assert translate(program.source, list(program.initial)).csource == c  # deterministic
    assert program.cfg.name in program.source
    assert program.cfg.name not in c
    for sig in program.signals:
        assert f'"{sig}"' not in c
    assert "//" not in c.split("vc_tick(")[1]


def test_vcontroller_run_takes_the_key_on_the_command_line(tmp_path):
    """``vcontroller run ... --set station.tick=python`` is refused like any bad value."""
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", "vcontroller", "run", str(IDEAL), "--duration",
                        "0.05", "--set", "station.tick=slow"], capture_output=True, text=True,
                       timeout=120, env={**os.environ, "VCONTROLLER_TICK": ""})
    assert r.returncode == 1
    assert 'station.tick: expected one of "auto", "compiled", "python", got "slow"' in r.stderr


def test_an_unusable_cache_still_compiles_in_a_private_directory(tmp_path, monkeypatch):
    """A cache this user cannot use (here: XDG_CACHE_HOME is a file) costs the caching only."""
    blocker = tmp_path / "not-a-directory"
    blocker.write_text("")
    monkeypatch.setenv("XDG_CACHE_HOME", str(blocker))
    rt = make(IDEAL, "compiled")
    assert compiled(rt)
    rt.run(10)
    assert blocker.read_text() == ""
