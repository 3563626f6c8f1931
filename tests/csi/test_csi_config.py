"""The .mtscs object model and file format: examples, round trips and error messages."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from vcontroller.csi import (
    Configuration,
    ControlPoint,
    CsiException,
    CsiFactory,
    CsiIndexError,
    DegreeOfFreedom,
    DimensionUnit,
    FeedbackSignal,
)
from vcontroller.csi.config import from_xml, load

EXAMPLES = Path(__file__).resolve().parents[2] / "examples" / "csi"
MNEES = EXAMPLES / "OpenFresco_mNEES.mtscs"
TWO_DOF = EXAMPLES / "TwoActuators_2DOF.mtscs"

MINIMAL = """<?xml version='1.0' encoding='utf-8' ?>
<Configuration name='x' version='1.0'>
  <ControlPointSet>
    <ControlPoint name='CP'>
      <DegreeOfFreedomSet>
        <DegreeOfFreedom name='D' mts793ControlChannel='Ch 1' mts793ControlMode='Displacement' />
      </DegreeOfFreedomSet>
      <FeedbackSignalSet>
        <FeedbackSignal name='F' mts793Signal='Ch 1 Force' />
      </FeedbackSignalSet>
    </ControlPoint>
  </ControlPointSet>
  <DimensionUnitSet>
    <DimensionUnit dimension='Length' unit='in' />
  </DimensionUnitSet>
