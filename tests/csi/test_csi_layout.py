"""The CSI package's rooms: public import paths, ``__all__``, and no import of ``ports``.

``vcontroller.csi`` is the lower room (the client and the wire format); the station side
``vcontroller.ports.csi`` imports from it, never the reverse (docs/csi-protocol.md).
"""

from __future__ import annotations

import ast
import importlib
import subprocess
import sys
from pathlib import Path

import pytest

CSI = Path(__file__).resolve().parents[2] / "vcontroller" / "csi"
MODULES = sorted(p.stem for p in CSI.glob("*.py") if p.stem != "__init__")


def test_the_csi_modules_are_the_documented_ones() -> None:
    assert MODULES == [
        "checks", "client", "config", "controller", "errors", "link", "objects", "profiles",
        "protocol",
    ]


@pytest.mark.parametrize("name", MODULES)
def test_no_csi_module_imports_the_ports_room(name: str) -> None:
    tree = ast.parse((CSI / f"{name}.py").read_text())
    imported = [
        node.module if isinstance(node, ast.ImportFrom) else alias.name
        for node in ast.walk(tree)
        if isinstance(node, ast.Import | ast.ImportFrom)
        for alias in node.names
    ]
    assert imported, name
    assert not [m for m in imported if m and m.startswith("vcontroller.ports")], name


def test_importing_the_client_loads_nothing_of_the_station() -> None:
    code = (
        "import sys, vcontroller.csi, vcontroller.csi.client; "
        "print(sorted(m for m in sys.modules if m.startswith(('vcontroller.ports', "
        "'vcontroller.station'))))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=CSI.parents[1], capture_output=True, text=True,
        timeout=60, check=True,
    ).stdout
    assert out.strip() == "[]"


@pytest.mark.parametrize("name", ["__init__", *MODULES])
def test_every_public_module_declares_all(name: str) -> None:
    module = importlib.import_module(
        "vcontroller.csi" if name == "__init__" else f"vcontroller.csi.{name}"
    )
    names = module.__all__
    assert len(set(names)) == len(names)
    for public in names:
        assert hasattr(module, public), (name, public)


def test_the_old_client_module_still_exports_the_same_objects() -> None:
    import vcontroller.csi as csi
    from vcontroller.csi import client

    assert client.__all__ == [
        "CsiController", "CsiControllerState", "CsiCtlrEvents", "CsiProfileDataType",
        "Mts793ControlChannel", "Mts793ControlMode", "Mts793Dimension", "Mts793Signal",
        "Mts793Station", "Mts793Unit", "Profile", "Ramp",
    ]
    for public in client.__all__:
        assert getattr(client, public) is getattr(csi, public), public


def test_the_station_session_error_is_both_protocol_errors() -> None:
    from vcontroller.csi import protocol
    from vcontroller.ports import base
    from vcontroller.ports.csi import CsiSession

    with pytest.raises(base.ProtocolError) as caught:
        CsiSession().feed(b"{\n")
    assert isinstance(caught.value, protocol.ProtocolError)
