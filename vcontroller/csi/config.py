"""CSI configurations and the ``.mtscs`` file format.

A ``.mtscs`` file is the XML that MTS's CSI configuration tool writes and OpenFresco's
``expControl MTSCsi`` loads::

    <?xml version='1.0' encoding='utf-8' ?>
    <Configuration name='' version='1.0'>
      <ControlPointSet>
        <ControlPoint name='Control Point #1'>
          <DegreeOfFreedomSet>
            <DegreeOfFreedom name='DOF #1' mts793ControlChannel='Ch 1'
                             mts793ControlMode='Displacement' />
          </DegreeOfFreedomSet>
          <FeedbackSignalSet>
            <FeedbackSignal name='Ch 1 Force' mts793Signal='Ch 1 Force' />
          </FeedbackSignalSet>
        </ControlPoint>
      </ControlPointSet>
      <DimensionUnitSet>
        <DimensionUnit dimension='Length' unit='in' />
      </DimensionUnitSet>
    </Configuration>

Every attribute shown is required; a missing one, an unknown element or malformed XML raises
``CsiException`` naming the file, the line and the element, because a silently dropped DOF
would move the wrong actuator.  Unknown *attributes* are ignored so files from newer tools
still load.  Ramp targets and feedback are in the DimensionUnitSet's units.

The object model mirrors ``MtsCsi.h`` (camelCase getters and setters, ``count()/add()/erase()
/move()/clear()`` lists) so code ported from C++ reads the same.
"""

from __future__ import annotations

import os
import xml.parsers.expat
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Generic, TypeVar

from vcontroller import units
from vcontroller.csi.errors import CsiException, CsiIndexError

__all__ = [
    "Configuration",
    "ControlPoint",
    "ControlPointList",
    "CsiList",
    "DegreeOfFreedom",
    "DegreeOfFreedomList",
    "DimensionUnit",
    "DimensionUnitList",
    "FeedbackSignal",
    "FeedbackSignalList",
    "from_dict",
    "from_xml",
    "load",
    "save",
    "to_dict",
    "to_xml",
]

T = TypeVar("T")


def _need_str(value: object, what: str) -> str:
    if not isinstance(value, str):
        raise CsiException(f"{what} must be a string, not {type(value).__name__}")
    return value


class CsiList(Generic[T]):
    """An ordered list with the ICsi*List methods (count, add, erase, move, clear, [i]).

    Parameters
    ----------
    items : iterable
        The first items, each checked as by ``add``.
    """

    item_type: type = object

    def __init__(self, items: Iterable[T] = ()) -> None:
        self._items: list[T] = []
        for item in items:
            self.add(item)

    def count(self) -> int:
        """Number of items (C++ ``count()``)."""
        return len(self._items)

    def add(self, item: T) -> T:
        """Append ``item`` and return it.

        Parameters
        ----------
        item : object
            An instance of the list's item type (CsiException otherwise).

        Returns
        -------
        object
            ``item`` itself, so ``lst.add(DegreeOfFreedom()).setName(...)`` chains.
        """
        if not isinstance(item, self.item_type):
            raise CsiException(
                f"{type(self).__name__} holds {self.item_type.__name__}, not {type(item).__name__}"
            )
        self._items.append(item)
        return item

    def _index(self, i: int) -> int:
        if isinstance(i, bool) or not isinstance(i, int):
            raise CsiException(f"list index must be an int, not {type(i).__name__}")
        n = len(self._items)
        if not -n <= i < n:
            raise CsiIndexError(f"index {i} out of range for {type(self).__name__} of {n}")
        return i % n

    def erase(self, i: int) -> None:
        """Remove the item at index ``i``.

        Parameters
        ----------
        i : int
            Its index (negative counts from the end); CsiIndexError when out of range.
        """
        del self._items[self._index(i)]

    def move(self, from_index: int, to_index: int) -> None:
        """Move the item at ``from_index`` so that it ends up at ``to_index``.

        Parameters
        ----------
        from_index : int
            Where the item is now.
        to_index : int
            Where it is afterwards.
        """
        src = self._index(from_index)
        dst = self._index(to_index)
        self._items.insert(dst, self._items.pop(src))

    def clear(self) -> None:
        """Remove all items."""
        self._items.clear()

    def __getitem__(self, i: int) -> T:
        return self._items[self._index(i)]

    def __len__(self) -> int:
        return len(self._items)

    def __iter__(self) -> Iterator[T]:
        return iter(list(self._items))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, CsiList):
            return NotImplemented
        return self._items == other._items

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self._items!r})"


