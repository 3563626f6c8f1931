"""The two station helpers agree: a test moved from ``Station`` (``vcontroller run`` in its
own process) to ``InProcessStation`` (``Station.serve`` in the test's) sees the same ports,
console and log lines, so its assertions on them still mean what they meant."""

from __future__ import annotations

import json
import re

import pytest
from hybrid_helpers import IDEAL, K2, ConsoleLink, GcClient, InProcessStation, Station, matvec


def session(st: Station | InProcessStation) -> list[str]:
    """One genericClient session and a console command; the log lines it gave, with port
    numbers and peers made alike.  (The lines before it differ in order: the facade requests
    the start-up hydraulics when the station is built, the CLI when its loop starts, and
    only the CLI's loop says it waits for clients.)"""
    assert st.console_tcp is not None
    con = ConsoleLink.tcp(st.console_tcp)
    con.ok("status")  # the loop runs: its start-up lines are out (the CLI's come later)
    st.wait_log(r"console: 127\.0\.0\.1:\d+ connected")
    mark = st.mark()
    client = GcClient(st.ports["genericclient"], 2)
    assert client.force([1.0, -0.5]) == matvec(K2, [1.0, -0.5])
    con.ok('ramp "DOF 1" 2 0.1')  # the console takes the channel from the client's command
    client.die()
    peer = client.peer
    client.close()
    con.close()
    st.wait_log(rf"{re.escape(peer)} closed: peer closed the connection after DIE", since=mark)
    st.wait_log(r"console: 127\.0\.0\.1:\d+ closed", since=mark)
    return [re.sub(r"\b\d{4,5}\b", "N", ln) for ln in st.log_lines()[mark:]]


def test_in_process_station_logs_what_vcontroller_run_writes() -> None:
    args = ("--console", "tcp:0")
    sets = [f"specimen.stiffness={json.dumps(K2)}"]
    with Station(IDEAL, *args, sets=sets, wait_for=("listening", "console tcp")) as cli:
        cli_lines = session(cli)
        cli_ports = sorted(cli.ports)
    with InProcessStation(IDEAL, *args, sets=sets, wait_for=("listening", "console tcp")) as inp:
        inp_lines = session(inp)
        assert sorted(inp.ports) == cli_ports == ["genericclient"]
        assert inp.alive()
    assert inp_lines and all(ln.startswith("vcontroller: ") for ln in inp_lines), inp_lines
    assert sorted(inp_lines) == sorted(cli_lines)


def test_in_process_station_takes_only_what_serve_does() -> None:
    """Options of the command line alone belong to a test that runs it."""
    with pytest.raises(ValueError, match=r"not a serve\(\) option: \['--duration', '1'\]"):
        InProcessStation(IDEAL, "--duration", "1")
