"""Station.serve(): real sockets, a real openseespy client process, the console over TCP.

openseespy holds the interpreter while it waits on its socket (wire-protocols.md §5.7), so the
model runs in its own process (tests/clients/opensees_models.py) while the station serves from
a thread of this one.  The ideal station reaches every trial exactly and measures force = K·d,
so the hybrid run equals the same model with an elastic element up to the rounding of K·d's
summation order: 1e-12 relative, as tests/hybrid/test_hybrid_ideal_models.py.
"""

from __future__ import annotations

import socket
import time
from pathlib import Path

import pytest
from api_helpers import IDEAL, STATIONS
from hybrid_helpers import K2, GcClient, max_rel_diff, model_args, run_model

from vcontroller import Station, StationConfigError, StationError

K2_SET = [f"specimen.stiffness={K2}"]


def wait_until(pred, timeout: float = 30.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.01)
    return False


def test_serve_an_openseespy_model_matches_its_elastic_twin(tmp_path: Path) -> None:
    log: list[str] = []
    st = Station.from_file(IDEAL, overrides=K2_SET, log=log.append)
    args = model_args(2, "newmark", 300, K2)
    with st.serve(port=0, protocol="genericclient", clock="fast") as server:
        assert isinstance(server.port, int) and server.port > 0
        assert server.running
        result = run_model(server.port, args, tmp_path / "gc.json")
        assert wait_until(lambda: any("ended the session (DIE)" in m for m in log))
    assert not server.running
    ref = run_model(None, args, tmp_path / "ref.json")
    assert result["mode"] == "genericClient" and ref["mode"] == "reference"
    assert result["status"] == 0 and result["steps"] == ref["steps"] == 300
    assert max_rel_diff(result["disp"], ref["disp"]) <= 1e-12
    assert max_rel_diff(result["force"], ref["force"]) <= 1e-12
    assert max(abs(v) for row in ref["disp"] for v in row) > 1e-4  # something happened
    assert st.time > 0  # simulated time advanced as the client demanded
    # the port is closed after the block
    with pytest.raises(OSError):
        socket.create_connection(("127.0.0.1", server.port), timeout=5).close()


def test_serve_then_stop_and_drive_the_station_from_this_thread() -> None:
    st = Station.from_file(IDEAL, overrides=["specimen.stiffness=[[100.0]]"],
                           log=lambda _m: None)
    server = st.serve()
    try:
        with pytest.raises(StationError, match="being served"):
            st.run(ticks=1)
        client = GcClient(server.port, 1)
        assert client.force([0.125]) == [12.5]
        assert st.value("DOF 1 Displacement") == 0.125  # read while the loop runs
        # the loop steps aside between its turns: calls from this thread never starve
        assert all(st.value("DOF 1 Force") == 12.5 for _ in range(200))
        client.sock.close()
    finally:
        server.stop()
    assert not server.running
    st.run(ticks=1)  # in this thread again


def test_serve_the_console_over_tcp() -> None:
    st = Station.from_file(IDEAL, overrides=["specimen.stiffness=[[100.0]]"],
                           log=lambda _m: None)
    with st.serve(port=None, ports=False, console="tcp:0") as server:
        assert server.port is None and server.ports == []
        assert isinstance(server.console_port, int) and server.console_port > 0
        with socket.create_connection(("127.0.0.1", server.console_port), timeout=30) as sock:
            f = sock.makefile("rwb")
            f.write(b"prompt off\r\n")  # past the greeting, with whole lines from here on
            f.flush()
            while not f.readline().rstrip().endswith(b"OK prompt off"):
                pass

            def reply() -> bytes:  # the next answer, past pushed station events ("* ...")
                line = f.readline()
                while line.startswith(b"* "):
                    line = f.readline()
                return line

            f.write(b"hsm off\r\n")
            f.flush()
            assert reply().startswith(b"OK HSM off requested")
            assert wait_until(lambda: st.hsm_state == "off")
            f.write(b"interlocks\r\n")
            f.flush()
            assert reply() == b"none\r\n"
            f.write(b"quit\r\n")
            f.flush()


def test_serve_refuses_what_it_cannot_serve() -> None:
    st = Station.from_file(IDEAL, log=lambda _m: None)
    with pytest.raises(StationConfigError, match="unknown protocol"):
        st.serve(protocol="modbus")
    with pytest.raises(StationConfigError, match="nothing to serve"):
        st.serve(ports=False)
    with pytest.raises(StationConfigError, match="clock"):
        st.serve(clock="slow")
    busy = socket.socket()
    busy.bind(("127.0.0.1", 0))
    busy.listen()
    try:
        with pytest.raises(StationConfigError, match="cannot open the ports"):
            st.serve(port=busy.getsockname()[1])
    finally:
        busy.close()
    with st.serve() as server:  # nothing above left the station half-served
        assert server.running
    assert Station.from_toml(IDEAL.read_text(), base_dir=STATIONS, log=lambda _m: None)


def test_serve_with_the_realtime_clock_advances_with_the_wall_clock() -> None:
    st = Station.from_file(IDEAL, log=lambda _m: None)
    with st.serve(ports=False, console="tcp:0", clock="realtime") as server:
        assert server.running
        assert wait_until(lambda: st.time >= 0.05)  # ticks run without any client
    stopped_at = st.tick
    time.sleep(0.05)
    assert st.tick == stopped_at  # and stop when the block ends


def test_a_stopped_server_reports_its_run_as_vcontroller_run_does() -> None:
    st = Station.from_file(IDEAL, overrides=["specimen.stiffness=[[100.0]]"],
                           log=lambda _m: None)
    with st.serve() as server:
        assert server.result is None and server.summary is None
        client = GcClient(server.port, 1)
        assert client.force([0.25]) == [25.0]
        client.sock.close()
    summary = server.summary
    assert summary is not None and server.result is not None
    assert summary["ticks"] == server.result.ticks == st.tick > 0
    assert summary["stopped_by"] == "stop"
    assert (summary["faults"], summary["exit_status"], server.exit_status) == ([], 0, 0)
    assert summary["growing_oscillations"] == 0  # the growth watch looked at the run
    assert list(summary)[-1] == "exit_status"


def test_a_calculation_fault_while_served_is_a_station_fault(tmp_path: Path) -> None:
    from api_helpers import twice_station

    log: list[str] = []
    st = Station.from_file(twice_station(tmp_path), log=log.append)
    with st.serve(ports=False, console="tcp:0", clock="realtime") as server:
        assert wait_until(lambda: st.tick > 0)
    assert server.exit_status == 3  # vcontroller run's EXIT_STATION_FAULT
    assert server.summary["faults"] == st.faults and len(st.faults) == 1
    assert "integer division by zero" in st.faults[0]


def test_serve_without_background_runs_the_loop_in_this_thread() -> None:
    st = Station.from_file(IDEAL, overrides=["specimen.stiffness=[[100.0]]"],
                           log=lambda _m: None)
    server = st.serve(ports=False, console="tcp:0", background=False)
    try:
        assert not server.running and server.console_port
        result = server.run(0.5)  # no client: the fast clock runs freely to the duration
    finally:
        server.stop()
    assert (result.ticks, result.stopped_by) == (512, "duration")
    assert server.summary["simulated_s"] == 0.5 == st.time
    st.run(ticks=1)  # served no more
