"""The 793 station objects a CSI controller reports: stations, control channels and their
modes, signals, dimensions and units (``IMts793Station`` ... in ``MtsCsi.h``).

Immutable snapshots of what the station said when asked; ``getName()`` and friends are the
C++ accessors.
"""

from __future__ import annotations

from dataclasses import dataclass

from vcontroller.csi.config import CsiList

__all__ = [
    "ControlChannelList",
    "ControlModeList",
    "DimensionList",
    "Mts793ControlChannel",
    "Mts793ControlMode",
    "Mts793Dimension",
    "Mts793Signal",
    "Mts793Station",
    "Mts793Unit",
    "SignalList",
    "StationList",
    "UnitList",
]


@dataclass(frozen=True, slots=True)
class Mts793Station:
    """A station the CSI server runs (``IMts793Station``).

    Parameters
    ----------
    name : str
        The station's name.
    """

    name: str

    def getName(self) -> str:
        """The station's name."""
        return self.name


@dataclass(frozen=True, slots=True)
class Mts793ControlMode:
    """A control mode of a channel and the feedback signal it closes the loop on.

    Parameters
    ----------
    name : str
        The mode's name, e.g. ``"Displacement"``.
    feedbackSignal : str
        Its feedback signal, e.g. ``"Ch 1 Displacement"``.
    """

    name: str
    feedbackSignal: str

    def getName(self) -> str:
        """The mode's name."""
        return self.name

    def getFeedbackSignal(self) -> str:
        """The feedback signal of the mode (its dimension sets a ramp target's unit)."""
        return self.feedbackSignal


@dataclass(frozen=True, slots=True)
class Mts793ControlChannel:
    """A control channel of the station and its control modes.

    Parameters
    ----------
    name : str
        The channel's name, e.g. ``"Ch 1"``.
    modes : tuple of Mts793ControlMode
        Its control modes.
    activeMode : str
        The mode it was in when asked.
    """

    name: str
    modes: tuple[Mts793ControlMode, ...]
    activeMode: str = ""

    def getName(self) -> str:
        """The channel's name."""
        return self.name

    def getModes(self) -> CsiList[Mts793ControlMode]:
        """The channel's control modes (a new list)."""
        return ControlModeList(self.modes)

    def getActiveMode(self) -> str:
        """Extension: the mode the channel is in now."""
        return self.activeMode


@dataclass(frozen=True, slots=True)
class Mts793Signal:
    """A station signal a feedback signal can name.

    Parameters
    ----------
    name : str
        The signal's name, e.g. ``"Ch 1 Force"``.
    dimension : str
        Its dimension, e.g. ``"Force"``.
    unit : str
        Its station (system) unit, e.g. ``"kN"``.
    """

    name: str
    dimension: str
    unit: str = ""

    def getName(self) -> str:
        """The signal's name."""
        return self.name

    def getDimension(self) -> str:
        """The signal's dimension."""
        return self.dimension

    def getUnit(self) -> str:
        """Extension: the station (system) unit of the signal."""
        return self.unit


@dataclass(frozen=True, slots=True)
class Mts793Unit:
    """A unit of a dimension (``IMts793Unit``).

    Parameters
    ----------
    name : str
        The unit as MTS writes it, e.g. ``"in/Sec^2"``.
    """

    name: str

    def getName(self) -> str:
        """The unit's name."""
        return self.name


@dataclass(frozen=True, slots=True)
class Mts793Dimension:
    """A dimension the station converts, with its station unit and common units.

    Parameters
    ----------
    name : str
        The dimension, e.g. ``"Length"``.
    defaultUnit : str
        The station (system) unit, e.g. ``"mm"``.
    units : tuple of str
        Units a configuration may use for it.
    """

    name: str
    defaultUnit: str
    units: tuple[str, ...]

    def getName(self) -> str:
        """The dimension's name."""
        return self.name

    def getDefaultUnit(self) -> Mts793Unit:
        """The station unit of the dimension."""
        return Mts793Unit(self.defaultUnit)

    def getUnits(self) -> CsiList[Mts793Unit]:
        """The units a configuration may use for the dimension."""
        return UnitList(Mts793Unit(u) for u in self.units)


_LIST_DOC = """{what} (``ICsiList`` of ``{item}``).

    Parameters
    ----------
    items : iterable of {item}
        The items.
    """


class StationList(CsiList[Mts793Station]):
    __doc__ = _LIST_DOC.format(what="Stations", item="Mts793Station")
    item_type = Mts793Station


class ControlModeList(CsiList[Mts793ControlMode]):
    __doc__ = _LIST_DOC.format(what="A channel's control modes", item="Mts793ControlMode")
    item_type = Mts793ControlMode


class ControlChannelList(CsiList[Mts793ControlChannel]):
    __doc__ = _LIST_DOC.format(what="Control channels", item="Mts793ControlChannel")
    item_type = Mts793ControlChannel


class SignalList(CsiList[Mts793Signal]):
    __doc__ = _LIST_DOC.format(what="Station signals", item="Mts793Signal")
    item_type = Mts793Signal


class UnitList(CsiList[Mts793Unit]):
    __doc__ = _LIST_DOC.format(what="Units of a dimension", item="Mts793Unit")
    item_type = Mts793Unit


class DimensionList(CsiList[Mts793Dimension]):
    __doc__ = _LIST_DOC.format(what="Dimensions", item="Mts793Dimension")
    item_type = Mts793Dimension
