"""``vcontroller.csi``: a Python mirror of MTS's Computer Simulation Interface (``MtsCsi.h``).

The names are the C++ ones (``CsiFactory.newController()``, ``loadConfiguration``,
``runRamp``, ``acquireFeedback`` ...), so code written against ``Mts::ICsiController`` (e.g.
OpenFresco's ECMtsCsi) ports line by line.  The controller talks to a running vcontroller
station over TCP (docs/csi-protocol.md); the station converts between the configuration's
DimensionUnitSet and its own units.

Modules, one concept each: ``config`` (the ``.mtscs`` object model and file format),
``controller`` (``CsiController``, its states and events), ``profiles`` (ramps and
profiles), ``objects`` (the 793 station objects a controller reports), ``link`` (the client's
TCP connection), ``protocol`` (the wire format, shared with the station side in
``vcontroller.ports.csi``), ``checks`` (argument checks), ``errors``.  ``client`` re-exports
the controller, profile and object names under the module's older name.
"""

from __future__ import annotations

from vcontroller.csi.config import (
    Configuration,
    ControlPoint,
    ControlPointList,
    CsiList,
    DegreeOfFreedom,
    DegreeOfFreedomList,
    DimensionUnit,
    DimensionUnitList,
    FeedbackSignal,
    FeedbackSignalList,
)
from vcontroller.csi.controller import CsiController, CsiControllerState, CsiCtlrEvents
from vcontroller.csi.errors import CsiException, CsiIndexError
from vcontroller.csi.objects import (
    Mts793ControlChannel,
    Mts793ControlMode,
    Mts793Dimension,
    Mts793Signal,
    Mts793Station,
    Mts793Unit,
)
from vcontroller.csi.profiles import CsiProfileDataType, Profile, Ramp

__all__ = [
    "Configuration",
    "ControlPoint",
    "ControlPointList",
    "CsiController",
    "CsiControllerState",
    "CsiCtlrEvents",
    "CsiCtlrHardwareReady",
    "CsiCtlrInitial",
    "CsiCtlrReady",
    "CsiCtlrTestRunning",
    "CsiException",
    "CsiFactory",
    "CsiIndexError",
    "CsiList",
    "CsiProfileDataType",
    "CsiProfileData_CSV",
    "CsiProfileData_CSVwithTime",
    "DegreeOfFreedom",
    "DegreeOfFreedomList",
    "DimensionUnit",
    "DimensionUnitList",
    "FeedbackSignal",
    "FeedbackSignalList",
    "Mts793ControlChannel",
    "Mts793ControlMode",
    "Mts793Dimension",
    "Mts793Signal",
    "Mts793Station",
    "Mts793Unit",
    "Profile",
    "Ramp",
]

# The C++ enumerators live in namespace Mts; here they live in the package.
CsiCtlrInitial = CsiControllerState.CsiCtlrInitial
CsiCtlrReady = CsiControllerState.CsiCtlrReady
CsiCtlrHardwareReady = CsiControllerState.CsiCtlrHardwareReady
CsiCtlrTestRunning = CsiControllerState.CsiCtlrTestRunning
CsiProfileData_CSV = CsiProfileDataType.CsiProfileData_CSV
CsiProfileData_CSVwithTime = CsiProfileDataType.CsiProfileData_CSVwithTime


class CsiFactory:
    """``Mts::CsiFactory``: creates every CSI object (static methods, as in C++)."""

    @staticmethod
    def newController(
        host: str | None = None, port: int | None = None, timeout: float = 30.0
    ) -> CsiController:
        """A controller for the station's CSI port: host/port, else $VCONTROLLER_CSI
        ("host:port"), else 127.0.0.1 and the default port 7930."""
        return CsiController(host, port, timeout)

    @staticmethod
    def newRamp() -> Ramp:
        return Ramp()

    @staticmethod
    def newProfile() -> Profile:
        return Profile()

    @staticmethod
    def newConfiguration() -> Configuration:
        return Configuration()

    @staticmethod
    def newControlPoint(name: str = "") -> ControlPoint:
        return ControlPoint(name)

    @staticmethod
    def newDegreeOfFreedom(
        name: str = "", mts793ControlChannel: str = "", mts793ControlMode: str = ""
    ) -> DegreeOfFreedom:
        return DegreeOfFreedom(name, mts793ControlChannel, mts793ControlMode)

    @staticmethod
    def newFeedbackSignal(name: str = "", mts793Signal: str = "") -> FeedbackSignal:
        return FeedbackSignal(name, mts793Signal)

    @staticmethod
    def newDimensionUnit(dimension: str = "", unit: str = "") -> DimensionUnit:
        return DimensionUnit(dimension, unit)
