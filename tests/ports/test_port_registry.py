"""The session registry (``make_session``), the shared sans-IO base, and ``__all__``."""

from __future__ import annotations

import importlib
import inspect
import subprocess
import sys

import pytest
from port_helpers import REPO

from vcontroller.ports import base
from vcontroller.ports.base import StreamSession, printable
from vcontroller.ports.genericclient import GenericClientSession, GenericClientUdpSession
from vcontroller.ports.generictcp import GenericTcpSession
from vcontroller.ports.server import SESSIONS, make_session, register_session
from vcontroller.ports.shadowsite import ShadowSiteSession

MODULES = ("base", "genericclient", "generictcp", "server", "shadowsite", "transport")


@pytest.mark.parametrize(
    ("protocol", "udp", "cls"),
    [
        ("genericclient", False, GenericClientSession),
        ("genericclient", True, GenericClientUdpSession),
        ("shadowsite", False, ShadowSiteSession),
        ("generictcp", False, GenericTcpSession),
    ],
)
def test_each_protocol_name_gives_its_session(protocol: str, udp: bool, cls: type) -> None:
    session = make_session(protocol, udp)
    assert type(session) is cls
    assert isinstance(session, StreamSession)  # the framing all three share lives in base
    assert make_session(protocol, udp) is not session  # a fresh one per client


def test_unknown_names_and_transports_are_refused_with_the_choices() -> None:
    with pytest.raises(ValueError, match=r"no session for protocol 'modbus'; hybrid ports "
                       r"speak genericclient, generictcp, shadowsite$"):
        make_session("modbus")
    with pytest.raises(ValueError, match=r"^shadowsite runs over TCP only; genericclient can "
                       r"run over UDP$"):
        make_session("shadowsite", udp=True)


def test_a_registered_protocol_is_served_by_name() -> None:
    register_session("shadowsite2", "vcontroller.ports.shadowsite:ShadowSiteSession")
    try:
        assert type(make_session("shadowsite2")) is ShadowSiteSession
    finally:
        del SESSIONS["shadowsite2"]
    with pytest.raises(ValueError):
        make_session("shadowsite2")


def test_run_refuses_a_udp_port_for_a_tcp_only_protocol() -> None:
    cmd = [sys.executable, "-m", "vcontroller", "run", "stations/ideal.toml", "--clock", "fast",
           "--port", "0", "--protocol", "shadowsite", "--udp", "-q", "--duration", "1"]
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1, proc.stderr
    assert proc.stderr == ("vcontroller run: cannot open the ports: shadowsite runs over TCP "
                           "only; genericclient can run over UDP\n")


@pytest.mark.parametrize("name", MODULES)
def test_all_names_what_the_module_defines(name: str) -> None:
    module = importlib.import_module(f"vcontroller.ports.{name}")
    missing = [n for n in module.__all__ if not hasattr(module, n)]
    assert not missing
    defined = [n for n, obj in vars(module).items()
               if not n.startswith("_") and (inspect.isclass(obj) or inspect.isfunction(obj))
               and obj.__module__ == module.__name__]
    assert sorted(set(defined) - set(module.__all__)) == []  # every public class and function
    assert len(set(module.__all__)) == len(module.__all__)


def test_printable_escapes_control_characters_and_cuts() -> None:
    assert printable("p=1 µm") == "p=1 µm"  # ordinary text passes unchanged
    assert printable("\x1b[2Jred\x00\r") == "\\x1b[2Jred\\x00\\r"
    assert printable("x" * 500, limit=10) == "x" * 10 + "... (500 characters)"
    assert printable("\x07" * 300).endswith("... (300 characters)")
    assert "\x07" not in printable("\x07" * 300)
    assert base.printable is printable
