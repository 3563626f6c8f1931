"""An adapter that answers garbage, nothing listening, and the [specimen] keys' checks.

The garbage comes from a scripted adapter server (a socket in a thread of this process,
speaking the adapter element's side of wire-protocols.md §3 byte for byte); the station is
the facade in process, its client a Python genericClient (tests/hybrid's GcClient)."""

from __future__ import annotations

import math
import struct
import subprocess
import time

import pytest
from adapter_helpers import NBYTES, ScriptedAdapter, adapter_sets, free_port, good
from hybrid_helpers import IDEAL, PY, REPO, GcClient, recv_exact

from vcontroller.api import Station, StationConfigError


def _station(adapter: ScriptedAdapter, log: list[str], *extra: str) -> Station:
    return Station.from_file(IDEAL, adapter_sets(adapter.port, "specimen.timeout=2.0", *extra),
                             log=log.append)


@pytest.mark.parametrize("clock", ["fast", "realtime"])
def test_each_reply_carries_the_force_of_its_own_trial(clock):
    adapter = ScriptedAdapter(lambda i, d: good(d))  # force = 2 d, unlike the file's K = 1
    try:
        st = _station(adapter, [])
        with st.serve(port=0, clock=clock) as server:
            gc = GcClient(server.port, 1, timeout=10.0)
            for d in (0.25, -0.5, 0.75, 0.125, 1.0):
                assert gc.force([d]) == [2.0 * d]
            gc.die()
            gc.close()
        assert adapter.trials == [0.0, 0.25, -0.5, 0.75, 0.125, 1.0]
    finally:
        adapter.close()


@pytest.mark.parametrize(("bad", "why"), [
    (struct.pack("<2d", 0.5, math.nan) + bytes(NBYTES - 16), "is not all finite"),
    (good(0.5) + b"\0" * 8, "bytes more than one 2048-byte reply"),
])
def test_garbage_reply_mid_run_interlocks_and_the_client_gets_no_force(bad, why):
    adapter = ScriptedAdapter(lambda i, d: good(d) if i < 3 else bad)
    log: list[str] = []
    try:
        st = _station(adapter, log)
        with st.serve(port=0) as server:
            assert adapter.ids == (1, 0, 0, 0, 0, 1, 0, 0, 1, 0, 256)  # ECSimFEAdapter's
            gc = GcClient(server.port, 1, timeout=3.0)
            assert gc.force([0.25]) == [0.5]  # the adapter's force, not the K d of the file
            assert gc.force([0.5]) == [1.0]
            gc.trial([0.75])
            gc.sock.sendall(gc.msg(10.0))
            with pytest.raises(TimeoutError):  # interlocked: no reply at all
                recv_exact(gc.sock, 8 * gc.ds)
            gc.close()
            trip = [ln for ln in log if ln.startswith("interlock: specimen adapter")]
            assert len(trip) == 1 and why in trip[0], log
            assert adapter.trials == [0.0, 0.25, 0.5, 0.75]  # the start, then one per trial
            assert math.isnan(st.value("DOF 1 Force"))  # INVALID, not a stale force
            # a reset does not bring a dead link back: the next model step trips again
            assert st.reset() == []
            st.set_program_state("run")
            st.ramp({"DOF 1": 0.1}, 0.0)
            deadline = time.monotonic() + 10
            while not st.interlocks and time.monotonic() < deadline:
                time.sleep(0.01)
            assert "the link is down" in st.interlocks[0]
        assert server.exit_status == 3
    finally:
        adapter.close()


def test_garbage_at_the_first_exchange_is_a_start_up_error():
    adapter = ScriptedAdapter(lambda i, d: struct.pack("<d", math.inf) * 256)
    log: list[str] = []
    try:
        st = _station(adapter, log)
        with pytest.raises(StationConfigError, match=r"cannot open the ports: specimen adapter "
                           r"127\.0\.0\.1:\d+: garbage reply: .* is not all finite \(at the "
                           r"first exchange\)"):
            st.serve(port=0)
    finally:
        adapter.close()


