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
        """A controller for the station's CSI port.

        Parameters
        ----------
        host : str, optional
            The station's host; default from ``$VCONTROLLER_CSI`` ("host:port"), else
            127.0.0.1.
        port : int, optional
            The CSI port; default from ``$VCONTROLLER_CSI``, else 7930.
        timeout : float
            Seconds to wait for a reply.

        Returns
        -------
        CsiController
            Not connected yet: the first call that needs the station connects.
        """
        return CsiController(host, port, timeout)

    @staticmethod
    def newRamp() -> Ramp:
        """An empty ramp (no channels, rampTime 0, no waiting)."""
        return Ramp()

    @staticmethod
    def newProfile() -> Profile:
        """An empty profile (no channels or points, deltaT 0.01 s)."""
        return Profile()

    @staticmethod
    def newConfiguration() -> Configuration:
        """An empty configuration."""
        return Configuration()

    @staticmethod
    def newControlPoint(name: str = "") -> ControlPoint:
        """A control point without DOFs or feedback signals.

        Parameters
        ----------
        name : str
            Its label.

        Returns
        -------
        ControlPoint
            The new control point.
        """
        return ControlPoint(name)

    @staticmethod
    def newDegreeOfFreedom(
        name: str = "", mts793ControlChannel: str = "", mts793ControlMode: str = ""
    ) -> DegreeOfFreedom:
        """A degree of freedom.

        Parameters
        ----------
        name : str
            Its label.
        mts793ControlChannel : str
            The station's control channel it drives.
        mts793ControlMode : str
            The channel's control mode it drives it in.

        Returns
        -------
        DegreeOfFreedom
            The new DOF.
        """
        return DegreeOfFreedom(name, mts793ControlChannel, mts793ControlMode)

    @staticmethod
    def newFeedbackSignal(name: str = "", mts793Signal: str = "") -> FeedbackSignal:
        """A feedback signal.

        Parameters
        ----------
        name : str
            Its label.
        mts793Signal : str
            The station signal it reads.

        Returns
        -------
        FeedbackSignal
            The new feedback signal.
        """
        return FeedbackSignal(name, mts793Signal)

    @staticmethod
    def newDimensionUnit(dimension: str = "", unit: str = "") -> DimensionUnit:
        """A DimensionUnitSet entry.

        Parameters
        ----------
        dimension : str
            The dimension, e.g. ``"Length"``.
        unit : str
            Its unit for ramp targets and feedback, e.g. ``"in"``.

        Returns
        -------
        DimensionUnit
            The new entry.
        """
        return DimensionUnit(dimension, unit)
