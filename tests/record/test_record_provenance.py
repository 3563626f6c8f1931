"""A recording's provenance: the effective station written as TOML reads back to the same
data (every station in stations/, after overrides, and awkward keys and values), and the
attributes come back as a Provenance from a real recording."""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

import pytest

from vcontroller.record import Provenance, read_provenance, read_recording
from vcontroller.record.provenance import to_toml
from vcontroller.record.recorder import Recorder
from vcontroller.station.config import load_station

ROOT = Path(__file__).resolve().parents[2]
STATIONS = sorted((ROOT / "stations").glob("*.toml"))


def test_the_stations_are_there():
    assert {p.name for p in STATIONS} >= {"uniaxial.toml", "ideal.toml"}


@pytest.mark.parametrize("path", STATIONS, ids=lambda p: p.name)
def test_every_station_reads_back_after_overrides(path: Path):
    cfg = load_station(path, ["station.seed=42", 'station.name="what if"'])
    text = to_toml(cfg.raw)
    assert tomllib.loads(text) == cfg.raw
    assert load_station(path).raw != cfg.raw  # the overrides are in it


def test_awkward_keys_and_values_read_back():
    data = {
        "station": {"name": 'quote " back \\ slash \n newline \x00 nul \x7f del é ü',
                    "seed": -3, "rate": 1.5e-300, "big": 1e308, "flag": False},
        "bind": {"Ch 1 Force": "x", "a.b": 1, "": 2},
        "limits": [{"signal": "Ch 1", "upper": math.inf, "lower": -math.inf}],
        "matrix": [[1.0, -2.5], [0.1, 3.0]],
        "mixed": [{"k": 1}, {"k": [1, 2]}],
        "empty": [],
        "nested": {"deeper": {"deepest": {"x": 1}}},
        "channels": [{"name": "a", "modes": [{"P": 1.0}, {"P": 2.0}],
                      "command": {"type": "cyclic"}}, {"name": "b"}],
    }
    back = tomllib.loads(to_toml(data))
    assert back == data
    nan = tomllib.loads(to_toml({"t": {"v": math.nan}}))["t"]["v"]
    assert math.isnan(nan)


def test_a_recording_gives_back_its_provenance(tmp_path: Path):
    attrs = {
        "station": "S",
        "station_path": "/x/s.toml",
        "station_file": "[station]\n",
        "station_effective": '[station]\nname = "S"\n',
        "overrides": json.dumps(["a.b=1", "station.seed=4"]),
        "seed": 4,
        "command_line": "vcontroller run s.toml --set a.b=1 --seed 4",
    }
    path = tmp_path / "p.h5"
    with Recorder(path, [("x", "mm", "Length")], 100, attrs=attrs) as rec:
        block = rec.new_block()
        block[:, 0] = range(rec.block_rows)
        assert rec.write(block)
    prov = read_provenance(path)
    assert prov == read_recording(path).provenance
    assert prov.overrides == ["a.b=1", "station.seed=4"] and prov.seed == 4
    assert prov.effective_station == '[station]\nname = "S"\n'
    assert prov.state == "closed" and prov.version and prov.started
    text = prov.describe()
    assert "overrides:     --set a.b=1 --set station.seed=4" in text
    assert text.endswith('[station]\nname = "S"\n')
    assert "[station]" not in prov.describe(with_station=False)
    # a file without these attributes: empty fields, no error
    assert Provenance.from_attrs({}) == Provenance()
