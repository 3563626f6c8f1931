"""An adapter specimen on a station with actuator dynamics (stations/uniaxial.toml): the
plant is loaded by the slave's force, and each reply carries the force of its own trial
through the load cell chain (docs/methods/fe-adapter.md, "On a station with actuator
dynamics").

The first tests use a scripted adapter (tests/adapter/adapter_helpers.py) whose forces the
test chooses, and the station in process; the last ones are co-simulations with openseespy on
both sides, as docs/methods/fe-adapter.md runs them, with the station's recording."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from adapter_helpers import (
    NBYTES,
    ScriptedAdapter,
    adapter_sets,
    finish,
    free_port,
    read_lines,
    start_master,
    start_slave,
    start_station,
)
from hybrid_helpers import IDEAL, UNIAXIAL, GcClient, recv_exact

from vcontroller.api import Station
from vcontroller.record.reader import read_recording

# The load cell chain without what it adds to the specimen's force: no swivel friction, no
# load-cell noise or ADC, so what reaches "Ch 1 Force" is the specimen's force itself.
NO_FRICTION = 'calculated["Load cell"].bind."Friction Force"=0.0'
EXACT_FORCE = ('sensors["Ch 1 Force"].noise=0.0', 'sensors["Ch 1 Force"].bits=0')
EXACT_LVDT = ('sensors["Ch 1 Displacement"].noise=0.0', 'sensors["Ch 1 Displacement"].bits=0')
KS = 1.19  # stations/uniaxial.toml's specimen.stiffness: the actuator's ks
OFFSET = "Actuator: Specimen Force"  # the actuator's load input the link sets


def slave_force(d: float) -> float:
    """A specimen nothing like the station's 1.19 kN/mm spring, nonlinear so that a force a
    trial old is a different number."""
    return 3.0 * d + 0.4 * d * abs(d)


class Slave:
    """The scripted adapter's replies, with the piston displacement the station stood at
    when each exchange came (the station waits in the exchange, so it is still)."""

    def __init__(self, garbage_from: int | None = None) -> None:
        self.station: Station | None = None
        self.sent: list[tuple[float, float, float]] = []  # (d, force, piston displacement)
        self.garbage_from = garbage_from  # from this exchange on, a NaN force
        self.adapter = ScriptedAdapter(self.reply)

    def reply(self, i: int, d: float) -> bytes:
        f = slave_force(d)
        if self.garbage_from is not None and i >= self.garbage_from:
            f = math.nan
        x = self.station.runtime.value("Piston Displacement") if self.station else math.nan
        self.sent.append((d, f, x))
        return struct.pack("<2d", d, f) + bytes(NBYTES - 16)

    def open(self, *sets: str, log=None) -> Station:
        self.station = Station.from_file(UNIAXIAL, adapter_sets(self.adapter.port, *sets),
                                         log=log)
        return self.station


def close_to(load: float, f: float, x: float) -> bool:
    """``load`` is ``f`` to what the rounding of ``(f - ks x) + ks x`` leaves: a few ulps of
    the larger term."""
    return abs(load - f) <= 1e-12 * max(1.0, abs(f), KS * abs(x))


TRIALS = (0.25, -0.5, 0.75, 0.125, 1.0, 3.0, 2.0, 2.0, -1.5)


def test_the_adapter_loads_the_actuator_that_steps_the_specimens_stiffness():
    """calcs/plant/actuator.calc with ks = "@specimen.stiffness[0][0]" and "Specimen Force"
    bound to 0.0 (stations/uniaxial.toml): with an adapter specimen that input becomes a
    recorded signal of the link's; with the calculated specimen it stays a private constant;
    with ks given as a number it is not the specimen's, and is left alone."""
    from vcontroller.ports.adapter_link import daq_ticks
    from vcontroller.station.typed import PlantLoad

    st = Station.from_file(UNIAXIAL, adapter_sets(1))
    program = st.runtime.program
    assert st.runtime.cfg.specimen.plant_loads == [
        PlantLoad(0, OFFSET, KS, "Piston Displacement")]
    assert program.signals[OFFSET].producer == "the specimen adapter"
    assert OFFSET in program.recorded and OFFSET in st.signals
    assert daq_ticks(program) == 2  # the force sensor samples the load cell a tick late
    assert daq_ticks(Station.from_file(UNIAXIAL, adapter_sets(1, NO_FRICTION)).runtime
                     .program) == 1
    assert daq_ticks(Station.from_file(IDEAL, adapter_sets(1)).runtime.program) == 0
    plain = Station.from_file(UNIAXIAL)
    assert plain.runtime.program.signals[OFFSET].private
    assert OFFSET not in plain.signals
    own = Station.from_file(UNIAXIAL, adapter_sets(1, 'calculated["Actuator"].params.ks=1.19'))
    assert own.runtime.cfg.specimen.plant_loads == []
    assert own.runtime.program.signals[OFFSET].private


