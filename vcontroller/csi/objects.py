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
    name: str

    def getName(self) -> str:
        return self.name


@dataclass(frozen=True, slots=True)
class Mts793ControlMode:
    name: str
    feedbackSignal: str

    def getName(self) -> str:
        return self.name

    def getFeedbackSignal(self) -> str:
        return self.feedbackSignal


@dataclass(frozen=True, slots=True)
class Mts793ControlChannel:
    name: str
    modes: tuple[Mts793ControlMode, ...]
    activeMode: str = ""

    def getName(self) -> str:
        return self.name

    def getModes(self) -> CsiList[Mts793ControlMode]:
        return ControlModeList(self.modes)

    def getActiveMode(self) -> str:
        """Extension: the mode the channel is in now."""
        return self.activeMode


@dataclass(frozen=True, slots=True)
class Mts793Signal:
    name: str
    dimension: str
    unit: str = ""

    def getName(self) -> str:
        return self.name

    def getDimension(self) -> str:
        return self.dimension

    def getUnit(self) -> str:
        """Extension: the station (system) unit of the signal."""
        return self.unit


@dataclass(frozen=True, slots=True)
class Mts793Unit:
    name: str

    def getName(self) -> str:
        return self.name


@dataclass(frozen=True, slots=True)
class Mts793Dimension:
    name: str
    defaultUnit: str
    units: tuple[str, ...]

    def getName(self) -> str:
        return self.name

    def getDefaultUnit(self) -> Mts793Unit:
        return Mts793Unit(self.defaultUnit)

    def getUnits(self) -> CsiList[Mts793Unit]:
        return UnitList(Mts793Unit(u) for u in self.units)


class StationList(CsiList[Mts793Station]):
    item_type = Mts793Station


class ControlModeList(CsiList[Mts793ControlMode]):
    item_type = Mts793ControlMode


class ControlChannelList(CsiList[Mts793ControlChannel]):
    item_type = Mts793ControlChannel


class SignalList(CsiList[Mts793Signal]):
    item_type = Mts793Signal


class UnitList(CsiList[Mts793Unit]):
    item_type = Mts793Unit


class DimensionList(CsiList[Mts793Dimension]):
    item_type = Mts793Dimension