@dataclass
class DegreeOfFreedom:
    """One commanded DOF: a 793 control channel driven in one of its control modes.

    Parameters
    ----------
    name : str
        The DOF's label (free text).
    mts793ControlChannel : str
        The station's control channel, e.g. ``"Ch 1"``.
    mts793ControlMode : str
        One of that channel's control modes, e.g. ``"Displacement"``.
    """

    name: str = ""
    mts793ControlChannel: str = ""
    mts793ControlMode: str = ""

    def getName(self) -> str:
        """The name."""
        return self.name

    def setName(self, name: str) -> None:
        """Rename.

        Parameters
        ----------
        name : str
            The new name.
        """
        self.name = _need_str(name, "DegreeOfFreedom name")

    def getMts793ControlChannel(self) -> str:
        """The 793 control channel this DOF drives."""
        return self.mts793ControlChannel

    def setMts793ControlChannel(self, channel: str) -> None:
        """Drive another control channel.

        Parameters
        ----------
        channel : str
            The station's control channel name.
        """
        self.mts793ControlChannel = _need_str(channel, "mts793ControlChannel")

    def getMts793ControlMode(self) -> str:
        """The control mode the channel is driven in."""
        return self.mts793ControlMode

    def setMts793ControlMode(self, mode: str) -> None:
        """Drive the channel in another control mode.

        Parameters
        ----------
        mode : str
            One of the channel's control modes.
        """
        self.mts793ControlMode = _need_str(mode, "mts793ControlMode")


@dataclass
class FeedbackSignal:
    """One returned value: a 793 signal, reported in the configured units of its dimension.

    Parameters
    ----------
    name : str
        The feedback's label (free text).
    mts793Signal : str
        The station signal read, e.g. ``"Ch 1 Force"``.
    """

    name: str = ""
    mts793Signal: str = ""

    def getName(self) -> str:
        """The name."""
        return self.name

    def setName(self, name: str) -> None:
        """Rename.

        Parameters
        ----------
        name : str
            The new name.
        """
        self.name = _need_str(name, "FeedbackSignal name")

    def getMts793Signal(self) -> str:
        """The station signal this feedback reads."""
        return self.mts793Signal

    def setMts793Signal(self, signal: str) -> None:
        """Read another station signal.

        Parameters
        ----------
        signal : str
            The station signal's name.
        """
        self.mts793Signal = _need_str(signal, "mts793Signal")


@dataclass
class DimensionUnit:
    """The unit the client uses for one dimension (e.g. Length in 'in').

    Parameters
    ----------
    dimension : str
        A dimension name as MTS writes it (``"Length"``, ``"Force"``, ``"Volts"`` ...).
    unit : str
        A unit of that dimension (``"in"``, ``"kip"`` ...).
    """

    dimension: str = ""
    unit: str = ""

    def getDimension(self) -> str:
        """The dimension."""
        return self.dimension

    def setDimension(self, dimension: str) -> None:
        """Set the dimension.

        Parameters
        ----------
        dimension : str
            A dimension name.
        """
        self.dimension = _need_str(dimension, "DimensionUnit dimension")

    def getUnit(self) -> str:
        """The unit."""
        return self.unit

    def setUnit(self, unit: str) -> None:
        """Set the unit.

        Parameters
        ----------
        unit : str
            A unit of the dimension.
        """
        self.unit = _need_str(unit, "DimensionUnit unit")


