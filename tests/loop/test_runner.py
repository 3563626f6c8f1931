"""The station loop on real stations: how each clock stops (duration, SIGTERM, an error) and
what it leaves behind (signal handlers, the frozen garbage collector), the fast clock's free
run with ports open and no client, and the faults a run reports."""

from __future__ import annotations

import gc
import os
import signal

import pytest
from loop_helpers import UNIAXIAL, runtime, runtime_from_text, station_text

from vcontroller.loop.runner import run_fast, run_realtime


class Ports:
    """A Service standing in for the hub: counts its calls, says how many clients it has,
    and sends this process SIGTERM after ``stop_after`` waits (as a user's kill would)."""

    def __init__(self, clients: int = 0, stop_after: int | None = None,
                 fail_after: int | None = None):
        self.clients = clients
        self.stop_after = stop_after
        self.fail_after = fail_after
        self.waits = 0
        self.calls = 0

    def service(self, timeout: float) -> None:
        self.calls += 1
        if timeout > 0:
            self.waits += 1
        if self.fail_after is not None and self.calls >= self.fail_after:
            raise RuntimeError("port handler failed")
        if self.stop_after is not None and self.waits >= self.stop_after:
            os.kill(os.getpid(), signal.SIGTERM)

    def close(self) -> None:
        pass


@pytest.fixture
def process_state():
    """The handlers and gc state a run must give back, checked after the test."""
    before = (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM))
    assert gc.get_freeze_count() == 0
    yield
    assert (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)) == before
    assert gc.get_freeze_count() == 0  # unfrozen again


def test_fast_run_stops_at_its_duration(process_state):
    rt = runtime(UNIAXIAL)
    res = run_fast(rt, 0.5)
    assert (res.ticks, res.sim_s, res.stopped_by) == (512, 0.5, "duration")
    res = run_fast(rt, 0.25)  # a second run goes on from where the first stopped
    assert (res.ticks, res.sim_s) == (256, 0.75)
    assert not res.station_fault and res.lateness is None


def test_fast_run_with_a_client_waits_for_it_until_sigterm(process_state):
    rt = runtime(UNIAXIAL)
    ports = Ports(clients=1, stop_after=3)
    res = run_fast(rt, 10.0, [ports], clients=lambda: ports.clients, idle_timeout=0.001)
    assert res.stopped_by == "SIGTERM"
    # only what was asked ran: the hydraulics reaching high pressure (two 0.5 s stages)
    assert rt.pending_ticks() == 0 and rt.hsm_state() == "high"
    assert res.ticks == 1025 and ports.waits == 3
    assert not rt.log.having("runs freely")


def test_fast_run_without_a_client_runs_freely_to_its_duration(process_state):
    rt = runtime(UNIAXIAL)
    ports = Ports(clients=0)
    res = run_fast(rt, 3.0, [ports], clients=lambda: ports.clients)
    assert (res.ticks, res.stopped_by) == (3072, "duration")
    assert ports.waits == 0  # never waited for a client
    (line,) = rt.log.having("no client connected")
    assert "runs freely to the end of --duration 3 s (the channels hold their command)" in line


def test_a_client_connecting_stops_the_free_run(process_state):
    rt = runtime(UNIAXIAL)
    ports = Ports(clients=0, stop_after=2)

    def clients() -> int:  # a client connects at t = 1.5 s
        if rt.time() >= 1.5:
            ports.clients = 1
        return ports.clients

    res = run_fast(rt, 10.0, [ports], clients=clients, idle_timeout=0.001)
    assert res.stopped_by == "SIGTERM"
    assert 1.5 <= res.sim_s < 2.0
    assert rt.log.having("no client connected") and rt.log.having("a client is connected")


def test_without_a_duration_the_fast_clock_waits_for_clients(process_state):
    rt = runtime(UNIAXIAL)
    ports = Ports(clients=0, stop_after=2)
    res = run_fast(rt, None, [ports], clients=lambda: 0, idle_timeout=0.001)
    assert res.stopped_by == "SIGTERM" and res.ticks == 1025  # the hydraulics, no more
    (line,) = rt.log.having("waiting for clients")
    assert line.startswith("fast clock at t = 1.001 s: waiting for clients; simulated time "
                           "advances only as they ask")


def test_an_error_in_a_service_still_restores_the_process(process_state):
    rt = runtime(UNIAXIAL)
    with pytest.raises(RuntimeError, match="port handler failed"):
        run_fast(rt, 2.0, [Ports(clients=1, fail_after=2)], clients=lambda: 1,
                 idle_timeout=0.001)
    with pytest.raises(RuntimeError, match="port handler failed"):
        run_realtime(rt, 2.0, "sleep", [Ports(fail_after=3)])


def test_realtime_run_stops_at_its_duration_and_reports_lateness(process_state):
    rt = runtime(UNIAXIAL)
    res = run_realtime(rt, 0.1, "sleep")
    assert (res.ticks, res.stopped_by) == (round(0.1 * 1024), "duration")
    lat = res.lateness
    assert lat["ticks"] == res.ticks and lat["strategy"] == "sleep"
    assert lat["system_rate"] == 1024 and 0 <= lat["late_ticks"] <= res.ticks


def test_realtime_run_ends_on_sigterm(process_state):
    rt = runtime(UNIAXIAL)
    ports = Ports()

    class Stop(Ports):
        def service(self, timeout: float) -> None:
            self.calls += 1
            if self.calls == 20:
                os.kill(os.getpid(), signal.SIGTERM)

    res = run_realtime(rt, None, "sleep", [ports, Stop()])
    assert res.stopped_by == "SIGTERM"
    assert res.ticks >= 20 and ports.calls >= 20


def test_a_calculation_fault_is_a_station_fault(tmp_path, process_state):
    rt = runtime_from_text(tmp_path, station_text(tmp_path, fault=True))
    res = run_fast(rt, 0.5)
    (fault,) = res.faults
    assert fault.endswith('run-time fault: NaN assigned to output signal "Out"')
    assert res.station_fault and res.stopped_by == "duration"


def test_interlocks_and_stopping_limits_are_station_faults(tmp_path, process_state):
    limit = """
[[limits]]
signal = "Pos"
upper = 0.5
action = "{action}"
"""
    for action, field in (("interlock", "interlocks"), ("program stop", "stops"),
                          ("station power off", "stops")):
        d = tmp_path / action.replace(" ", "_")
        d.mkdir()
        rt = runtime_from_text(d, station_text(d, limit=limit.format(action=action)))
        rt.set_setpoint("Ch", 1.0)
        res = run_fast(rt, 1.0)
        assert res.station_fault, action
        (what,) = getattr(res, field)
        assert "Pos" in what, what
    # an indicating limit is logged but is no fault
    d = tmp_path / "indicate"
    d.mkdir()
    rt = runtime_from_text(d, station_text(d, limit=limit.format(action="indicate")))
    rt.set_setpoint("Ch", 1.0)
    res = run_fast(rt, 1.0)
    assert rt.trip_count == 1 and not res.station_fault
