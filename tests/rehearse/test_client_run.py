"""``run_client``: a real openseespy model against the ideal station, and clients that crash,
hang, never connect, or outlive the station (vcontroller/hybrid/client.py)."""

from __future__ import annotations

import json
import signal
import subprocess

import numpy as np
import pytest
from client_helpers import (
    CONNECT,
    IDEAL,
    PY,
    RUN_TIMEOUT,
    SDOF,
    group_members,
    ideal,
    pid_alive,
    python_c,
    tight_limit,
)

from vcontroller.hybrid.client import ClientError, client_command, run_client


def sdof(tmp_path, *extra: str) -> str:
    """examples/hybrid_sdof.py as a --client COMMAND string, the port as ``{port}``."""
    out = tmp_path / "client.json"
    return f"{PY} {SDOF} --port {{port}} --out {out} " + " ".join(extra)


def test_openseespy_client_finishes_with_its_own_history(tmp_path):
    # El Centro's first 4 s are quiet: 6 s of it move the storey by 2.4 mm
    run = run_client(ideal(), sdof(tmp_path, "--duration", "6"), timeout=RUN_TIMEOUT)
    assert run.ended == "client finished", run.stderr_tail
    assert run.cause == "finished" and run.returncode == 0 and run.connected
    assert "300 steps, peak displacement 2.405 mm" in run.stdout_tail
    assert run.result.stopped_by == "stop"  # the client's end ended the station loop
    own = json.loads((tmp_path / "client.json").read_text())
    h = run.history
    assert sorted(h) == ["command", "force", "measured", "station_time", "time"]
    assert run.dof_names == ["DOF 1"] and run.length_factors == run.force_factors == [1.0]
    assert h["command"].shape == h["measured"].shape == h["force"].shape == (300, 1)
    # one row per model step; the doubles cross the wire unchanged (unit factors), so the
    # station's record is the model's own to the bit: its time, its displacement (the
    # trial the ideal station reaches exactly) and the force it was answered
    assert np.array_equal(h["time"], own["time"])
    assert np.array_equal(h["command"][:, 0], own["disp"])
    assert np.array_equal(h["measured"][:, 0], own["disp"])
    assert np.array_equal(h["force"][:, 0], own["force"])
    assert np.all(np.diff(h["station_time"]) > 0)
    assert run.lines() == [f"client {run.summary()['command']} (port {run.port}): "
                           "client finished"]
    assert run.dt == pytest.approx(0.02, rel=1e-9)  # El Centro's step, as the model took it
    # where the time went: openseespy's start-up alone takes CPU; the rest is accounted for
    assert sorted(run.timings) == ["client_cpu_s", "station_cpu_s", "wall_s"]
    assert run.timings["client_cpu_s"] > 0 and run.timings["station_cpu_s"] > 0
    assert group_members(run.pid) == []


def test_port_reaches_the_client_in_its_arguments_and_environment():
    # a moment connected before it exits, so the station accepts it first (the realtime test)
    code = (CONNECT + "assert sys.argv[1] == os.environ['VCONTROLLER_PORT']; time.sleep(0.5); "
            "s.close()")
    run = run_client(ideal(), [*python_c(code), "{port}"], timeout=RUN_TIMEOUT)
    assert run.ended == "client finished", run.stderr_tail
    assert run.command[-1] == str(run.port) and run.connected
    assert run.history["time"].size == 0  # it sent no trial
    assert run.history["command"].shape == (0, 0) and run.dof_names == []


def test_client_exiting_with_an_error_ends_the_station():
    run = run_client(ideal(), python_c(CONNECT + "sys.exit(3)"), timeout=RUN_TIMEOUT)
    assert run.ended == "client exited with status 3"
    assert run.cause == "exited" and run.returncode == 3
    assert run.result.stopped_by == "stop"


def test_client_raising_reports_its_traceback():
    code = CONNECT + "raise RuntimeError('the model blew up')"
    run = run_client(ideal(), python_c(code), timeout=RUN_TIMEOUT)
    assert run.ended == "client exited with status 1"
    assert "RuntimeError: the model blew up" in run.stderr_tail
    lines = run.lines()
    assert lines[0].endswith(f"(port {run.port}): client exited with status 1")
    assert lines[-1] == "    RuntimeError: the model blew up"
    summary = run.summary()
    assert (summary["ended"], summary["cause"], summary["returncode"], summary["steps"]) == (
        "client exited with status 1", "exited", 1, 0)
    assert json.loads(json.dumps(summary)) == summary