class DegreeOfFreedomList(CsiList[DegreeOfFreedom]):
    """A control point's DOFs (``ICsiDegreeOfFreedomList``).

    Parameters
    ----------
    items : iterable of DegreeOfFreedom
        The first DOFs.
    """

    item_type = DegreeOfFreedom


class FeedbackSignalList(CsiList[FeedbackSignal]):
    """A control point's feedback signals (``ICsiFeedbackSignalList``).

    Parameters
    ----------
    items : iterable of FeedbackSignal
        The first feedback signals.
    """

    item_type = FeedbackSignal


def _dimension_key(dimension: str) -> str:
    """Match dimensions the way the station does ('Volts' is 'Voltage'), else by case."""
    try:
        return units.canonical_dimension(dimension)
    except units.UnitError:
        return dimension.strip().casefold()


class DimensionUnitList(CsiList[DimensionUnit]):
    """DimensionUnits, indexable by position or by dimension name (one entry per dimension).

    Parameters
    ----------
    items : iterable of DimensionUnit
        The first entries (a second entry for a dimension is a CsiException).
    """

    item_type = DimensionUnit

    def add(self, item: DimensionUnit) -> DimensionUnit:
        """Append ``item``; a dimension already in the set is a CsiException.

        Parameters
        ----------
        item : DimensionUnit
            The new entry.

        Returns
        -------
        DimensionUnit
            ``item`` itself.
        """
        if isinstance(item, DimensionUnit) and self.find(item.dimension) is not None:
            raise CsiException(f"DimensionUnitSet already has dimension {item.dimension!r}")
        return super().add(item)

    def find(self, dimension: str) -> DimensionUnit | None:
        """The entry for ``dimension`` ('Volts' also finds 'Voltage'), or None.

        Parameters
        ----------
        dimension : str
            A dimension name, matched as the station matches it.

        Returns
        -------
        DimensionUnit or None
            The entry, or None when the set has none for it.
        """
        key = _dimension_key(dimension)
        for du in self._items:
            if _dimension_key(du.dimension) == key:
                return du
        return None

    def unitOf(self, dimension: str) -> str:
        """The configured unit of ``dimension``; CsiException when the set lacks it.

        Parameters
        ----------
        dimension : str
            A dimension name.

        Returns
        -------
        str
            Its unit.
        """
        du = self.find(dimension)
        if du is None:
            raise CsiException(f"DimensionUnitSet has no unit for dimension {dimension!r}")
        return du.unit

    def __getitem__(self, key: int | str) -> DimensionUnit:  # type: ignore[override]
        if isinstance(key, str):
            du = self.find(key)
            if du is None:
                raise CsiException(f"DimensionUnitSet has no dimension {key!r}")
            return du
        return super().__getitem__(key)


@dataclass
class ControlPoint:
    """A group of DOFs and the feedback signals read back for them.

    Parameters
    ----------
    name : str
        The control point's label.
    degreesOfFreedom : DegreeOfFreedomList
        Its DOFs, in ramp-channel order.
    feedbackSignals : FeedbackSignalList
        Its feedback signals, in acquireFeedback order.
    """

    name: str = ""
    degreesOfFreedom: DegreeOfFreedomList = field(default_factory=DegreeOfFreedomList)
    feedbackSignals: FeedbackSignalList = field(default_factory=FeedbackSignalList)

    def getName(self) -> str:
        """The name."""
        return self.name

    def setName(self, name: str) -> None:
        """Rename.

        Parameters
        ----------
        name : str
            The new name.
        """
        self.name = _need_str(name, "ControlPoint name")

    def getDegreesOfFreedom(self) -> DegreeOfFreedomList:
        """The DOFs (the list itself: adding to it changes the control point)."""
        return self.degreesOfFreedom

    def getFeedbackSignals(self) -> FeedbackSignalList:
        """The feedback signals (the list itself)."""
        return self.feedbackSignals


