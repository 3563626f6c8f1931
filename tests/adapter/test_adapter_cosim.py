"""FE-adapter co-simulation end to end: an openseespy master (genericClient) -> the ideal
station with ``specimen.type = "adapter"`` -> an openseespy slave (adapter element), as
docs/methods/fe-adapter.md runs it."""

from __future__ import annotations

import math
import signal
import time

from adapter_helpers import (
    finish,
    free_port,
    read_lines,
    run_reference,
    start_master,
    start_slave,
    start_station,
)

K = 1.0  # kN/mm, the slave's spring
KB = 1000.0  # the adapter's penalty: 3 orders above K
MASS = 0.01  # the master's default: omega = sqrt(K / MASS) = 10 rad/s
STEPS = 300  # of 0.01 s
EPS = K / (K + KB)  # the adapter reaches d kb/(kb + k): the specimen looks this much softer
K_EFF = K * KB / (K + KB)


def _max_diff(a: list[dict], b: list[dict], key: str) -> float:
    return max(abs(x[key] - y[key]) for x, y in zip(a, b, strict=True))


def cosimulation(tmp_path, *slave_args: str, clock: str = "fast") -> tuple[list[dict], str]:
    """Slave, station (--until-done), master to the end; the master's steps, station log."""
    slave_port = free_port()
    slave = start_slave(slave_port, "--stiffness", str(K), "--penalty", str(KB), *slave_args)
    with start_station(slave_port, "--until-done", sets=(f"specimen.penalty={KB}",),
                       clock=clock) as station:
        master = start_master(station.port, tmp_path / "master.jsonl", "--steps", str(STEPS))
        rc, out = finish(master)
        assert rc == 0, out + station.describe()
        assert station.proc.wait(timeout=30) == 0, station.describe()
    src, sout = finish(slave)
    assert src == 255, sout  # DIE from the station: Adapter.cpp's exit(-1)
    assert "successfully completed" in sout
    got = read_lines(tmp_path / "master.jsonl")
    assert len(got) == STEPS
    return got, station.log()


def test_master_matches_one_model_within_the_penalty_error(tmp_path):
    got, log = cosimulation(tmp_path)
    one = run_reference(tmp_path / "one.jsonl", "--reference", str(K), "--steps", str(STEPS))
    peak = max(abs(r["disp"]) for r in one)
    assert peak > 1.0  # a response worth comparing (mm)
    # The co-simulation is the one model with K_EFF = K (1 - EPS): its static deflection is
    # EPS too large and its frequency EPS/2 too low, a phase lag of omega t EPS/2 by time t.
    omega, t_end = math.sqrt(K / MASS), STEPS * 0.01
    bound = EPS * (1.0 + omega * t_end / 2.0) * peak
    diff = _max_diff(got, one, "disp")
    assert diff <= bound, (diff, bound)
    assert diff > 0.05 * bound  # the penalty's error shows: this is not the reference run
    # ... and that is all it is: against the one model with K_EFF it agrees to what the
    # slave's kb (ctrl - db) keeps (about 1e-16 kb/k relative per step, over 600 exchanges)
    eff = run_reference(tmp_path / "eff.jsonl", "--reference", repr(K_EFF), "--steps",
                        str(STEPS))
    assert _max_diff(got, eff, "disp") <= 1e-9 * peak
    assert _max_diff(got, eff, "force") <= 1e-9 * K * peak
    assert "penalty 1000 = 1e+03 x the specimen stiffness 1" in log


def test_nonlinear_slave_matches_one_model_within_the_penalty_error(tmp_path):
    """A Steel01 spring (yield force 2 kN, 5 % hardening) driven far past yield."""
    steel = ("--steel01", "2.0", "0.05")
    got, _ = cosimulation(tmp_path, *steel)
    one = run_reference(tmp_path / "one.jsonl", "--reference", str(K), *steel, "--steps",
                        str(STEPS))
    peak = max(abs(r["disp"]) for r in one)
    fmax = max(abs(r["force"]) for r in one)
    assert fmax < 0.2 * K * peak  # it yielded: the force is far below K times the peak
    # The adapter's node stops short of each command by the force over the penalty, at most
    # fmax / KB; a spring no stiffer than K turns that into at most K fmax / KB of force,
    # and the response drifts from it as the elastic case's does (omega t / 2).
    omega, t_end = math.sqrt(K / MASS), STEPS * 0.01
    bound = fmax / KB * (1.0 + omega * t_end / 2.0)
    assert _max_diff(got, one, "disp") <= bound
    assert _max_diff(got, one, "force") <= K * bound


def test_real_time_clock_cosimulation_runs_to_the_end(tmp_path):
    """With --clock realtime the link runs from the ports' service between ticks; every force
    the master gets is the slave's K_EFF u (tests/adapter/test_adapter_faults.py checks, trial
    by trial, that none is a trial old)."""
    got, log = cosimulation(tmp_path, clock="realtime")
    assert "interlock" not in log
    _no_wrong_forces(got)
    assert sum(1 for r in got if r["disp"] != 0.0) > STEPS // 2


def _wait_steps(path, count: int, proc, timeout: float = 30.0) -> int:
    end = time.monotonic() + timeout
    while time.monotonic() < end and proc.poll() is None:
        n = len(read_lines(path))
        if n >= count:
            return n
        time.sleep(0.02)
    raise AssertionError(f"the master did not reach step {count}")


def _no_wrong_forces(rows: list[dict]) -> None:
    """Every force the master received is the slave's K_EFF u: none stale, none garbage."""
    for r in rows:
        assert math.isfinite(r["force"])
        assert abs(r["force"] - K_EFF * r["disp"]) <= 1e-9 * max(1.0, abs(r["disp"])), r


def _failing_slave(tmp_path, how: int, pattern: str, sets: tuple[str, ...] = ()):
    slave_port = free_port()
    slave = start_slave(slave_port, "--stiffness", str(K), "--penalty", str(KB))
    out = tmp_path / "master.jsonl"
    try:
        with start_station(slave_port, sets=sets) as station:
            master = start_master(station.port, out, "--steps", "100000")
            try:
                _wait_steps(out, 50, master)
                slave.send_signal(how)
                line = station.wait_log(pattern, timeout=30)
                station.wait_log("trial waits: the station is interlocked", timeout=30)
                before = len(read_lines(out))
                time.sleep(0.5)  # the master waits for a reply that does not come
                rows = read_lines(out)
                assert len(rows) <= before + 1  # at most the step written as the slave went
                assert master.poll() is None
                _no_wrong_forces(rows)
            finally:
                finish(master, timeout=0.1)  # a genericClient without a reply spins: kill it
            code = station.stop()
        assert code == 3, station.describe()  # a station fault: the interlock
        return line, station.log()
    finally:
        if how == signal.SIGSTOP:
            slave.send_signal(signal.SIGCONT)
        finish(slave, timeout=0.1)


def test_slave_killed_mid_run_interlocks_and_the_master_gets_no_force(tmp_path):
    lines, log = _failing_slave(tmp_path, signal.SIGKILL,
                                r"interlock: specimen adapter 127\.0\.0\.1:\d+: ")
    assert "slave died?" in lines[0], log
    assert "the command holds and no force goes to the clients" in lines[0]


def test_slave_that_hangs_times_out_and_interlocks(tmp_path):
    lines, log = _failing_slave(tmp_path, signal.SIGSTOP,
                                r"interlock: specimen adapter .*no reply within 1 s",
                                sets=("specimen.timeout=1.0",))
    assert "slave lags or hangs" in lines[0], log