def test_client_killed_by_a_signal_is_a_crash():
    code = CONNECT + "import signal; os.kill(os.getpid(), signal.SIGSEGV)"
    run = run_client(ideal(), python_c(code), timeout=RUN_TIMEOUT)
    assert run.ended == "client crashed (signal SIGSEGV)"
    assert run.cause == "crashed" and run.returncode == -signal.SIGSEGV


def test_hanging_client_is_killed_with_its_children(tmp_path):
    # it connects, starts a child of its own, says the child's pid, then waits forever
    child = tmp_path / "child.pid"
    code = (CONNECT + "import subprocess; "
            "c = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(600)']); "
            f"open({str(child)!r}, 'w').write(str(c.pid)); time.sleep(600)")
    said: list[str] = []
    run = run_client(ideal(), python_c(code), stall_s=1.0, timeout=RUN_TIMEOUT,
                     log=said.append)
    assert run.ended.startswith("client stalled for "), run.ended
    assert said[0].startswith(f"client started (pid {run.pid}): ")
    assert said[-1] == (f"watchdog: {run.ended}; the client (pid {run.pid}) and its process "
                        "group were ended")
    assert run.cause == "stalled" and run.connected
    assert float(run.ended.split()[-2]) >= 1.0
    assert run.returncode == -signal.SIGTERM
    assert group_members(run.pid) == []
    assert not pid_alive(int(child.read_text()))


def test_client_that_never_connects_times_out():
    run = run_client(ideal(), python_c("import time; time.sleep(600)"), connect_timeout_s=1.0,
                     timeout=RUN_TIMEOUT)
    assert run.ended == "client never connected within 1 s"
    assert run.cause == "never-connected" and not run.connected
    assert group_members(run.pid) == []


@pytest.mark.parametrize("action", ["program hold", "program stop", "interlock",
                                    "station power off"])
def test_limit_trip_stops_the_station_and_ends_the_client(tmp_path, action):
    # the El Centro response peaks at 22.7 mm (docs/hybrid.md); a 5 mm limit holds or stops
    # the test, the client waits for its reply for ever: the watchdog ends it
    run = run_client(ideal(tight_limit(action)), sdof(tmp_path, "--duration", "10"),
                     timeout=RUN_TIMEOUT)
    assert run.ended in (f'station stopped: limit "DOF 1 Displacement" upper 5 -> {action}',
                         f'station stopped: limit "DOF 1 Displacement" lower -5 -> {action}')
    assert run.cause == "station" and run.returncode == -signal.SIGTERM
    assert group_members(run.pid) == []
    # the trial that crossed the limit was held, never answered: every row is within it,
    # the last ones just below
    assert 4.0 < np.max(np.abs(run.history["measured"])) <= 5.0
    # the station loop's own account, as `vcontroller run` reports it (a station fault for
    # the actions that end the test, docs/running.md)
    assert bool(run.result.stops) == (action != "program hold")
    assert not (tmp_path / "client.json").exists()  # it never got to write its output


def test_duration_counts_the_clients_steps(tmp_path):
    # 2 ticks per model step (predictor and corrector, one-tick ramps): 0.25 s of station
    # time is 128 steps; time does not run freely while openseespy starts
    run = run_client(ideal(), sdof(tmp_path, "--duration", "10"), duration=0.25,
                     timeout=RUN_TIMEOUT)
    assert run.ended == "station stopped: duration 0.25 s reached"
    assert run.history["station_time"][-1] == pytest.approx(0.25, abs=2 / 1024)
    assert group_members(run.pid) == []


def test_realtime_clock_serves_a_client():
    # the client stays connected a moment: one that connects and exits at once may be gone
    # before the station's loop has accepted it (the watchdog sees the exit first)
    run = run_client(ideal(), python_c(CONNECT + "time.sleep(0.5); s.close()"),
                     clock="realtime", strategy="sleep", timeout=RUN_TIMEOUT)
    assert run.ended == "client finished" and run.connected
    assert run.result.ticks > 0


def test_command_is_split_as_a_shell_would_with_the_port():
    assert client_command("python 'my model.py' --port {port} --out=r{port}.json", 8090) == [
        "python", "my model.py", "--port", "8090", "--out=r8090.json"]
    assert client_command(["opensees", "model.tcl", "{port}"], 7) == ["opensees", "model.tcl",
                                                                     "7"]