class ControlPointList(CsiList[ControlPoint]):
    """A configuration's control points (``ICsiControlPointList``).

    Parameters
    ----------
    items : iterable of ControlPoint
        The first control points.
    """

    item_type = ControlPoint


@dataclass
class Configuration:
    """A CSI configuration (``ICsiConfiguration``): control points plus units.

    Parameters
    ----------
    name : str
        The configuration's name.
    version : str
        Its format version (``"1.0"``).
    controlPoints : ControlPointList
        The control points, in ramp-channel order.
    dimensionUnits : DimensionUnitList
        The units of ramp targets and feedback, per dimension.
    fileName : str
        The ``.mtscs`` file it was loaded from or is saved to by default.
    """

    name: str = ""
    version: str = "1.0"
    controlPoints: ControlPointList = field(default_factory=ControlPointList)
    dimensionUnits: DimensionUnitList = field(default_factory=DimensionUnitList)
    fileName: str = field(default="", compare=False)

    # --- ICsiConfiguration
    def getName(self) -> str:
        """The name."""
        return self.name

    def setName(self, name: str) -> None:
        """Rename.

        Parameters
        ----------
        name : str
            The new name.
        """
        self.name = _need_str(name, "Configuration name")

    def getVersion(self) -> str:
        """The format version."""
        return self.version

    def setVersion(self, version: str) -> None:
        """Set the format version.

        Parameters
        ----------
        version : str
            The version text.
        """
        self.version = _need_str(version, "Configuration version")

    def getFileName(self) -> str:
        """The default file of ``load()`` and ``save()`` ("" when none)."""
        return self.fileName

    def setFileName(self, fileName: str | os.PathLike[str]) -> None:
        """Set the default file of ``load()`` and ``save()``.

        Parameters
        ----------
        fileName : str or os.PathLike
            The ``.mtscs`` path.
        """
        self.fileName = os.fspath(fileName)

    def getControlPoints(self) -> ControlPointList:
        """The control points (the list itself)."""
        return self.controlPoints

    def getDimensionUnits(self) -> DimensionUnitList:
        """The DimensionUnitSet (the list itself)."""
        return self.dimensionUnits

    def clear(self) -> None:
        """Forget everything but the file name."""
        self.name = ""
        self.version = "1.0"
        self.controlPoints.clear()
        self.dimensionUnits.clear()

    def load(self, fileName: str | os.PathLike[str] | None = None) -> None:
        """Replace this configuration with a ``.mtscs`` file's.

        Parameters
        ----------
        fileName : str or os.PathLike, optional
            The file; default ``getFileName()``.  It becomes the file name.
        """
        path = self._path(fileName, "load")
        loaded = load(path)
        self.name, self.version = loaded.name, loaded.version
        self.controlPoints, self.dimensionUnits = loaded.controlPoints, loaded.dimensionUnits
        self.fileName = os.fspath(path)

    def save(self, fileName: str | os.PathLike[str] | None = None) -> None:
        """Write this configuration as a ``.mtscs`` file.

        Parameters
        ----------
        fileName : str or os.PathLike, optional
            The file; default ``getFileName()``.  It becomes the file name.
        """
        path = self._path(fileName, "save")
        save(self, path)
        self.fileName = os.fspath(path)

    def _path(self, fileName: str | os.PathLike[str] | None, verb: str) -> Path:
        if fileName is None:
            if not self.fileName:
                raise CsiException(f"cannot {verb} configuration: no file name given")
            return Path(self.fileName)
        return Path(fileName)

    # --- extensions
    def degreesOfFreedom(self) -> list[DegreeOfFreedom]:
        """All DOFs in ramp-channel order (control points in order, then their DOFs)."""
        return [dof for cp in self.controlPoints for dof in cp.degreesOfFreedom]

    def feedbackSignals(self) -> list[FeedbackSignal]:
        """All feedback signals in acquireFeedback order."""
        return [fb for cp in self.controlPoints for fb in cp.feedbackSignals]

    def check(self) -> None:
        """OpenFresco's setSize checks: >=1 control point, each with >=1 DOF and feedback."""
        label = f"configuration {self.name!r}" if self.name else "configuration"
        if self.controlPoints.count() == 0:
            raise CsiException(f"{label} has no control points")
        for cp in self.controlPoints:
            if cp.degreesOfFreedom.count() == 0:
                raise CsiException(f"control point {cp.name!r} has no degrees of freedom")
            if cp.feedbackSignals.count() == 0:
                raise CsiException(f"control point {cp.name!r} has no feedback signals")
            for dof in cp.degreesOfFreedom:
                if not dof.mts793ControlChannel.strip():
                    raise CsiException(f"degree of freedom {dof.name!r} names no control channel")
                if not dof.mts793ControlMode.strip():
                    raise CsiException(f"degree of freedom {dof.name!r} names no control mode")
            for fb in cp.feedbackSignals:
                if not fb.mts793Signal.strip():
                    raise CsiException(f"feedback signal {fb.name!r} names no 793 signal")

    def toXml(self) -> str:
        """The ``.mtscs`` text of this configuration."""
        return to_xml(self)

    @classmethod
    def fromXml(cls, text: str | bytes, fileName: str = "") -> Configuration:
        """Parse ``.mtscs`` text.

        Parameters
        ----------
        text : str or bytes
            The XML.
        fileName : str
            Labels error messages only.

        Returns
        -------
        Configuration
            The parsed configuration.
        """
        return from_xml(text, fileName)

    def toDict(self) -> dict[str, Any]:
        """The JSON form used on the wire (see docs/csi-protocol.md)."""
        return to_dict(self)

    @classmethod
    def fromDict(cls, data: Mapping[str, Any]) -> Configuration:
        """Build from the wire's JSON form; CsiException naming the bad field.

        Parameters
        ----------
        data : mapping
            The form ``toDict()`` returns (docs/csi-protocol.md).

        Returns
        -------
        Configuration
            The configuration.
        """
        return from_dict(data)


