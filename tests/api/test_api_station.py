"""vcontroller.Station in process: constructors, ticks, signals, commands, control, recording.

The ideal station (stations/ideal.toml) reaches every command exactly at the end of its ramp
and measures force = K·d, so the values checked here are exact: the station computes both
sides itself (a ramp's end value is its target; 100 * 0.5 is 50.0 in binary floating point).
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest
from api_helpers import IDEAL, STATIONS, UNIAXIAL, twice_station, vcontroller

import vcontroller as vc
from vcontroller import Station, StationBuildError, StationConfigError, StationError

K1 = ["specimen.stiffness=[[100.0]]"]


def ideal(log: list[str] | None = None, **kw) -> Station:
    return Station.from_file(IDEAL, overrides=K1, log=(log.append if log is not None
                                                       else lambda _m: None), **kw)


def test_package_exports_the_facade() -> None:
    assert {"Station", "Server", "StationBuildError", "StationConfigError",
            "StationError"} <= set(vc.__all__)
    assert vc.Station is Station
    with pytest.raises(AttributeError):
        _ = vc.NoSuchThing  # type: ignore[attr-defined]


def test_from_file_applies_overrides_and_starts_at_tick_zero() -> None:
    st = ideal()
    assert st.name == "Ideal virtual test system"
    assert st.system_rate == 1024
    assert (st.tick, st.time) == (0, 0.0)
    assert "DOF 1 Force" in st.signals
    st.run(ticks=10)
    assert (st.tick, st.time) == (10, 10 / 1024)
    assert st.hsm_state == "high"  # hydraulics.startup = "high", turn-on time 0
    st.run(seconds=0.5)
    assert st.tick == 10 + 512


def test_run_needs_ticks_or_seconds() -> None:
    st = ideal()
    for kw in ({}, {"ticks": 1, "seconds": 1.0}, {"ticks": -1}):
        with pytest.raises(StationError):
            st.run(**kw)
    assert st.tick == 0


def test_ramp_reaches_its_target_and_force_is_k_times_d() -> None:
    st = ideal()
    rid = st.ramp({"DOF 1": 0.5}, 0.25)
    assert not st.ramp_done(rid)
    ran = st.settle()
    assert ran == 256  # 0.25 s at 1024 Hz
    assert st.ramp_done(rid)
    assert st.value("DOF 1 Displacement") == 0.5
    assert st.read(["DOF 1 Displacement", "DOF 1 Force"]) == [0.5, 50.0]
    assert st.signal_status("DOF 1 Force") == "ok"
    with pytest.raises(StationError, match='no signal "Nope"'):
        st.value("Nope")
    with pytest.raises(StationError, match="no control channel"):
        st.ramp({"Nope": 1.0}, 0.1)


def test_from_toml_and_from_dict_build_the_same_station_as_from_file() -> None:
    text = IDEAL.read_text()
    stations = [ideal(),
                Station.from_toml(text, base_dir=STATIONS, overrides=K1, log=lambda _m: None),
                Station.from_dict(tomllib.loads(text), base_dir=STATIONS, overrides=K1,
                                  log=lambda _m: None)]
    results = []
    for st in stations:
        st.ramp({"DOF 1": 0.75}, 0.1)
        st.run(seconds=0.2)
        results.append((st.tick, st.read(["DOF 1 Displacement", "DOF 1 Force"])))
    assert results[0] == results[1] == results[2] == (round(0.2 * 1024), [0.75, 75.0])
    # the dict's station file text parses back to the same dict
    d = tomllib.loads(text)
    assert tomllib.loads(stations[2].toml) == d


def test_from_dict_leaves_the_dict_alone() -> None:
    d = tomllib.loads(IDEAL.read_text())
    before = repr(d)
    Station.from_dict(d, base_dir=STATIONS, overrides=K1, log=lambda _m: None)
    assert repr(d) == before


def test_config_errors_carry_the_cli_message(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(IDEAL.read_text().replace("system_rate = 1024", "system_rate = -5"))
    with pytest.raises(StationConfigError) as info:
        Station.from_file(bad)
    cli = vcontroller("run", str(bad), "--clock", "fast", "--duration", "0", "-q")
    assert cli.returncode == 1
    assert str(info.value) + "\n" == cli.stderr
    assert "system_rate" in str(info.value)
    with pytest.raises(StationConfigError, match=r"<string>"):
        Station.from_toml(bad.read_text(), base_dir=STATIONS)
    with pytest.raises(StationConfigError, match="invalid TOML"):
        Station.from_toml("[station\n")


def test_build_errors_carry_the_cli_message(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    text = IDEAL.read_text().replace('feedback = "DOF 1 Displacement"',
                                     'feedback = "DOF 1 Displacment"')
    bad.write_text(text.replace("../calcs/", f"{STATIONS.parent}/calcs/"))
    with pytest.raises(StationBuildError) as info:
        Station.from_file(bad)
    cli = vcontroller("run", str(bad), "--clock", "fast", "--duration", "0", "-q")
    assert cli.returncode == 1
    assert str(info.value) + "\n" == cli.stderr
    assert 'did you mean "DOF 1 Displacement"' in str(info.value)


def test_hsm_interlock_and_reset() -> None:
    d = tomllib.loads(IDEAL.read_text())
    d["limits"] = [{"signal": "DOF 1 Displacement", "upper": 0.5, "upper_action": "interlock"}]
    log: list[str] = []
    st = Station.from_dict(d, base_dir=STATIONS, overrides=K1, log=log.append)
    st.run(ticks=1)
    assert st.hsm_state == "high" and st.interlocks == []
    assert [(lim.signal, lim.kind, lim.value, lim.action) for lim in st.limits()] == [
        ("DOF 1 Displacement", "upper", 0.5, "interlock")]
    st.ramp({"DOF 1": 1.0}, 0.1)
    st.run(seconds=0.2)
    assert st.hsm_state == "off" and st.program_state == "stop"
    assert len(st.interlocks) == 1 and "crossed its upper limit 0.5" in st.interlocks[0]
    with pytest.raises(StationError, match="interlocked"):
        st.hsm("high")
    assert st.reset()  # still beyond: stays latched
    assert st.interlocks
    program = st.value("DOF 1 Command")  # the ramp stopped where the interlock caught it
    assert 0.5 < program < 1.0
    st.set_setpoint("DOF 1", 0.25 - program)  # command = setpoint + program
    st.run(ticks=2)
    assert st.value("DOF 1 Displacement") == pytest.approx(0.25, abs=1e-15)
    assert st.reset() == []
    assert st.interlocks == []
    st.hsm("high")
    st.run(ticks=1)
    assert st.hsm_state == "high"
    st.set_program_state("hold")
    assert st.program_state == "hold"
    st.set_limit("DOF 1 Displacement", "upper", 2.0, enabled=False)
    assert [(lim.value, lim.enabled) for lim in st.limits()] == [(2.0, False)]


def test_control_mode_and_gains_as_the_console_has_them() -> None:
    st = Station.from_file(UNIAXIAL, log=lambda _m: None)
    assert [c.name for c in st.channels()] == ["Ch 1"]
    assert st.control_mode("Ch 1") == "Displacement"
    g = st.gains("Ch 1")
    assert set(g) == {"P", "I", "D", "F"} and g["P"] > 0
    st.set_gains("Ch 1", P=g["P"] * 2)
    assert st.gains("Ch 1")["P"] == g["P"] * 2
    with pytest.raises(StationError, match="unknown gain"):
        st.set_gains("Ch 1", Q=1.0)
    st.run(seconds=0.1)
    st.set_control_mode("Ch 1", "Force")
    assert st.control_mode("Ch 1") == "Force"
    assert st.gains("Ch 1") != g  # the Force mode's own gains
    with pytest.raises(StationError, match='no control mode "Pressure"'):
        st.set_control_mode("Ch 1", "Pressure")
    with pytest.raises(StationError, match="no control channel"):
        st.control_mode("Ch 9")
    assert "HSM" in st.status()


def test_faults_name_the_script_line_that_faulted(tmp_path: Path) -> None:
    """Two identical lines; only the second divides by zero: the position is line 9."""
    st = Station.from_file(twice_station(tmp_path), log=lambda _m: None)
    st.run(ticks=3)
    assert len(st.faults) == 1
    script = (tmp_path / "twice.calc").resolve()
    assert st.faults[0] == f"{script}:9:1: run-time fault: integer division by zero"
    assert math.isnan(st.value("Out"))


def test_record_writes_an_hdf5_file_read_back_by_the_reader(tmp_path: Path) -> None:
    from vcontroller.record import read_recording

    st = ideal()
    path = tmp_path / "run.h5"
    with st.record(path) as recorder:
        st.ramp({"DOF 1": 1.0}, 0.5)
        st.run(seconds=1.0)
        with pytest.raises(StationError, match="already recording"), st.record(tmp_path / "b"):
            pass
    assert recorder.rows_written == 1024 and recorder.dropped_rows == 0
    rec = read_recording(path)
    assert rec.station == st.name and rec.system_rate == 1024
    assert len(rec) == 1024
    assert np.array_equal(rec.time, np.arange(1024) / 1024.0)
    force = rec["DOF 1 Force"]
    assert force[-1] == st.value("DOF 1 Force") == 100.0
    assert force[256] == 100.0 * (257 / 512)  # tick k of the ramp: (k + 1) / 512 of the way
    assert force[511] == force[512] == 100.0
    # recording stopped: more ticks do not need a writer
    st.run(ticks=10)
    assert st.runtime.recording is None


def test_import_vcontroller_stays_cheap() -> None:
    """The CLI imports the package first; the facade (and the station build) load on use."""
    import subprocess

    from api_helpers import PY, REPO, SUBPROCESS_TIMEOUT, env

    code = ("import sys, vcontroller; print(sorted(m for m in sys.modules "
            "if m.startswith('vcontroller')))")
    out = subprocess.run([PY, "-c", code], cwd=REPO, env=env(), capture_output=True,
                         text=True, timeout=SUBPROCESS_TIMEOUT)
    assert out.stdout.strip() == "['vcontroller']", out.stderr


def test_bad_amounts_and_paths_raise_station_errors(tmp_path: Path) -> None:
    st = Station.from_file(IDEAL, overrides="specimen.stiffness=[[100.0]]",  # one string
                           log=lambda _m: None)
    for seconds in (math.nan, math.inf, -1.0):
        with pytest.raises(StationError, match="cannot run"):
            st.run(seconds=seconds)
    with pytest.raises(StationError, match="cannot record to"), st.record(tmp_path / "no" / "x"):
        pass
    st.run(ticks=5)  # the station stays up, not recording
    assert st.tick == 5 and st.runtime.recording is None


def test_toml_text_reads_back_to_the_dict() -> None:
    from vcontroller.station.loading import toml_text

    d = {
        "station": {"name": 'q"uote\\ new\nline \u00e9 \x7f', "system_rate": 1024},
        "a key": {"x.y": [1, 2.5, -0.0, math.inf, True], "nested": {"deep": [[1.0, 2.0]]}},
        "rows": [{"bind": {"In put": "Out", "k": 2.0}, "m": [{"i": 1}, 3]}, {"n": "x"}],
        "empty": [],
    }
    back = tomllib.loads(toml_text(d))
    assert back == d
    assert math.isnan(tomllib.loads(toml_text({"v": math.nan}))["v"])


def test_a_recording_through_the_facade_keeps_the_provenance_of_vcontroller_run(
        tmp_path: Path) -> None:
    """The same station, overrides and seed recorded by ``Station.record`` and by ``vcontroller
    run --record``: the same effective station, overrides, seed and version; only the command
    line says which made it."""
    from vcontroller.record import read_recording

    sets = [*K1, "station.name=\"Ideal, overridden\""]
    st = Station.from_file(IDEAL, overrides=sets, seed=7, log=lambda _m: None)
    with st.record(tmp_path / "api.h5"):
        st.run(ticks=8)
    args = [a for s in sets for a in ("--set", s)]
    out = vcontroller("run", str(IDEAL), *args, "--seed", "7", "--clock", "fast", "--no-ports",
                      "--duration", "0.01", "-q", "--record", str(tmp_path / "cli.h5"))
    assert out.returncode == 0, out.stderr
    api = read_recording(tmp_path / "api.h5").provenance
    cli = read_recording(tmp_path / "cli.h5").provenance
    assert api.overrides == [*sets, "station.seed=7"] == cli.overrides
    assert api.seed == 7 == cli.seed
    assert api.version == vc.__version__ == cli.version
    assert api.effective_station == cli.effective_station
    effective = tomllib.loads(api.effective_station)
    assert effective["station"]["name"] == "Ideal, overridden" == st.name
    assert effective["station"]["seed"] == 7
    assert (api.station_path, api.station_file) == (cli.station_path, cli.station_file)
    assert api.command_line.startswith("python API: ")
    assert cli.command_line.startswith("vcontroller run ")
    with st.record(tmp_path / "named.h5", command_line="sweep 3 of 12"):
        st.run(ticks=1)
    assert read_recording(tmp_path / "named.h5").provenance.command_line == "sweep 3 of 12"


def test_start_and_stop_recording_say_what_was_lost(tmp_path: Path) -> None:
    st = ideal()
    assert st.stop_recording() is None  # nothing recording: nothing lost
    recorder = st.start_recording(tmp_path / "run.h5", on_full="drop")
    st.run(ticks=64)
    assert st.stop_recording() is None
    assert recorder.rows_written == 64 and st.runtime.recording is None
    st.run(ticks=1)  # no writer needed any more
