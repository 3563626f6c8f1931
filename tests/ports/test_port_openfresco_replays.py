"""The OpenFresco replay clients (tests/clients/openfresco_clients.py) against the sessions,
over real TCP sockets: checks the clients and the sessions together, end to end."""

from __future__ import annotations

import json
import socket
import struct
import subprocess
import sys
import threading

import pytest
from openfresco_clients import (
    Step,
    generic_tcp_client,
    shadow_site_client,
    sine_steps,
)
from port_helpers import CLIENTS, SessionServer, Specimen, matvec

from vcontroller.ports.base import Commit, Die, Info, Query, Setup, Sizes, Trial
from vcontroller.ports.generictcp import GenericTcpSession
from vcontroller.ports.shadowsite import ShadowSiteSession

K2 = [[120.0, -20.0], [-20.0, 80.0]]
K1 = [[50.0]]


def test_shadow_site_replay_against_the_session() -> None:
    server = SessionServer(ShadowSiteSession(actor_tag=9), Specimen(K2))
    size_trial, size_out = (2, 2, 2, 0, 1), (2, 2, 2, 2, 1)
    steps = sine_steps(25, size_trial)
    result = shadow_site_client(
        "127.0.0.1",
        server.port,
        steps,
        site_tag=4,
        size_trial=size_trial,
        size_out=size_out,
    )
    events = server.join()
    assert (result.actor_tag, result.version, result.data_size) == (9.0, 2.8, 256)
    assert result.die_reply == [4.0, 9.0]
    assert len(result.daq) == 25
    for step, daq in zip(steps, result.daq, strict=True):
        expected = [*step.disp, *step.vel, *step.accel, *matvec(K2, step.disp), step.time]
        assert daq == expected
    setups = [e for e in events if isinstance(e, Setup)]
    assert setups == [Setup(Sizes(size_trial, size_out), 256)]
    trials = [e for e in events if isinstance(e, Trial)]
    assert [t.disp for t in trials] == [tuple(s.disp) for s in steps]
    assert [t.time for t in trials] == [s.time for s in steps]
    commits = [e for e in events if isinstance(e, Commit)]
    assert [c.time for c in commits] == [s.time for s in steps]
    assert sum(isinstance(e, Query) for e in events) == 25
    assert isinstance(events[-1], Die)


def test_shadow_site_with_a_small_data_size() -> None:
    """-dataSize 16: open/setup stay 256 doubles, the rest is 16 doubles (128 bytes)."""
    server = SessionServer(ShadowSiteSession(), Specimen(K1))
    result = shadow_site_client(
        "127.0.0.1",
        server.port,
        [Step(disp=[0.25], time=0.5)],
        size_trial=(1, 0, 0, 0, 1),
        size_out=(1, 0, 0, 1, 0),
        data_size=16,
    )
    server.join()
    assert result.data_size == 16
    assert result.daq == [[0.25, 12.5]]
    assert result.die_reply == [4.0, 1.0]


def test_shadow_site_client_exits_on_a_version_mismatch() -> None:
    """The replay checks the echoed version like ShadowExpSite does (§5.17)."""
    listener = socket.create_server(("127.0.0.1", 0))
    port = listener.getsockname()[1]

    def wrong_actor() -> None:
        conn, _ = listener.accept()
        with conn:
            conn.recv(4)
            conn.sendall(struct.pack("<i", 1))
            got = b""
            while len(got) < 2048:
                got += conn.recv(2048 - len(got))
            conn.sendall(struct.pack("<3d", 0.0, 1.0, 2.7) + bytes(2048 - 24))
        listener.close()

    thread = threading.Thread(target=wrong_actor, daemon=True)
    thread.start()
    with pytest.raises(ConnectionError, match="version mismatch"):
        shadow_site_client("127.0.0.1", port, [], timeout=5.0)
    thread.join(5.0)


def test_generic_tcp_replay_against_the_session() -> None:
    server = SessionServer(GenericTcpSession(), Specimen(K1))
    lines = ["# controller parameters", "gain = 1.5 with a much longer tail than the next", "x=1"]
    steps = sine_steps(30, (1, 0, 0, 0, 0))
    result = generic_tcp_client("127.0.0.1", server.port, steps, init_lines=lines)
    events = server.join()
    assert result.initial_daq == [0.0, 0.0]  # the initial [3, 0…] + [6] after 'Enter'
    assert result.daq == [[s.disp[0], 50.0 * s.disp[0]] for s in steps]
    assert [e.text for e in events if isinstance(e, Info)] == lines
    assert events[0] == Setup(Sizes((1, 0, 0, 0, 0), (1, 0, 0, 1, 0)), 256)
    assert sum(isinstance(e, Trial) for e in events) == 31
    assert sum(isinstance(e, Query) for e in events) == 31
    assert not any(isinstance(e, Commit) for e in events)  # commit sends nothing
    assert isinstance(events[-1], Die)


@pytest.mark.parametrize("protocol", ["shadowsite", "generictcp"])
def test_command_line_clients(protocol: str, tmp_path) -> None:
    session = ShadowSiteSession() if protocol == "shadowsite" else GenericTcpSession()
    server = SessionServer(session, Specimen([[10.0, 0.0], [0.0, 20.0]]))
    init = tmp_path / "init.txt"
    init.write_text("a=1\nb=2\n")
    cmd = [sys.executable, str(CLIENTS / "openfresco_clients.py"), protocol]
    cmd += ["--port", str(server.port), "--steps", "5", "--ndof", "2", "--timeout", "10"]
    if protocol == "generictcp":
        cmd += ["--init-file", str(init)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=30)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    server.join()
    assert len(out["daq"]) == 5
    if protocol == "shadowsite":
        assert out["die_reply"] == [4.0, 1.0]
        d = out["daq"][0][:2]
        assert out["daq"][0][6:8] == [10.0 * d[0], 20.0 * d[1]]
    else:
        assert [e.text for e in server.events if isinstance(e, Info)] == ["a=1", "b=2"]
        d = out["daq"][0][:2]
        assert out["daq"][0][2:] == [10.0 * d[0], 20.0 * d[1]]