# ------------------------------------------------------------------ XML reading


@dataclass
class _Node:
    tag: str
    attrs: dict[str, str]
    line: int
    children: list[_Node] = field(default_factory=list)


class _XmlError(Exception):
    def __init__(self, message: str, line: int | None) -> None:
        super().__init__(message)
        self.line = line


def _parse_xml(data: bytes | str) -> _Node:
    parser = xml.parsers.expat.ParserCreate()
    stack: list[_Node] = []
    root: list[_Node] = []

    def start(tag: str, attrs: dict[str, str]) -> None:
        node = _Node(tag, attrs, parser.CurrentLineNumber)
        if stack:
            stack[-1].children.append(node)
        else:
            root.append(node)
        stack.append(node)

    def end(tag: str) -> None:
        stack.pop()

    def doctype(*args: object) -> None:
        # no DTDs, hence no entity expansion tricks
        raise _XmlError("DOCTYPE declarations are not allowed", parser.CurrentLineNumber)

    parser.StartElementHandler = start
    parser.EndElementHandler = end
    parser.StartDoctypeDeclHandler = doctype
    parser.EntityDeclHandler = doctype
    try:
        parser.Parse(data, True)
    except xml.parsers.expat.ExpatError as exc:
        msg = xml.parsers.expat.ErrorString(exc.code)
        inside = f" inside <{stack[-1].tag}> of line {stack[-1].line}" if stack else ""
        raise _XmlError(
            f"malformed XML: {msg} (column {exc.offset + 1}){inside}", exc.lineno
        ) from None
    return root[0]


