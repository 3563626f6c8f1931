"""Model files (docs/model-file.md): loading, overrides, motions, and every key wrong in turn
naming its key and line; the shipped benchmark cases and the two-storey example."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from vcontroller.hybrid.integrators import make_integrator
from vcontroller.hybrid.model import ModelError, load_model, load_model_text
from vcontroller.station.config import load_station

REPO = Path(__file__).resolve().parents[2]

BASE = """\
[model]
mass = [[2.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
stiffness = [[300.0, -100.0, 0.0], [-100.0, 200.0, -100.0], [0.0, -100.0, 100.0]]
damping = { modal = [0.02, 0.02, 0.02] }

[integrator]
type = "central-difference"
dt = 0.01

[excitation]
motion = "quake.csv"
scale = 0.5
influence = [1.0, 1.0, 1.0]
initial_displacement = [0.0, 0.0, 0.0]
duration = 1.0

[[experimental]]
dof = 0
port_dof = 0

[[experimental]]
dof = 2
port_dof = 1
length_factor = 1000.0

[reference]
stiffness = [[50.0, 0.0], [0.0, 20.0]]
"""


def line_of(text: str, start: str, after: int = 0) -> int:
    """The 1-based line of the first line starting with ``start`` (after line ``after``)."""
    for i, line in enumerate(text.splitlines(), start=1):
        if i > after and line.startswith(start):
            return i
    raise AssertionError(start)


@pytest.fixture
def folder(tmp_path: Path) -> Path:
    # a ramp 0..2 m/s^2 sampled every 0.02 s over 1 s
    rows = "\n".join(f"{0.02 * i:.2f},{0.04 * i:.6f}" for i in range(51))
    (tmp_path / "quake.csv").write_text("time_s,accel\n" + rows + "\n")
    return tmp_path


def load(text: str, folder: Path, overrides: tuple[str, ...] = ()):
    return load_model_text(text, base_dir=folder, name="m.toml", overrides=overrides)


def test_the_base_file_loads(folder: Path) -> None:
    m = load(BASE, folder)
    assert m.n == 3 and m.nsteps == 100
    assert [(e.dof, e.port_dof, e.length_factor) for e in m.experimental] == [
        (0, 0, None), (2, 1, 1000.0)]
    # the ramp resampled at dt = 0.01 by linear interpolation, times the scale
    assert m.excitation.accel[:3] == pytest.approx([0.0, 0.5 * 0.02, 0.5 * 0.04], abs=1e-12)
    assert m.external_force(2) == pytest.approx(-m.mass @ np.ones(3) * 0.02, abs=1e-12)
    full = m.full_structure()
    assert full is not None
    assert full[2][0, 0] == 350.0 and full[2][2, 2] == 120.0 and full[2][1, 1] == 200.0


def test_modal_damping_gives_the_asked_ratios(folder: Path) -> None:
    m = load(BASE.replace("[0.02, 0.02, 0.02]", "[0.01, 0.02, 0.05]"), folder)
    w2, phi = np.linalg.eig(np.linalg.solve(m.mass, m.stiffness))
    order = np.argsort(w2)
    zetas = []
    for i in order:
        p = phi[:, i].real
        zetas.append((p @ m.damping @ p) / (2 * math.sqrt(w2[i].real) * (p @ m.mass @ p)))
    # both sides are this double-precision eigen-solution of a 3 x 3 problem
    assert zetas == pytest.approx([0.01, 0.02, 0.05], abs=1e-10)


def test_rayleigh_damping_by_modes_and_by_frequencies(folder: Path) -> None:
    m = load(BASE.replace("{ modal = [0.02, 0.02, 0.02] }",
                          "{ rayleigh = { zeta = 0.05, modes = [1, 3] } }"), folder)
    w = np.sqrt(np.sort(np.linalg.eigvals(np.linalg.solve(m.mass, m.stiffness)).real))
    # C = a0 M + a1 K with zeta_i = a0/(2 w_i) + a1 w_i/2 = 0.05 at modes 1 and 3
    a1 = 2 * 0.05 / (w[0] + w[2])
    a0 = a1 * w[0] * w[2]
    assert m.damping == pytest.approx(a0 * m.mass + a1 * m.stiffness, rel=1e-10)
    f = load(BASE.replace("{ modal = [0.02, 0.02, 0.02] }",
                          "{ rayleigh = { zeta = [0.02, 0.04], freqs = [1.0, 5.0] } }"), folder)
    w1, w2 = 2 * math.pi, 10 * math.pi
    ab = np.linalg.solve([[1 / (2 * w1), w1 / 2], [1 / (2 * w2), w2 / 2]], [0.02, 0.04])
    assert f.damping == pytest.approx(ab[0] * f.mass + ab[1] * f.stiffness, rel=1e-10)


def test_overrides_change_values_before_validation(folder: Path) -> None:
    m = load(BASE, folder, ("excitation.scale=0.2", 'integrator.type="newmark"',
                            "integrator.iterations=3", "experimental[1].port_dof=4"))
    assert m.excitation.scale == 0.2 and m.excitation.accel[1] == pytest.approx(0.2 * 0.02)
    assert m.integrator.type == "newmark" and m.integrator.iterations == 3
    assert m.experimental[1].port_dof == 4
    with pytest.raises(ModelError) as err:
        load(BASE, folder, ('integrator.type="newmrk"',))
    assert str(err.value).startswith("--set integrator.type=\"newmrk\": key 'integrator.type'")
    assert "did you mean 'newmark'?" in str(err.value)
    with pytest.raises(ModelError, match=r"--set integrator\.dtt=1: key 'integrator\.dtt': "
                                         r"unknown key in \[integrator\]; did you mean 'dt'"):
        load(BASE, folder, ("integrator.dtt=1",))
    with pytest.raises(ModelError, match=r"no experimental\[5\] \(there are 2\)"):
        load(BASE, folder, ("experimental[5].dof=1",))
    with pytest.raises(ModelError, match="expected KEY=VALUE"):
        load(BASE, folder, ("excitation.scale",))


# Each case: (what to replace, by what, the key named, the line's start to find it at).
BAD = [
    ("mass = [[2.0, 0.0, 0.0]", "mass = [[2.0, 0.5, 0.0]", "model.mass", "not symmetric",
     "mass ="),
    ("mass = [[2.0, 0.0, 0.0]", "mass = [[-2.0, 0.0, 0.0]", "model.mass",
     "not positive definite", "mass ="),
    ("[0.0, 0.0, 1.0]]\n", "[0.0, 1.0]]\n", "model.mass", "not square", "mass ="),
    ("mass = [[2.0, 0.0, 0.0]", "mass = [[2.0, true, 0.0]", "model.mass",
     "expected finite numbers (|x| <= 1e+100), got true", "mass ="),
    ("stiffness = [[300.0, -100.0, 0.0], [-100.0, 200.0, -100.0], [0.0, -100.0, 100.0]]",
     "stiffness = [[300.0, -100.0], [-100.0, 200.0]]", "model.stiffness", "expected 3 x 3",
     "stiffness ="),
    ("stiffness =", "stifness =", "model.stifness", "did you mean 'stiffness'?", "stifness ="),
    ("{ modal = [0.02, 0.02, 0.02] }", "{ modal = [0.02, 0.02] }", "model.damping.modal",
     "expected 3 values", "damping ="),
    ("{ modal = [0.02, 0.02, 0.02] }", "{ rayleig = { zeta = 0.05 } }",
     "model.damping.rayleig", "did you mean 'rayleigh'?", "damping ="),
    ("{ modal = [0.02, 0.02, 0.02] }", "{ rayleigh = { zeta = 0.05, modes = [1, 2], "
     "freqs = [1.0, 2.0] } }", "model.damping.rayleigh", "exactly one of", "damping ="),
    ("{ modal = [0.02, 0.02, 0.02] }", "{ rayleigh = { zeta = 0.05, modes = [1, 4] } }",
     "model.damping.rayleigh.modes", "mode 4 out of range 1..3", "damping ="),
    ("{ modal = [0.02, 0.02, 0.02] }", "[[1.0, 0.5, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]",
     "model.damping", "not symmetric", "damping ="),
    ('type = "central-difference"', 'type = "central-diference"', "integrator.type",
     "did you mean 'central-difference'?", "type ="),
    ('type = "central-difference"', "type = 3", "integrator.type", "unknown integrator 3",
     "type ="),
    ("dt = 0.01", "dt = 0.0", "integrator.dt", "must be > 0", "dt ="),
    ("dt = 0.01", "dt = -1", "integrator.dt", "must be > 0", "dt ="),
    ("dt = 0.01", 'dt = "fast"', "integrator.dt", "expected a finite number", "dt ="),
    ("dt = 0.01", "dt = 0.01\nalpha = 0.5", "integrator.alpha", "must be in [0.666667, 1]",
     "alpha ="),
    ("dt = 0.01", "dt = 0.01\nrho_inf = 1.5", "integrator.rho_inf", "must be in [0, 1]",
     "rho_inf ="),
    ("dt = 0.01", "dt = 0.01\niterations = 0", "integrator.iterations", "must be 1..100",
     "iterations ="),
    ("dt = 0.01", "dt = 0.01\ntime_scale = 0", "integrator.time_scale", "must be > 0",
     "time_scale ="),
    ('motion = "quake.csv"', 'motion = "missing.csv"', "excitation.motion", "cannot read",
     "motion ="),
    ("scale = 0.5", "scale = inf", "excitation.scale", "expected a finite number", "scale ="),
    ("influence = [1.0, 1.0, 1.0]", "influence = [1.0, 1.0]", "excitation.influence",
     "expected 3 values", "influence ="),
    ("initial_displacement = [0.0, 0.0, 0.0]", "initial_displacement = 0.1",
     "excitation.initial_displacement", "expected an array of 3 numbers",
     "initial_displacement ="),
    ("duration = 1.0", "duration = -2.0", "excitation.duration", "must be > 0", "duration ="),
    ("duration = 1.0", "duration = 0.001", "excitation.duration", "less than one step",
     "duration ="),
    ("duration = 1.0", "duraton = 1.0", "excitation.duraton", "did you mean 'duration'?",
     "duraton ="),
    ("dof = 2\n", "dof = 3\n", "experimental[1].dof", "out of range 0..2", "dof = 3"),
    ("dof = 2\n", "dof = 0\n", "experimental[1].dof", "already carried by experimental[0]",
     "dof = 0"),
    ("port_dof = 1\n", "port_dof = 0\n", "experimental[1].port_dof",
     "already used by experimental[0]", "port_dof = 0"),
    ("port_dof = 1\n", "port_dof = -1\n", "experimental[1].port_dof", "must be 0 or more",
     "port_dof = -1"),
    ("length_factor = 1000.0", "length_factor = 0.0", "experimental[1].length_factor",
     "must be > 0", "length_factor ="),
    ("length_factor = 1000.0", "lenght_factor = 1000.0", "experimental[1].lenght_factor",
     "did you mean 'length_factor'?", "lenght_factor ="),
    ("stiffness = [[50.0, 0.0], [0.0, 20.0]]", "stiffness = [[50.0]]", "reference.stiffness",
     "expected 2 x 2", "stiffness = [[50"),
    ("stiffness = [[50.0, 0.0], [0.0, 20.0]]", "stiffness = [[50.0, 1.0], [0.0, 20.0]]",
     "reference.stiffness", "not symmetric", "stiffness = [[50"),
    ("[reference]", "[referense]", "referense", "did you mean 'reference'?", "[referense]"),
]


@pytest.mark.parametrize(("old", "new", "key", "why", "where"), BAD,
                         ids=[f"{b[2]}:{b[3][:20]}" for b in BAD])
def test_each_key_wrong_names_its_key_and_line(folder: Path, old: str, new: str, key: str,
                                               why: str, where: str) -> None:
    assert old in BASE
    # experimental[1] sits after the first [[experimental]]: find lines after it
    after = line_of(BASE, "[[experimental]]") + 3 if key.startswith("experimental[1]") else 0
    if where.startswith("stiffness = [[50"):
        after = line_of(BASE, "[reference]")
    text = BASE.replace(old, new, 1) if not key.startswith("experimental[1]") else (
        BASE[: _offset(BASE, after)] + BASE[_offset(BASE, after):].replace(old, new, 1))
    line = line_of(text, where, after)
    with pytest.raises(ModelError) as err:
        load(text, folder)
    message = str(err.value)
    assert message.startswith(f"m.toml:{line}: key '{key}': "), message
    assert why in message, message


def _offset(text: str, line: int) -> int:
    """The character offset where 1-based line ``line + 1`` starts."""
    return sum(len(x) + 1 for x in text.splitlines()[:line])


def test_missing_tables_and_keys_are_named(folder: Path) -> None:
    no_integrator = BASE.replace('[integrator]\ntype = "central-difference"\ndt = 0.01\n', "")
    with pytest.raises(ModelError, match=r"^m\.toml: key 'integrator': required key missing"):
        load(no_integrator, folder)
    no_dt = BASE.replace("dt = 0.01\n", "")
    with pytest.raises(ModelError) as err:
        load(no_dt, folder)
    assert str(err.value).startswith(f"m.toml:{line_of(BASE, '[integrator]')}: key "
                                     "'integrator.dt': required key missing")
    free = BASE.replace('motion = "quake.csv"\n', "").replace("duration = 1.0\n", "")
    with pytest.raises(ModelError, match=r"key 'excitation\.duration': required without a "
                                         "motion"):
        load(free, folder)
    with pytest.raises(ModelError, match="invalid TOML"):
        load("[model\n", folder)
    with pytest.raises(ModelError, match="cannot read the model file"):
        load_model(folder / "nope.toml")


def test_bad_motion_files_name_the_motion_key(folder: Path) -> None:
    line = line_of(BASE, "motion =")
    (folder / "quake.csv").write_text("time,accel\n0.0,0.0\n0.02,x\n")
    with pytest.raises(ModelError, match=rf"m\.toml:{line}: key 'excitation\.motion': .*"
                                         r"line 3: not numbers"):
        load(BASE, folder)
    (folder / "quake.csv").write_text("0.0,0.0\n0.02,1.0\n0.02,2.0\n")
    with pytest.raises(ModelError, match="time does not increase at sample 2"):
        load(BASE, folder)


def test_a_peer_at2_record_is_read_in_g(folder: Path) -> None:
    (folder / "rec.AT2").write_text(
        "PEER NGA STRONG MOTION DATABASE RECORD\nTEST 1940, EL CENTRO, 180\n"
        "ACCELERATION TIME SERIES IN UNITS OF G\nNPTS=    5, DT=   .0100 SEC\n"
        "  .1000000E+00  .2000000E+00 -.1000000E+00\n  .0000000E+00  .5000000E-01\n")
    text = BASE.replace('motion = "quake.csv"', 'motion = "rec.AT2"').replace(
        "[model]\n", '[model]\nunits = { length = "mm" }\n')
    m = load(text, folder)
    # 0.1 g at t = 0 in mm/s^2, times the file's scale 0.5; after the record (0.04 s): zero
    assert m.excitation.accel[:5] == pytest.approx(
        0.5 * 9806.65 * np.array([0.1, 0.2, -0.1, 0.0, 0.05]), rel=1e-12)
    assert m.excitation.accel[-1] == 0.0


def test_the_el_centro_record_as_shipped(folder: Path) -> None:
    """examples/data/elcentro-1940-ns.csv: m/s^2, dt 0.02 s, 41.18 s, PGA 3.135 m/s^2
    (plant-models.md §1.3); resampled at 1/4096 s the peak is kept (it is a sample)."""
    m = load_model(REPO / "examples/rths-benchmark/case1.toml")
    assert m.excitation.duration == pytest.approx(41.18)
    assert m.nsteps == round(41.18 * 4096)
    assert float(np.max(np.abs(m.excitation.accel))) == pytest.approx(0.4 * 3.135, abs=5e-4)


STRUCTURES = json.loads((REPO / "examples/data/rths-benchmark-2020-structures.json")
                        .read_text())["cases"]
# plant-models.md §1.3, the cases' table (Hz, to its 3 decimals)
TABLE = {1: (3.612, 15.997, 38.086), 2: (3.444, 15.252, 36.314), 3: (3.168, 14.030, 33.404),
         4: (3.612, 15.997, 38.086)}


@pytest.mark.parametrize("case", [1, 2, 3, 4])
def test_benchmark_cases_partition_the_full_structure(case: int) -> None:
    m = load_model(REPO / f"examples/rths-benchmark/case{case}.toml")
    full = m.full_structure()
    assert full is not None
    mass, damping, stiffness = full
    freqs = np.sort(np.sqrt(np.linalg.eigvals(np.linalg.solve(mass, stiffness)).real)) / (
        2 * math.pi)
    assert [round(f, 3) for f in freqs] == list(TABLE[case])
    src = STRUCTURES[f"case{case}"]
    # numerical + reference = the JSON's full matrices (one addition, rounding 1e-16 rel)
    assert mass == pytest.approx(np.array(src["M_kg"]), rel=1e-12)
    assert stiffness == pytest.approx(np.array(src["K_N_per_m"]), rel=1e-12)
    assert damping == pytest.approx(np.array(src["C_Ns_per_m"]), rel=1e-12)
    assert m.reference is not None
    assert m.reference.mass[0, 0] == 29.13 and m.reference.stiffness[0, 0] == 1.19e6
    assert m.reference.damping[0, 0] == pytest.approx(2 * 0.0097 * math.sqrt(1.19e6 * 29.13))
    assert m.integrator.dt == 1 / 4096 and m.excitation.scale == 0.4
    # the full structure's ground inertia: M_N influence = M_full 1
    assert m.mass @ m.excitation.influence == pytest.approx(np.array(src["M_kg"]) @ np.ones(3))


def test_benchmark_cases_speak_the_benchmark_stations_units() -> None:
    """The model in m and N, the station's port DOF in mm and kN: the case files' factors are
    the port's own, and the reference stiffness is the station specimen's."""
    station = load_station(REPO / "stations/rths-benchmark-2020.toml")
    dof = station.ports[0].dofs[0]
    for case in range(1, 5):
        m = load_model(REPO / f"examples/rths-benchmark/case{case}.toml")
        (e,) = m.experimental
        assert (e.dof, e.port_dof) == (0, 0)
        assert (e.length_factor, e.force_factor) == (dof.length_factor, dof.force_factor)
        assert m.units == {"length": "m", "force": "N", "mass": "kg", "time": "s"}
        # kN/mm = (N / force_factor) / (m * length_factor)... 1.19 kN/mm = 1.19e6 N/m
        k_station = station.specimen.stiffness[0][0]
        assert m.reference.stiffness[0, 0] == pytest.approx(
            k_station * e.length_factor / e.force_factor, rel=1e-12)


def test_the_two_storey_example_against_the_ideal_station() -> None:
    m = load_model(REPO / "examples/models/two-storey.toml")
    station = load_station(REPO / "stations/ideal.toml")
    assert m.n == 2 and m.nsteps == 2000 and m.excitation.accel is None
    (e,) = m.experimental
    assert e.port_dof < len(station.ports[0].dofs)
    k_station = station.specimen.stiffness[0][0]  # kN/mm
    assert m.reference.stiffness[0, 0] == pytest.approx(
        k_station * e.length_factor / e.force_factor, rel=1e-12)
    assert m.excitation.initial_displacement.tolist() == [0.005, 0.010]


VALUES = ["0", "-1", "1e400", "nan", '"x"', "true", "[]", "[[]]", "[1.0]", "[[1.0, 2.0]]",
          "{}", "{ modal = 1 }", '{ rayleigh = { zeta = "a" } }', "[[1e308, 0], [0, 1e308]]",
          "[0.0, 0.0, 0.0]", "[[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]",
          '"../../../etc/passwd"', '"\\u0000"', "1.5", "3", "100000000000"]


def test_any_value_at_any_key_is_a_model_error_or_loads(folder: Path) -> None:
    """Every key of the base file set to each value of a hostile pool: a ModelError naming
    the key, or a model whose integrator builds (or a ValueError saying why) and steps;
    never another exception (bad input never crashes the caller)."""
    keys = [line.split("=")[0].strip() for line in BASE.splitlines()
            if "=" in line and not line.startswith("[")]
    lines = BASE.splitlines()
    for i, line in enumerate(lines):
        if "=" not in line or line.startswith("["):
            continue
        key = line.split("=")[0].strip()
        for value in VALUES:
            text = "\n".join([*lines[:i], f"{key} = {value}", *lines[i + 1:]]) + "\n"
            try:
                model = load(text, folder)
            except ModelError as exc:
                assert str(exc).startswith("m.toml"), exc
                continue
            try:  # what loads also builds, or says why not
                integ = make_integrator(model)
            except ValueError:
                continue
            integ.start(np.zeros_like)
            integ.step(np.zeros_like)
    assert len(keys) > 15
