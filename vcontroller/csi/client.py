"""The CSI client, by its older single-module name: ``vcontroller.csi.client``.

The client lives in modules of one concept each: ``controller`` (``CsiController``, its
states and events), ``profiles`` (``Ramp``, ``Profile``), ``objects`` (the 793 station
objects), ``link`` (the TCP connection).  This module re-exports their public names so
``from vcontroller.csi.client import CsiController`` keeps working.
"""

from __future__ import annotations

from vcontroller.csi.controller import CsiController, CsiControllerState, CsiCtlrEvents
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
    "CsiController",
    "CsiControllerState",
    "CsiCtlrEvents",
    "CsiProfileDataType",
    "Mts793ControlChannel",
    "Mts793ControlMode",
    "Mts793Dimension",
    "Mts793Signal",
    "Mts793Station",
    "Mts793Unit",
    "Profile",
    "Ramp",
]