_REQUIRED = {
    "Configuration": ("name", "version"),
    "ControlPoint": ("name",),
    "DegreeOfFreedom": ("name", "mts793ControlChannel", "mts793ControlMode"),
    "FeedbackSignal": ("name", "mts793Signal"),
    "DimensionUnit": ("dimension", "unit"),
}
_CHILDREN = {
    "Configuration": ("ControlPointSet", "DimensionUnitSet"),
    "ControlPointSet": ("ControlPoint",),
    "ControlPoint": ("DegreeOfFreedomSet", "FeedbackSignalSet"),
    "DegreeOfFreedomSet": ("DegreeOfFreedom",),
    "FeedbackSignalSet": ("FeedbackSignal",),
    "DimensionUnitSet": ("DimensionUnit",),
    "DegreeOfFreedom": (),
    "FeedbackSignal": (),
    "DimensionUnit": (),
}
_SETS = ("ControlPointSet", "DimensionUnitSet", "DegreeOfFreedomSet", "FeedbackSignalSet")


def _check_node(node: _Node) -> dict[str, str]:
    for attr in _REQUIRED.get(node.tag, ()):
        if attr not in node.attrs:
            raise _XmlError(f"<{node.tag}> is missing attribute {attr!r}", node.line)
    allowed = _CHILDREN[node.tag]
    seen: set[str] = set()
    for child in node.children:
        if child.tag not in allowed:
            where = f"inside <{node.tag}>"
            expect = ", ".join(f"<{a}>" for a in allowed) or "nothing"
            raise _XmlError(
                f"unexpected element <{child.tag}> {where} (expected {expect})", child.line
            )
        if child.tag in _SETS:
            if child.tag in seen:
                raise _XmlError(f"<{node.tag}> has more than one <{child.tag}>", child.line)
            seen.add(child.tag)
    return node.attrs


def _kids(node: _Node, set_tag: str) -> list[_Node]:
    out: list[_Node] = []
    for child in node.children:
        if child.tag == set_tag:
            _check_node(child)
            out.extend(child.children)
    return out


def _build(root: _Node) -> Configuration:
    if root.tag != "Configuration":
        raise _XmlError(f"root element is <{root.tag}>, expected <Configuration>", root.line)
    attrs = _check_node(root)
    cfg = Configuration(name=attrs["name"], version=attrs["version"])
    for cp_node in _kids(root, "ControlPointSet"):
        cp_attrs = _check_node(cp_node)
        cp = cfg.controlPoints.add(ControlPoint(cp_attrs["name"]))
        for dof_node in _kids(cp_node, "DegreeOfFreedomSet"):
            a = _check_node(dof_node)
            cp.degreesOfFreedom.add(
                DegreeOfFreedom(a["name"], a["mts793ControlChannel"], a["mts793ControlMode"])
            )
        for fb_node in _kids(cp_node, "FeedbackSignalSet"):
            a = _check_node(fb_node)
            cp.feedbackSignals.add(FeedbackSignal(a["name"], a["mts793Signal"]))
    for du_node in _kids(root, "DimensionUnitSet"):
        a = _check_node(du_node)
        try:
            cfg.dimensionUnits.add(DimensionUnit(a["dimension"], a["unit"]))
        except CsiException as exc:
            raise _XmlError(f"<DimensionUnit>: {exc}", du_node.line) from None
    return cfg


def from_xml(text: str | bytes, fileName: str = "") -> Configuration:
    """Parse ``.mtscs`` text; CsiException "file:line: problem" on any error.

    Parameters
    ----------
    text : str or bytes
        The XML.
    fileName : str
        Labels error messages only.

    Returns
    -------
    Configuration
        The parsed configuration.
    """
    label = fileName or "<mtscs>"
    try:
        cfg = _build(_parse_xml(text))
    except _XmlError as exc:
        where = f"{label}:{exc.line}" if exc.line is not None else label
        raise CsiException(f"{where}: {exc}") from None
    cfg.fileName = fileName
    return cfg


def load(fileName: str | os.PathLike[str]) -> Configuration:
    """Read a ``.mtscs`` file.

    Parameters
    ----------
    fileName : str or os.PathLike
        The file.

    Returns
    -------
    Configuration
        Its configuration, with ``fileName`` set.
    """
    path = os.fspath(fileName)
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise CsiException(f"cannot read configuration file {path!r}: {exc.strerror}") from None
    return from_xml(data, path)