def test_nothing_listening_is_a_clear_message_and_exit_status_1():
    port = free_port()
    cmd = [PY, "-m", "vcontroller", "run", str(IDEAL), "--clock", "fast", "--port", "0", "-q"]
    for s in adapter_sets(port, "specimen.connect_timeout=0.5"):
        cmd += ["--set", s]
    done = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=60,
                          stdin=subprocess.DEVNULL)
    assert done.returncode == 1, done.stderr
    assert (f"vcontroller run: cannot open the ports: specimen adapter 127.0.0.1:{port}: "
            "nothing listens there after 0.5 s") in done.stderr
    assert "start the slave model (its element adapter) first" in done.stderr


@pytest.mark.parametrize(("sets", "message"), [
    (['specimen.type="adaptor"'],
     'specimen.type: unknown specimen type "adaptor"; types: calculated, adapter'),
    (['specimen.type="adapter"'], 'specimen.address: an adapter specimen needs address'),
    (['specimen.type="adapter"', 'specimen.address="127.0.0.1"'],
     'specimen.address: expected "HOST:PORT" with a port 1-65535, got "127.0.0.1"'),
    (['specimen.type="adapter"', 'specimen.address="h:1"', "specimen.dofs=[2]"],
     "specimen.dofs[0]: a specimen DOF is 1 to 1, got 2"),
    (['specimen.type="adapter"', 'specimen.address="h:1"', "specimen.penalty=-5"],
     "specimen.penalty: must be a positive stiffness, got -5"),
    (['specimen.type="adapter"', 'specimen.address="h:1"', "specimen.timeout=0"],
     "specimen.timeout: must be more than 0 s"),
    (['specimen.type="adapter"', 'specimen.address="h:1"', 'specimen.forces=["a", "b"]'],
     "specimen.forces: needs one signal per carried DOF (1), 2 listed"),
    (['specimen.address="h:1"'], 'specimen.address: is for specimen.type = "adapter" only'),
    (['specimen.type="adapter"', 'specimen.adress="h:1"'],
     "unknown key 'adress' (did you mean 'address'?)"),
])
def test_specimen_keys_are_checked_with_their_names(sets, message):
    with pytest.raises(StationConfigError) as err:
        Station.from_file(IDEAL, sets)
    assert message in str(err.value)


def test_adapter_forces_must_be_a_signal_of_their_own():
    from vcontroller.api import StationBuildError

    with pytest.raises(StationBuildError, match=r'specimen.forces\[0\]: "DOF 1 Command" is '
                       r"produced by control channel"):
        Station.from_file(IDEAL, adapter_sets(1, 'specimen.forces=["DOF 1 Command"]'))


@pytest.mark.parametrize(("station", "sets", "disps", "forces"), [
    (IDEAL, ["specimen.stiffness=[[1.0, 0.0], [0.0, 2.0]]"],
     ["DOF 1 Displacement", "DOF 2 Displacement"], ["DOF 1 Force", "DOF 2 Force"]),
    (IDEAL, ["specimen.stiffness=[[1.0, 0.0], [0.0, 2.0]]", "specimen.dofs=[2]"],
     ["DOF 2 Displacement"], ["DOF 2 Force"]),
    (REPO / "stations" / "uniaxial.toml", [], ["Actuator Displacement"], ["Specimen Force"]),
])
def test_the_specimen_calculations_signals_are_the_adapters(station, sets, disps, forces):
    """The "Specimen" calculation is not run; its length inputs and outputs, in the order its
    script declares them, are what the adapter is sent and holds (docs/methods/fe-adapter.md)."""
    st = Station.from_file(station, adapter_sets(1, *sets))
    sp = st.runtime.cfg.specimen
    assert (sp.displacements, sp.forces) == (disps, forces)
    assert "Specimen" not in [u.name for u in st.runtime.program.units]
    assert st.runtime.program.signals[forces[0]].producer == "the specimen adapter"


def test_penalty_advice_warns_outside_two_to_eight_orders():
    from vcontroller.ports.adapter_link import penalty_advice

    assert "WARNING: below 2 orders" in penalty_advice(10.0, 1.0)
    assert "falls short of each displacement by 0.0909" in penalty_advice(10.0, 1.0)
    assert "WARNING" not in penalty_advice(1e3, 1.0)
    assert "WARNING: above 8 orders of magnitude, kb x (ctrl - db) keeps only about 6 digits" \
        in penalty_advice(1e10, 1.0)
    assert "cannot be checked" in penalty_advice(None, 1.0)