@pytest.mark.parametrize("clock", ["fast", "realtime"])
def test_each_reply_is_the_slaves_force_of_this_trial_through_the_load_cell(clock):
    """Friction and load-cell noise off: the force a client gets for trial i is the slave's
    force for the displacement the station sent it for trial i, to the rounding; and at
    that exchange the plant felt exactly that force."""
    slave = Slave()
    try:
        st = slave.open(NO_FRICTION, *EXACT_FORCE)
        with st.serve(port=0, clock=clock) as server:
            gc = GcClient(server.port, 1, timeout=10.0)
            for i, target in enumerate(TRIALS, start=1):
                (got,) = gc.force([target])
                _, f, x = slave.sent[i]  # [0] is the exchange at connection
                assert got == pytest.approx(f, rel=1e-12, abs=1e-12), (i, target, slave.sent)
                # the plant steps ks x itself; its load input holds f - ks x from the exchange
                assert close_to(st.runtime.value(OFFSET) + KS * x, f, x), (i, x, f)
            gc.die()
            gc.close()
        sent = [d for d, _, _ in slave.sent[1:]]
        assert len(sent) == len(TRIALS)
        # the station's dynamics act between the two models: the slave gets the achieved
        # displacement at the end of each ramp, not the target
        assert max(abs(d - t) for d, t in zip(sent, TRIALS, strict=True)) > 0.05
    finally:
        slave.adapter.close()


def test_the_reply_is_the_load_cells_reading_with_the_swivel_friction(tmp_path):
    """The station as shipped, with its swivel friction: the load cell calculation reads the
    friction, which comes out of the plant, so the force sensor runs before it in the tick
    (the cycle through the plant) and samples it a tick late.  The link waits two DAQ ticks,
    and each reply is the load cell's reading of the slave's force of this trial: the
    recorded "Load Cell Force" of the first DAQ tick, the slave's force plus that tick's
    friction, as the sensor sampled it in the second."""
    slave = Slave()
    log: list[str] = []
    try:
        st = slave.open(*EXACT_FORCE, log=log.append)
        replies = []
        with st.record(tmp_path / "run.h5"), st.serve(port=0, clock="fast") as server:
            gc = GcClient(server.port, 1, timeout=10.0)
            for target in TRIALS:
                replies.append((gc.force([target])[0], st.runtime.tick))
            gc.die()
            gc.close()
        rec = read_recording(tmp_path / "run.h5")
        assert any("2 DAQ ticks after each exchange" in ln for ln in log), log
        ticks = rec["System Tick Count"]
        for i, (got, tick) in enumerate(replies, start=1):
            f = slave.sent[i][1]
            row = int(np.searchsorted(ticks, tick - 1))  # the last tick before the reply
            assert ticks[row] == tick - 1
            first = row - 1  # the first DAQ tick: the load cell reads the new force
            assert rec["Specimen Force"][first] == f and rec["Specimen Force"][first - 1] != f
            friction = rec["Swivel Friction"][first]
            assert rec["Load Cell Force"][first] == pytest.approx(f + friction, rel=1e-12)
            assert got == rec["Ch 1 Force"][row] == rec["Load Cell Force"][first], i
        assert max(abs(got - f) for (got, _), (_, f, _) in zip(
            replies, slave.sent[1:], strict=True)) > 1.0  # the LuGre swivel did act
    finally:
        slave.adapter.close()