# ------------------------------------------------------------------ XML writing


def _xml_char_ok(ch: str) -> bool:
    c = ord(ch)
    return (
        c in (0x9, 0xA, 0xD)
        or 0x20 <= c <= 0xD7FF
        or 0xE000 <= c <= 0xFFFD
        or 0x10000 <= c <= 0x10FFFF
    )


_ESCAPES = {
    "&": "&amp;",
    "<": "&lt;",
    ">": "&gt;",
    "'": "&apos;",
    '"': "&quot;",
    "\t": "&#9;",
    "\n": "&#10;",
    "\r": "&#13;",
}


def _attr(value: str, what: str) -> str:
    _need_str(value, what)
    for ch in value:
        if not _xml_char_ok(ch):
            raise CsiException(f"{what} {value!r} contains {ch!r}, which XML cannot hold")
    return "".join(_ESCAPES.get(ch, ch) for ch in value)


def to_xml(cfg: Configuration) -> str:
    """Serialise in the layout MTS writes (single quotes, two-space indent).

    Parameters
    ----------
    cfg : Configuration
        The configuration.

    Returns
    -------
    str
        The ``.mtscs`` text.
    """
    out = ["<?xml version='1.0' encoding='utf-8' ?>"]
    out.append(
        f"<Configuration name='{_attr(cfg.name, 'Configuration name')}' "
        f"version='{_attr(cfg.version, 'Configuration version')}'>"
    )
    if cfg.controlPoints.count() == 0:
        out.append("  <ControlPointSet />")
    else:
        out.append("  <ControlPointSet>")
        for cp in cfg.controlPoints:
            out.append(f"    <ControlPoint name='{_attr(cp.name, 'ControlPoint name')}'>")
            if cp.degreesOfFreedom.count() == 0:
                out.append("      <DegreeOfFreedomSet />")
            else:
                out.append("      <DegreeOfFreedomSet>")
                for d in cp.degreesOfFreedom:
                    out.append(
                        f"        <DegreeOfFreedom name='{_attr(d.name, 'DOF name')}'"
                        f" mts793ControlChannel='{_attr(d.mts793ControlChannel, 'channel')}'"
                        f" mts793ControlMode='{_attr(d.mts793ControlMode, 'mode')}' />"
                    )
                out.append("      </DegreeOfFreedomSet>")
            if cp.feedbackSignals.count() == 0:
                out.append("      <FeedbackSignalSet />")
            else:
                out.append("      <FeedbackSignalSet>")
                for f in cp.feedbackSignals:
                    out.append(
                        f"        <FeedbackSignal name='{_attr(f.name, 'FeedbackSignal name')}'"
                        f" mts793Signal='{_attr(f.mts793Signal, 'mts793Signal')}' />"
                    )
                out.append("      </FeedbackSignalSet>")
            out.append("    </ControlPoint>")
        out.append("  </ControlPointSet>")
    if cfg.dimensionUnits.count() == 0:
        out.append("  <DimensionUnitSet />")
    else:
        out.append("  <DimensionUnitSet>")
        for du in cfg.dimensionUnits:
            out.append(
                f"    <DimensionUnit dimension='{_attr(du.dimension, 'dimension')}'"
                f" unit='{_attr(du.unit, 'unit')}' />"
            )
        out.append("  </DimensionUnitSet>")
    out.append("</Configuration>")
    return "\n".join(out) + "\n"


def save(cfg: Configuration, fileName: str | os.PathLike[str]) -> None:
    """Write ``cfg`` to ``fileName`` atomically (a crash never leaves half a file).

    Parameters
    ----------
    cfg : Configuration
        The configuration.
    fileName : str or os.PathLike
        The ``.mtscs`` file.
    """
    path = Path(fileName)
    text = to_xml(cfg)
    tmp = path.with_name(path.name + ".tmp")
    try:
        tmp.write_text(text, encoding="utf-8", newline="\n")
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise CsiException(
            f"cannot write configuration file {str(path)!r}: {exc.strerror}"
        ) from None