@pytest.mark.parametrize("command, why", [
    ("", "--client needs a command"),
    ("python 'model.py", "No closing quotation"),
    ("/nonexistent/opensees model.tcl", "cannot start the client /nonexistent/opensees"),
])
def test_bad_command_is_refused_and_the_port_closed(command, why):
    station = ideal()
    with pytest.raises(ClientError, match=why):
        run_client(station, command, timeout=RUN_TIMEOUT)
    with station.serve(port=0) as server:  # the station is served no longer
        assert server.port


def test_history_is_in_the_stations_units(tmp_path):
    # the DOF map says the model works in m and N: the history holds what the station
    # commanded and measured (mm, kN), the port's own conversion of the model's numbers
    units = ['ports[0].dofs["DOF 1"].length_unit="m"', 'ports[0].dofs["DOF 1"].force_unit="N"']
    run = run_client(ideal(*units), sdof(tmp_path, "--duration", "6"), timeout=RUN_TIMEOUT)
    assert run.ended == "client finished", run.stderr_tail
    assert run.length_factors == [1000.0] and run.force_factors == [0.001]
    own = json.loads((tmp_path / "client.json").read_text())
    h = run.history
    assert np.max(np.abs(own["disp"])) > 1e-6  # the storey moves (by microns in metres)
    assert np.array_equal(h["command"][:, 0], np.array(own["disp"]) * 1000.0)
    assert np.array_equal(h["measured"][:, 0], h["command"][:, 0])  # the ideal actuator
    assert np.array_equal(h["force"][:, 0] / 0.001, own["force"])


def test_an_online_verdict_stops_the_station(tmp_path):
    seen = []

    def grew(h: dict) -> str | None:
        seen.append(h["measured"].shape)
        return "grew past 3 mm" if np.max(np.abs(h["measured"]), initial=0.0) > 3.0 else None

    run = run_client(ideal(), sdof(tmp_path, "--duration", "10"), stop_if=grew,
                     stop_if_every=8, timeout=RUN_TIMEOUT)
    assert run.ended == "station stopped: grew past 3 mm"
    assert run.cause == "station" and group_members(run.pid) == []
    # called every 8 steps or more with the rows so far, and stopped at the first call past
    # 3 mm: the steps are counted, not timed, so it stops in time on any machine
    rows = [s[0] for s in seen]
    assert len(rows) >= 2 and rows[0] >= 8 and min(np.diff(rows)) >= 8
    assert all(s[1] == 1 for s in seen)
    measured = np.abs(run.history["measured"][:, 0])
    assert np.max(measured[: rows[-2]]) <= 3.0 < np.max(measured[: rows[-1]])


def test_a_port_served_without_the_watchdog_answers_as_before(tmp_path):
    # the reply hook costs nothing and changes nothing when unused: `vcontroller run`'s ports
    # (here Station.serve) answer an openseespy model as they did before it existed
    out = tmp_path / "plain.json"
    station = ideal()
    with station.serve(port=0) as server:
        proc = subprocess.run([PY, str(SDOF), "--port", str(server.port), "--duration", "6",
                               "--out", str(out)], capture_output=True, text=True,
                              timeout=RUN_TIMEOUT)
    assert proc.returncode == 0, proc.stderr
    assert "300 steps, peak displacement 2.405 mm" in proc.stdout
    with_watchdog = run_client(ideal(), sdof(tmp_path, "--duration", "6"), timeout=RUN_TIMEOUT)
    own = json.loads((tmp_path / "client.json").read_text())
    assert json.loads(out.read_text()) == own
    assert with_watchdog.ended == "client finished"


RUNNER = """
import sys
from vcontroller import Station
from vcontroller.hybrid.client import run_client
station = Station.from_file(sys.argv[1], ["specimen.stiffness=[[1.19]]"])
run = run_client(station, sys.argv[2:], stall_s=None, timeout=120.0)
print(run.pid, run.ended, flush=True)
"""


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_ctrl_c_or_sigterm_ends_the_station_and_the_client(sig):
    # run_client in a process of its own (the signal goes to it alone), its client connected
    # and waiting for ever; the station log on stderr says when the client is in
    hang = python_c(CONNECT + "time.sleep(600)")
    proc = subprocess.Popen([PY, "-c", RUNNER, str(IDEAL), *hang], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        for line in proc.stderr:
            if " connected" in line:
                break
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=RUN_TIMEOUT)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    pid, ended = out.split(" ", 1)
    assert ended.strip() == f"station stopped: {sig.name}"
    assert group_members(int(pid)) == []