def test_the_piston_settles_on_the_slaves_force_not_on_the_stations_spring():
    """Hold one trial displacement for 1 s of station time (repeated trials, each an
    exchange): the hydraulic force A·PL comes to rest on the slave's force at the achieved
    displacement, 3.0·d + 0.4·d², not on the station's ks·d = 1.19·d.  The slowest pole of the
    loop (the ~14 Hz servo loop, time constant about 11 ms) has decayed by e^-80 by then, so
    what is left is rounding: 1e-9 of the force."""
    slave = Slave()
    try:
        st = slave.open(NO_FRICTION, *EXACT_FORCE, *EXACT_LVDT)
        with st.serve(port=0, clock="fast") as server:
            gc = GcClient(server.port, 1, timeout=10.0)
            for _ in range(20):  # 20 x (51 + 1) ticks = 1.02 s
                gc.force([2.0])
            hydraulic = st.runtime.value("Actuator Force")
            x = st.runtime.value("Piston Displacement")
            gc.die()
            gc.close()
        d, f, _ = slave.sent[-1]
        assert abs(d - 2.0) < 0.01  # settled at the target
        assert hydraulic == pytest.approx(f, rel=1e-9)
        assert abs(hydraulic - KS * x) > 0.5 * abs(f)  # not the station's spring
    finally:
        slave.adapter.close()


def test_a_garbage_force_interlocks_and_leaves_the_plants_load_where_it_was():
    """The link goes down: the forces become NaN (INVALID, what the ports must not pass on),
    but the plant keeps the specimen's last load -- a NaN there would take the piston, the
    LVDT and the station's state with it."""
    slave = Slave(garbage_from=3)
    log: list[str] = []
    try:
        st = slave.open(NO_FRICTION, *EXACT_FORCE, log=log.append)
        with st.serve(port=0, clock="fast") as server:
            gc = GcClient(server.port, 1, timeout=3.0)
            gc.force([0.5])
            gc.force([1.0])
            load = st.runtime.value(OFFSET)
            gc.trial([1.5])
            gc.sock.sendall(gc.msg(10.0))
            with pytest.raises(TimeoutError):  # interlocked: no reply at all
                recv_exact(gc.sock, 8 * gc.ds)
            gc.close()
            assert any("interlock: specimen adapter" in ln and "is not all finite" in ln
                       for ln in log), log
            assert math.isnan(st.runtime.value("Specimen Force"))
            assert st.runtime.value(OFFSET) == load
            assert math.isfinite(st.runtime.value("Piston Displacement"))
            assert math.isfinite(st.runtime.value("Ch 1 Displacement"))
    finally:
        slave.adapter.close()


# ----------------------------------------------------------------------------- openseespy

K = 1.0  # kN/mm, the slave's spring (its initial stiffness with --steel01)
KB = 1000.0  # the adapter's penalty
K_EFF = K * KB / (K + KB)  # what the slave's adapter reports per mm it is sent
MASS = 0.01  # the master's: omega = sqrt(K / MASS) = 10 rad/s
DT = 0.01  # the master's step
STEPS = 300
FY, B = 2.0, 0.05  # the Steel01 slave's yield force (kN) and hardening ratio
QUIET = (NO_FRICTION, *EXACT_FORCE, f"specimen.stiffness=[[{K}]]")


def cosimulation(tmp_path, station, *slave_args: str, sets=(), record: bool = False):
    """Slave, station (--until-done), master to the end: the master's steps, and the
    station's recording when asked for."""
    tmp_path.mkdir(exist_ok=True)
    slave_port = free_port()
    slave = start_slave(slave_port, "--stiffness", str(K), "--penalty", str(KB), *slave_args)
    h5 = tmp_path / "run.h5"
    args = ("--until-done", "--record", str(h5)) if record else ("--until-done",)
    with start_station(slave_port, *args, sets=(f"specimen.penalty={KB}", *sets),
                       station=station) as st:
        master = start_master(st.port, tmp_path / "master.jsonl", "--steps", str(STEPS))
        rc, out = finish(master)
        assert rc == 0, out + st.describe()
        assert st.proc.wait(timeout=60) == 0, st.describe()
    code, sout = finish(slave)
    assert code == 255, sout
    rows = read_lines(tmp_path / "master.jsonl")
    assert len(rows) == STEPS
    return rows, (read_recording(h5) if record else None)


def exchanges(rec) -> dict[str, np.ndarray]:
    """What the recording says about each exchange.  The link sets the plant's load input
    between ticks T and T+1 (T: the tick a ramp ended): row T holds the displacement it sent
    and the piston's, row T+1 (the DAQ tick) the new force through the load cell."""
    off = rec[OFFSET]
    after = np.nonzero(np.diff(off) != 0.0)[0] + 1
    before = after - 1
    return {
        "sent": rec["Actuator Displacement"][before],
        "target": rec["Ch 1 Command"][before],
        "piston": rec["Piston Displacement"][before],
        "offset": off[after],
        "force": rec["Specimen Force"][after],
        "load cell": rec["Ch 1 Force"][after],
    }