# ------------------------------------------------------------------ JSON form (the wire)


def to_dict(cfg: Configuration) -> dict[str, Any]:
    """JSON-ready form; keys follow the XML attribute names.

    Parameters
    ----------
    cfg : Configuration
        The configuration.

    Returns
    -------
    dict
        The wire form (docs/csi-protocol.md).
    """
    return {
        "name": cfg.name,
        "version": cfg.version,
        "controlPoints": [
            {
                "name": cp.name,
                "degreesOfFreedom": [
                    {
                        "name": d.name,
                        "mts793ControlChannel": d.mts793ControlChannel,
                        "mts793ControlMode": d.mts793ControlMode,
                    }
                    for d in cp.degreesOfFreedom
                ],
                "feedbackSignals": [
                    {"name": f.name, "mts793Signal": f.mts793Signal} for f in cp.feedbackSignals
                ],
            }
            for cp in cfg.controlPoints
        ],
        "dimensionUnits": [{"dimension": u.dimension, "unit": u.unit} for u in cfg.dimensionUnits],
    }


def _obj(data: object, where: str) -> Mapping[str, Any]:
    if not isinstance(data, Mapping):
        raise CsiException(f"{where} must be an object")
    return data


def _list(data: Mapping[str, Any], key: str, where: str) -> list[Any]:
    if key not in data:
        raise CsiException(f"{where} is missing {key!r}")
    value = data[key]
    if not isinstance(value, list):
        raise CsiException(f"{where}.{key} must be a list")
    return value


def _str(data: Mapping[str, Any], key: str, where: str) -> str:
    if key not in data:
        raise CsiException(f"{where} is missing {key!r}")
    value = data[key]
    if not isinstance(value, str):
        raise CsiException(f"{where}.{key} must be a string")
    return value


def from_dict(data: Mapping[str, Any], where: str = "configuration") -> Configuration:
    """Inverse of to_dict; CsiException naming the path of the first bad field.

    Parameters
    ----------
    data : mapping
        The wire form.
    where : str
        How error messages name the root (``"configuration"``).

    Returns
    -------
    Configuration
        The configuration.
    """
    d = _obj(data, where)
    cfg = Configuration(name=_str(d, "name", where), version=_str(d, "version", where))
    for i, cp_data in enumerate(_list(d, "controlPoints", where)):
        w = f"{where}.controlPoints[{i}]"
        cpd = _obj(cp_data, w)
        cp = cfg.controlPoints.add(ControlPoint(_str(cpd, "name", w)))
        for j, dof_data in enumerate(_list(cpd, "degreesOfFreedom", w)):
            wd = f"{w}.degreesOfFreedom[{j}]"
            dd = _obj(dof_data, wd)
            cp.degreesOfFreedom.add(
                DegreeOfFreedom(
                    _str(dd, "name", wd),
                    _str(dd, "mts793ControlChannel", wd),
                    _str(dd, "mts793ControlMode", wd),
                )
            )
        for j, fb_data in enumerate(_list(cpd, "feedbackSignals", w)):
            wf = f"{w}.feedbackSignals[{j}]"
            fd = _obj(fb_data, wf)
            cp.feedbackSignals.add(
                FeedbackSignal(_str(fd, "name", wf), _str(fd, "mts793Signal", wf))
            )
    for i, du_data in enumerate(_list(d, "dimensionUnits", where)):
        wu = f"{where}.dimensionUnits[{i}]"
        ud = _obj(du_data, wu)
        try:
            cfg.dimensionUnits.add(DimensionUnit(_str(ud, "dimension", wu), _str(ud, "unit", wu)))
        except CsiException as exc:
            raise CsiException(f"{wu}: {exc}") from None
    return cfg
