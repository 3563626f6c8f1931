"""The C++ library reads and writes ``.mtscs`` files as vcontroller.csi does
(vcontroller/csi/config.py): every examples/csi file loads through ICsiConfiguration with
the same control points, DOFs, feedback signals and units as the Python reader finds, saves to
the same bytes, and the same broken files are refused with the same "file:line: problem"."""

from __future__ import annotations

from pathlib import Path

import pytest
from hybrid_helpers import REPO, UNIAXIAL, Station
from mtscsi_helpers import Build, parse_steps, run_driver

from vcontroller.csi import CsiException
from vcontroller.csi.config import load, to_xml

EXAMPLES = sorted((REPO / "examples" / "csi").glob("*.mtscs"))


def python_view(path: Path) -> list[str]:
    cfg = load(path)
    out = [f"configuration\t{cfg.name}\t{path}"]
    for cp in cfg.controlPoints:
        out.append(f"controlPoint\t{cp.name}")
        out += [f"dof\t{d.name}\t{d.mts793ControlChannel}\t{d.mts793ControlMode}"
                for d in cp.degreesOfFreedom]
        out += [f"feedback\t{f.name}\t{f.mts793Signal}" for f in cp.feedbackSignals]
    out += [f"unit\t{u.dimension}\t{u.unit}" for u in cfg.dimensionUnits]
    if cfg.dimensionUnits.count():
        out.append(f"lookup\t{cfg.dimensionUnits[0].unit}")
    return out


def test_there_are_examples() -> None:
    assert len(EXAMPLES) >= 2


@pytest.mark.parametrize("example", EXAMPLES, ids=lambda p: p.name)
def test_every_example_loads_and_saves_as_python_does(built: Build, example: Path,
                                                      tmp_path: Path) -> None:
    saved = tmp_path / "saved.mtscs"
    proc = run_driver(built, "dump", str(example), "--save", str(saved), port=None)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.splitlines() == python_view(example)
    assert saved.read_text(encoding="utf-8") == to_xml(load(example))
    assert python_view(saved)[1:] == python_view(example)[1:]  # and reads back the same


def test_the_mnees_example_runs_against_a_station_with_its_channel(built: Build) -> None:
    """OpenFresco's mNEES set-up ('Ch 1', inches and kips) on the uniaxial station."""
    example = REPO / "examples" / "csi" / "OpenFresco_mNEES.mtscs"
    with Station(UNIAXIAL, "--protocol", "csi") as st:
        proc = run_driver(built, "run", str(example), "--steps", "2", "--amplitude", "0.01",
                          "--ramp-time", "0.05", port=st.ports["csi"])
        assert proc.returncode == 0, proc.stderr
        assert proc.stdout.splitlines()[0] == f"config 1 2 {example}"
        assert len(parse_steps(proc.stdout)) == 2
        assert st.alive()


GOOD = (REPO / "tests" / "mtscsi" / "ideal_1dof.mtscs").read_text()
BROKEN = {
    "missing attribute": GOOD.replace(" mts793ControlMode='Displacement'", ""),
    "unknown element": GOOD.replace("<FeedbackSignalSet>", "<FeedbackSignalSet>\n<Bogus />"),
    "second set": GOOD.replace("</DimensionUnitSet>",
                               "</DimensionUnitSet>\n  <DimensionUnitSet />"),
    "doctype": GOOD.replace("<Configuration ", "<!DOCTYPE x>\n<Configuration ", 1),
    "wrong root": GOOD.replace("<Configuration ", "<Config ").replace(
        "</Configuration>", "</Config>"),
    "duplicate dimension": GOOD.replace("unit='kip' />", "unit='kip' />\n    "
                                        "<DimensionUnit dimension='length' unit='mm' />"),
    "volts twice": GOOD.replace("unit='kip' />", "unit='kip' />\n    <DimensionUnit "
                                "dimension='Volts' unit='V' />\n    <DimensionUnit "
                                "dimension='Voltage' unit='V' />"),
}


@pytest.mark.parametrize("case", sorted(BROKEN))
def test_broken_files_are_refused_with_pythons_message(built: Build, case: str,
                                                       tmp_path: Path) -> None:
    path = tmp_path / "broken.mtscs"
    path.write_text(BROKEN[case])
    with pytest.raises(CsiException) as exc:
        load(path)
    proc = run_driver(built, "dump", str(path), port=None)
    assert proc.returncode == 3
    assert proc.stderr.strip() == f"ICsiException: {exc.value}"


@pytest.mark.parametrize("text", [
    GOOD.replace("</DegreeOfFreedomSet>", ""),  # mismatched tag
    GOOD.replace("name='DOF #1'", "name='DOF #1"),  # unclosed quote
    GOOD.replace("name='DOF #1'", "name='&bogus;'"),  # undefined entity
    GOOD[: len(GOOD) // 2],  # truncated
])
def test_malformed_xml_names_the_file_and_line(built: Build, text: str, tmp_path: Path) -> None:
    path = tmp_path / "bad.mtscs"
    path.write_text(text)
    with pytest.raises(CsiException, match=r"malformed XML"):
        load(path)
    proc = run_driver(built, "dump", str(path), port=None)
    assert proc.returncode == 3
    assert proc.stderr.startswith(f"ICsiException: {path}:"), proc.stderr
    assert "malformed XML" in proc.stderr


def test_missing_file(built: Build, tmp_path: Path) -> None:
    path = tmp_path / "absent.mtscs"
    proc = run_driver(built, "run", str(path), port=None)
    assert proc.returncode == 3
    assert proc.stderr.strip() == (
        f"ICsiException: cannot read configuration file '{path}': No such file or directory")