</Configuration>
"""


def test_mnees_example() -> None:
    cfg = load(MNEES)
    assert cfg.getName() == ""
    assert cfg.getVersion() == "1.0"
    assert cfg.getFileName() == str(MNEES)
    cps = cfg.getControlPoints()
    assert cps.count() == 1
    dofs = cps[0].getDegreesOfFreedom()
    assert dofs.count() == 1
    assert dofs[0].getMts793ControlChannel() == "Ch 1"
    assert dofs[0].getMts793ControlMode() == "Displacement"
    signals = [f.getMts793Signal() for f in cps[0].getFeedbackSignals()]
    assert signals == ["Ch 1 Displacement", "Ch 1 Force"]
    du = cfg.getDimensionUnits()
    assert du["Length"].getUnit() == "in"
    assert du["Force"].getUnit() == "kip"
    assert du["Time"].getUnit() == "Sec"
    assert du.unitOf("Voltage") == "V"  # the file spells it 'Volts'
    cfg.check()


def test_two_dof_example_orders_channels_and_feedback() -> None:
    cfg = load(TWO_DOF)
    assert cfg.getControlPoints().count() == 2
    assert [(d.mts793ControlChannel, d.mts793ControlMode) for d in cfg.degreesOfFreedom()] == [
        ("Ch 1", "Displacement"),
        ("Ch 2", "Force"),
    ]
    assert [f.mts793Signal for f in cfg.feedbackSignals()] == [
        "Ch 1 Displacement",
        "Ch 1 Force",
        "Ch 2 Displacement",
        "Ch 2 Force",
    ]
    cfg.check()


@pytest.mark.parametrize("path", [MNEES, TWO_DOF])
def test_save_load_round_trip(path: Path, tmp_path: Path) -> None:
    cfg = load(path)
    out = tmp_path / "copy.mtscs"
    cfg.save(out)
    again = load(out)
    assert again == cfg
    assert again.getFileName() == str(out)
    # writing is stable: the same configuration gives the same bytes
    out2 = tmp_path / "copy2.mtscs"
    again.save(out2)
    assert out.read_bytes() == out2.read_bytes()
    assert not list(tmp_path.glob("*.tmp"))


def test_configuration_load_save_methods(tmp_path: Path) -> None:
    cfg = CsiFactory.newConfiguration()
    with pytest.raises(CsiException, match="no file name"):
        cfg.save()
    cfg.load(MNEES)
    assert cfg.getControlPoints().count() == 1
    cfg.setFileName(tmp_path / "a.mtscs")
    cfg.setName("renamed")
    cfg.save()
    assert load(tmp_path / "a.mtscs").getName() == "renamed"
    cfg.clear()
    assert cfg.getControlPoints().count() == 0 and cfg.getDimensionUnits().count() == 0
    assert cfg.getFileName() == str(tmp_path / "a.mtscs")


def test_empty_configuration_round_trips() -> None:
    cfg = Configuration()
    text = cfg.toXml()
    assert "<ControlPointSet />" in text
    assert Configuration.fromXml(text) == cfg


def test_dict_round_trip() -> None:
    cfg = load(TWO_DOF)
    assert Configuration.fromDict(cfg.toDict()) == cfg


_xml_text = st.text(
    alphabet=st.characters(
        blacklist_categories=("Cs",),
        blacklist_characters=[chr(c) for c in range(0x20) if c not in (9, 10, 13)]
        + ["\ufffe", "\uffff"],
    ),
    max_size=20,
)


@given(
    name=_xml_text,
    cps=st.lists(
        st.tuples(
            _xml_text,
            st.lists(st.tuples(_xml_text, _xml_text, _xml_text), max_size=3),
            st.lists(st.tuples(_xml_text, _xml_text), max_size=3),
        ),
        max_size=3,
    ),
    dims=st.dictionaries(st.sampled_from(["Length", "Force", "Time", "Foo", "Bar"]), _xml_text),
)
def test_any_names_round_trip(
    name: str,
    cps: list[tuple[str, list[tuple[str, str, str]], list[tuple[str, str]]]],
    dims: dict[str, str],
) -> None:
    cfg = Configuration(name=name)
    for cp_name, dofs, fbs in cps:
        cp = cfg.controlPoints.add(ControlPoint(cp_name))
        for d in dofs:
            cp.degreesOfFreedom.add(DegreeOfFreedom(*d))
        for f in fbs:
            cp.feedbackSignals.add(FeedbackSignal(*f))
    for dim, unit in dims.items():
        cfg.dimensionUnits.add(DimensionUnit(dim, unit))
    assert Configuration.fromXml(cfg.toXml()) == cfg
    assert Configuration.fromDict(cfg.toDict()) == cfg


def test_unwritable_character_is_refused() -> None:
    cfg = Configuration(name="bad\x01name")
    with pytest.raises(CsiException, match="XML cannot hold"):
        cfg.toXml()


def _error(text: str) -> str:
    with pytest.raises(CsiException) as info:
        from_xml(text, "setup.mtscs")
    return info.value.what()


def test_malformed_xml_names_file_and_line() -> None:
    broken = MINIMAL.replace("</FeedbackSignalSet>", "</FeedbackSignalSe>")
    msg = _error(broken)
    assert msg.startswith("setup.mtscs:10: malformed XML: mismatched tag")
    assert msg.endswith("inside <FeedbackSignalSet> of line 8")
    truncated = _error(MINIMAL[:200])
    assert "unclosed token" in truncated and "inside <DegreeOfFreedomSet>" in truncated
    assert "no element found" in _error("")


def test_missing_attribute_names_element_and_line() -> None:
    msg = _error(MINIMAL.replace(" mts793ControlMode='Displacement'", ""))
    assert msg == "setup.mtscs:6: <DegreeOfFreedom> is missing attribute 'mts793ControlMode'"
    msg = _error(MINIMAL.replace(" mts793Signal='Ch 1 Force'", ""))
    assert msg == "setup.mtscs:9: <FeedbackSignal> is missing attribute 'mts793Signal'"
    msg = _error(MINIMAL.replace(" unit='in'", ""))
    assert msg == "setup.mtscs:14: <DimensionUnit> is missing attribute 'unit'"
    msg = _error(MINIMAL.replace("<ControlPoint name='CP'>", "<ControlPoint>"))
    assert msg == "setup.mtscs:4: <ControlPoint> is missing attribute 'name'"
    msg = _error(MINIMAL.replace("name='x' version='1.0'", "name='x'"))
    assert msg == "setup.mtscs:2: <Configuration> is missing attribute 'version'"


def test_unknown_or_misplaced_elements_are_errors() -> None:
    msg = _error(MINIMAL.replace("<DegreeOfFreedom ", "<DegreeOfFreedon "))
    assert "setup.mtscs:6: unexpected element <DegreeOfFreedon> inside <DegreeOfFreedomSet>" in msg
    msg = _error(MINIMAL.replace("Configuration", "Konfiguration"))
    assert "root element is <Konfiguration>" in msg
    doubled = MINIMAL.replace("</DimensionUnitSet>", "</DimensionUnitSet><DimensionUnitSet/>")
    assert "more than one <DimensionUnitSet>" in _error(doubled)


def test_unknown_attributes_are_ignored() -> None:
    cfg = from_xml(MINIMAL.replace("<ControlPoint name='CP'>", "<ControlPoint name='CP' x='1'>"))
    assert cfg.controlPoints[0].name == "CP"


def test_duplicate_dimension_is_an_error() -> None:
    dup = MINIMAL.replace(
        "<DimensionUnit dimension='Length' unit='in' />",
        "<DimensionUnit dimension='Length' unit='in' />\n"
        "<DimensionUnit dimension='length' unit='mm' />",
    )
    msg = _error(dup)
    assert msg.startswith("setup.mtscs:15:") and "already has dimension 'length'" in msg


def test_doctype_is_refused() -> None:
    evil = MINIMAL.replace("<Configuration", "<!DOCTYPE c [<!ENTITY a 'aaaa'>]>\n<Configuration", 1)
    assert "DOCTYPE" in _error(evil)


def test_missing_file() -> None:
    with pytest.raises(CsiException, match=r"cannot read configuration file '/no/such\.mtscs'"):
        load("/no/such.mtscs")


def test_check_applies_openfresco_size_rules() -> None:
    cfg = Configuration(name="t")
    with pytest.raises(CsiException, match="configuration 't' has no control points"):
        cfg.check()
    cp = cfg.controlPoints.add(ControlPoint("CP 1"))
    with pytest.raises(CsiException, match="control point 'CP 1' has no degrees of freedom"):
        cfg.check()
    cp.degreesOfFreedom.add(DegreeOfFreedom("D", "Ch 1", "Displacement"))
    with pytest.raises(CsiException, match="control point 'CP 1' has no feedback signals"):
        cfg.check()
    cp.feedbackSignals.add(FeedbackSignal("F", ""))
    with pytest.raises(CsiException, match="names no 793 signal"):
        cfg.check()
    cp.feedbackSignals[0].setMts793Signal("Ch 1 Force")
    cfg.check()


def test_lists_behave_like_the_csi_lists() -> None:
    cp = CsiFactory.newControlPoint("CP")
    dofs = cp.getDegreesOfFreedom()
    for i in range(3):
        dofs.add(CsiFactory.newDegreeOfFreedom(f"D{i}", f"Ch {i}", "Displacement"))
    assert dofs.count() == 3 and len(dofs) == 3
    dofs.move(0, 2)
    assert [d.getName() for d in dofs] == ["D1", "D2", "D0"]
    dofs.erase(1)
    assert [d.getName() for d in dofs] == ["D1", "D0"]
    assert dofs[-1].getName() == "D0"
    with pytest.raises(CsiIndexError):
        dofs[5]
    with pytest.raises(IndexError):
        dofs.erase(2)
    with pytest.raises(CsiException, match="holds DegreeOfFreedom"):
        dofs.add(CsiFactory.newFeedbackSignal("x", "y"))  # type: ignore[arg-type]
    dofs.clear()
    assert dofs.count() == 0


def test_dimension_unit_list_by_name() -> None:
    cfg = Configuration()
    du = cfg.getDimensionUnits()
    du.add(CsiFactory.newDimensionUnit("Volts", "V"))
    du.add(DimensionUnit("Length", "in"))
    assert du["Voltage"].getUnit() == "V"
    assert du[1].getDimension() == "Length"
    with pytest.raises(CsiException, match="already has dimension 'Voltage'"):
        du.add(DimensionUnit("Voltage", "mV"))
    with pytest.raises(CsiException, match="no dimension 'Force'"):
        du["Force"]
    assert du.find("Force") is None


def test_setters_check_types() -> None:
    dof = DegreeOfFreedom()
    dof.setName("a")
    dof.setMts793ControlChannel("Ch 1")
    dof.setMts793ControlMode("Force")
    assert (dof.getName(), dof.getMts793ControlChannel(), dof.getMts793ControlMode()) == (
        "a",
        "Ch 1",
        "Force",
    )
    with pytest.raises(CsiException, match="must be a string"):
        dof.setMts793ControlChannel(1)  # type: ignore[arg-type]


def test_from_dict_names_the_bad_field() -> None:
    data = load(MNEES).toDict()
    del data["controlPoints"][0]["degreesOfFreedom"][0]["mts793ControlMode"]
    with pytest.raises(
        CsiException,
        match=r"configuration\.controlPoints\[0\]\.degreesOfFreedom\[0\] is missing "
        r"'mts793ControlMode'",
    ):
        Configuration.fromDict(data)
    with pytest.raises(CsiException, match="must be a list"):
        Configuration.fromDict({"name": "", "version": "1", "controlPoints": 3})