def forces_at_zero(ex) -> tuple[list[float], list[float]]:
    """The load cell's force where the sent displacement crosses zero, going up and going
    down (linear between the two exchanges on either side)."""
    d, f = ex["sent"], ex["load cell"]
    up, down = [], []
    for k in np.nonzero(np.sign(d[1:]) != np.sign(d[:-1]))[0]:
        if d[k] == d[k + 1]:
            continue
        fz = f[k] + (f[k + 1] - f[k]) * (0.0 - d[k]) / (d[k + 1] - d[k])
        (up if d[k + 1] > d[k] else down).append(float(fz))
    return up, down


def test_uniaxial_station_elastic_slave_matches_the_ideal_station_within_the_tracking_error(
        tmp_path):
    """The same co-simulation on the ideal station and on stations/uniaxial.toml (friction
    and load-cell noise off; the LVDT's noise, the servo loop, valve, oil column and loading
    train stay).  At each exchange the slave is sent the achieved displacement u + e, e the
    tracking error at the end of the ramp, and the master receives K_EFF (u + e) through the
    load cell: the difference of the two runs obeys m Δu'' + K_EFF Δu = -K_EFF e, so
    |Δu(t)| <= omega ∫|e| dt, which the test takes from the recording.  Each master step's
    force comes from one of its two exchanges (NewmarkExplicit's two trials), so the sum over
    every exchange bounds it."""
    ideal, _ = cosimulation(tmp_path / "ideal", IDEAL)
    uni, rec = cosimulation(tmp_path / "uni", UNIAXIAL, sets=QUIET, record=True)
    ex = exchanges(rec)
    assert len(ex["sent"]) >= 2 * STEPS
    # every force the load cell passed on is the slave's elastic K_EFF d for what it was sent
    assert np.allclose(ex["load cell"], K_EFF * ex["sent"], rtol=1e-9, atol=1e-12)
    # and the plant felt it at the exchange: its load input + ks x = the force
    assert np.allclose(ex["offset"] + K * ex["piston"], ex["force"], rtol=1e-12, atol=1e-12)
    e = np.abs(ex["sent"] - ex["target"])
    omega = math.sqrt(K / MASS)
    bound = omega * DT * float(e.sum())
    diff = max(abs(a["disp"] - b["disp"]) for a, b in zip(uni, ideal, strict=True))
    peak = max(abs(r["disp"]) for r in ideal)
    assert diff <= bound, (diff, bound, peak)
    assert e.max() > 0.01 * peak  # the station's dynamics do act between the two models
    up, down = forces_at_zero(ex)  # an elastic slave: no loop
    assert up and down and max(map(abs, up + down)) < 1e-9


def test_uniaxial_station_steel01_slave_loads_the_load_cell_with_its_hysteresis(tmp_path):
    """A Steel01 slave (yield force 2 kN, 5 % hardening) on stations/uniaxial.toml: the load
    cell's force at zero displacement is about +FY going up and -FY going down (an elastic
    slave's is 0, above), every force stays inside Steel01's envelope, and at each exchange
    the plant felt the adapter's force."""
    _, rec = cosimulation(tmp_path, UNIAXIAL, "--steel01", str(FY), str(B), sets=QUIET,
                          record=True)
    ex = exchanges(rec)
    assert len(ex["sent"]) >= 2 * STEPS
    assert np.allclose(ex["offset"] + K * ex["piston"], ex["force"], rtol=1e-12, atol=1e-12)
    assert np.array_equal(ex["load cell"], ex["force"])  # friction and noise off
    d, f = ex["sent"], ex["load cell"]
    assert np.max(np.abs(d)) > 5 * FY / K  # far past yield
    # Steel01's bounding lines F = ±FY (1 - B) + B K d, with the adapter's 0.1 % on top
    envelope = (FY * (1 - B) + B * K * np.abs(d)) * (1 + 2 / KB)
    assert np.all(np.abs(f) <= envelope)
    up, down = forces_at_zero(ex)
    assert max(up) > 0.5 * FY and min(down) < -0.5 * FY, (up, down)

