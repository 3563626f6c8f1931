"""A rehearsal: a numerical model coupled to the station in this process (docs/rehearsal.md).

The model talks to the station through the same genericClient port session a TCP client
uses: ``GenericClientElement`` encodes exactly the messages OpenSees's ``genericClient``
element sends (wire-protocols.md §2: the 44-byte sizes ID, then ``dataSize`` float64 per
message, slot 0 the command code, one send buffer whose trial slots every message carries)
and decodes its replies as the element does.  In a rehearsal its bytes go to the station's
``HybridPort`` over a null-modem connection (ports/transport.InProcessConnection) instead of
a socket, and the station's clock is stepped until the reply is complete; over TCP the same
element class talks to ``vcontroller run`` and gives the same history to the last bit.

Per model step, station time advances by ``dt × time_scale``: the port ramps each trial over
that time (its ramp time is set to it) and the force is the one measured at the ramp's end.
"""

from __future__ import annotations

import re
import struct
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from functools import partial
from operator import itemgetter
from typing import TYPE_CHECKING, Any

import numpy as np

from vcontroller.hybrid.verdict import Verdict
from vcontroller.ports.base import (
    COMMIT,
    DEFAULT_DATA_SIZE,
    DIE,
    GET_FORCE,
    GET_K_INIT,
    GET_MASS,
    ID_STRUCT,
    SET_TRIAL,
)

if TYPE_CHECKING:
    from vcontroller.api import Station
    from vcontroller.hybrid.model import HybridModel

__all__ = ["GenericClientElement", "Rehearsal", "RehearsalError", "rehearse", "rehearse_client"]

_D = struct.Struct("<d")
_COMMIT = float(COMMIT)
_PARK_ROWS = 8192  # history rows kept as lists before they become arrays (rehearse)


class RehearsalError(ValueError):
    """The model and the station do not fit together (bad input: exit status 1)."""


class _Stop(Exception):
    """The rehearsal ends before its last step (the verdict says why)."""


class _Closed(_Stop):
    """The port closed the connection (it refused the client, or a trial)."""


class GenericClientElement:
    """The client side of a genericClient session, byte for byte as OpenSees's element.

    ``send(bytes)`` delivers bytes to the server; ``recv(nbytes)`` returns exactly that many
    bytes of reply.  The element keeps one send buffer of ``dataSize`` doubles and overwrites
    slot 0 with each command code, so every message carries the latest trial (§2.4).  What
    the element sends back to back without waiting for a reply goes out in one write, as
    Nagle sends it: a step's commitState (5) with the next step's setTrialResponse (3) and
    getForce (10).  The bytes, and their order, are the element's.
    """

    def __init__(self, n: int, send: Callable[[bytes], Any], recv: Callable[[int], bytes],
                 data_size: int = DEFAULT_DATA_SIZE) -> None:
        self.n = n
        self.data_size = max(data_size, 1 + 3 * n + 1, n * n)  # GenericClient.cpp:1061
        self.nbytes = nb = 8 * self.data_size
        self.send = send
        self.recv = recv
        self._slots = struct.Struct(f"<{1 + 3 * n + 1}d")  # cmd, d, v, a, t
        self._used = self._slots.size  # the bytes a trial sets; the rest stays zero
        # [5 | trial before] [3 | trial] [10 | trial]: the last third is the element's buffer
        self._run = bytearray(3 * nb)
        self._view = memoryview(self._run)
        self._buf = self._view[2 * nb:]
        self._from_trial = self._view[nb:]  # [3 | trial] [10 | trial]
        self._force_at = 2 * nb
        self._last = slice(2 * nb, 2 * nb + self._used)  # the last trial's slots
        self._pack = self._slots.pack_into
        self._commit_pending = False
        self._force = struct.Struct(f"<{n}d")
        self._unpack_force = self._force.unpack_from
        self.messages = 0

    def setup(self) -> None:
        """Connect: the sizes ID, then the trial the element sends when it is created
        (t = 0, zero state: wire-protocols.md §5.10)."""
        n = self.n
        self.send(ID_STRUCT.pack(n, n, n, 0, 1, 0, 0, 0, n, 0, self.data_size))
        self.trial((0.0,) * n, (0.0,) * n, (0.0,) * n, 0.0)

    def _flush(self) -> None:
        """Send a commit still held back (before anything that is not a trial)."""
        if self._commit_pending:
            self._commit_pending = False
            _D.pack_into(self._buf, 0, float(COMMIT))
            self.send(self._buf)

    def trial(self, d: Sequence[float], v: Sequence[float], a: Sequence[float],
              t: float) -> None:
        """setTrialResponse (3): no reply."""
        self._flush()
        self._slots.pack_into(self._buf, 0, SET_TRIAL, *d, *v, *a, t)
        self.messages += 1
        self.send(self._buf)

    def trial_force(self, d: Sequence[float], v: Sequence[float], a: Sequence[float],
                    t: float) -> tuple[float, ...]:
        """setTrialResponse (3) then getForce (10): the resisting forces at the trial."""
        run, nb, used = self._run, self.nbytes, self._used
        pack = self._slots.pack_into
        if self._commit_pending:  # [5 | the last trial] goes first, in the same write
            self._commit_pending = False
            run[:used] = run[2 * nb:2 * nb + used]
            _D.pack_into(run, 0, float(COMMIT))
            start = 0
        else:
            start = nb
        pack(run, nb, SET_TRIAL, *d, *v, *a, t)
        run[2 * nb:2 * nb + used] = run[nb:nb + used]
        _D.pack_into(run, 2 * nb, float(GET_FORCE))
        self.messages += 2
        self.send(self._view[start:])
        return self._force.unpack_from(self.recv(nb))

    def trial_force_dva(self, dva: Sequence[float], t: float) -> tuple[float, ...]:
        """``trial_force(d, v, a, t)`` with ``dva`` = d, v and a in one sequence: the same
        bytes, sent the same way (a rehearsal's per-step call, vcontroller.hybrid.rehearsal)."""
        run, nb = self._run, self.nbytes
        if self._commit_pending:  # [5 | the last trial] goes first, in the same write
            self._commit_pending = False
            run[:self._used] = run[self._last]
            _D.pack_into(run, 0, _COMMIT)
            data = self._view
        else:
            data = self._from_trial
        pack = self._pack
        pack(run, nb, SET_TRIAL, *dva, t)
        pack(run, self._force_at, GET_FORCE, *dva, t)
        self.messages += 2
        self.send(data)
        return self._unpack_force(self.recv(nb))

    def _code(self, code: int) -> None:
        self._flush()
        _D.pack_into(self._buf, 0, float(code))
        self.messages += 1
        self.send(self._buf)

    def force(self) -> tuple[float, ...]:
        """getForce (10) at the last trial."""
        self._code(GET_FORCE)
        return self._force.unpack_from(self.recv(self.nbytes))

    def matrix(self, code: int) -> np.ndarray:
        """getInitialStiff (12), getTangentStiff (13), getDamp (14), getMass (15): n×n,
        column-major on the wire."""
        self._code(code)
        n = self.n
        values = struct.unpack_from(f"<{n * n}d", self.recv(self.nbytes))
        return np.array(values, dtype=float).reshape(n, n).T.copy()

    def commit(self) -> None:
        """commitState (5): no reply; it goes out with the next trial (or before the next
        other message)."""
        if self._commit_pending:
            self._flush()
        self._commit_pending = True
        self.messages += 1

    def die(self) -> None:
        """DIE (99), as the element's destructor sends it: no reply."""
        self._code(DIE)


@dataclass
class Rehearsal:
    """What a finished rehearsal returns.

    ``history`` holds one row per model step (step 0 is the initial state): ``time`` (model
    s), ``station_time`` (s), ``displacement`` (every model DOF, model units), and per
    experimental DOF ``command``, ``measured`` (displacement) and ``force``, in the station's
    units.  ``summary`` is the ``--summary`` document, ``lines`` the human summary.
    """

    summary: dict
    history: dict[str, np.ndarray]
    lines: list[str]
    exit_status: int
    dof_names: list[str]  # the experimental DOFs' names (their control channels)
    units: dict[str, str]  # "model_length", "station_length", "station_force"
    verdict: Verdict
    result: Any = None  # the station loop's RunResult
    timings: dict[str, float] = field(default_factory=dict)


class _Link:
    """The client's end of the null-modem connection: replies come once the station has run
    the ticks the trial's ramp needs (the fast clock's rule, loop/runner.py)."""

    def __init__(self, rt, port, conn, advance: Callable[[int], None],
                 held: Callable[[], None]) -> None:
        self.rt = rt
        self.port = port
        self.conn = conn
        self.out = conn.out
        self.write = conn.write
        self.advance = advance
        self.held = held
        self.pending = rt.pending_ticks
        self.poll = port.poll

    def recv(self, nbytes: int) -> bytes:
        out = self.out
        while len(out) < nbytes:
            if self.conn.closed:
                raise _Closed(self.conn.reason)
            need = self.pending()
            if not need:
                self.held()  # raises _Stop
            self.advance(need)
            self.poll()
        if len(out) == nbytes:  # the usual case: exactly the reply
            data = bytes(out)
            out.clear()
            return data
        data = bytes(out[:nbytes])
        del out[:nbytes]
        return data


def _port_cfg(rt, model: HybridModel):
    """The station's first hybrid port, its DOFs in the model's experimental order with the
    model's factors where it gives them, ramping each trial over one model step."""
    ports = [p for p in rt.cfg.ports if p.protocol != "csi"]
    if not ports:
        raise RehearsalError(f"{rt.cfg.path}: the station has no hybrid [[ports]] entry; a "
                             "rehearsal needs its DOF map (docs/station-file.md)")
    base = ports[0]
    if not model.experimental:
        raise RehearsalError("the model has no [[experimental]] DOF: nothing for the station "
                             "to carry")
    used = [e.port_dof for e in model.experimental]
    if len(set(used)) != len(used):
        raise RehearsalError(f"[[experimental]] port_dof values {used} must be distinct: one "
                             "model DOF per port DOF")
    dofs = []
    for i, e in enumerate(model.experimental):
        if not 0 <= e.port_dof < len(base.dofs):
            raise RehearsalError(f"experimental[{i}].port_dof = {e.port_dof}: the station's "
                                 f"port maps {len(base.dofs)} DOF(s) (0 to "
                                 f"{len(base.dofs) - 1})")
        d = base.dofs[e.port_dof]
        dofs.append(replace(
            d, length_factor=d.length_factor if e.length_factor is None else e.length_factor,
            force_factor=d.force_factor if e.force_factor is None else e.force_factor))
    spec = model.integrator
    ramp = spec.dt * spec.time_scale
    return replace(base, protocol="genericclient", udp=False, ramp_time=ramp, dofs=dofs)


def _expand(k_exp: np.ndarray, idx: Sequence[int], n: int) -> np.ndarray:
    full = np.zeros((n, n))
    full[np.ix_(idx, idx)] = k_exp
    return full


def rehearse(station: Station, model: HybridModel, *, clock: str = "fast",
             log: Callable[[str], None] | None = None, record: str | None = None,
             strategy: str = "sleep-spin", command_line: str | None = None,
             profile: bool = False) -> Rehearsal:
    """Run ``model`` against ``station`` in this process, to the end or to the verdict's stop.

    Parameters
    ----------
    station : vcontroller.Station
        Built, not served; its start-up hydraulics come up in the first ticks.
    model : HybridModel
        The numerical substructure (vcontroller.hybrid.model).
    clock : str
        ``"fast"``: station time advances only as the model asks; ``"realtime"``: each tick
        waits for its wall-clock deadline (``strategy`` as ``vcontroller run``'s).
    log : callable, optional
        The rehearsal's own lines (default: the station's log).
    record : str, optional
        Record the station to this HDF5 file meanwhile (every row kept).
    profile : bool
        Time the integrator, the session and the station ticks apart (``timings``).

    Returns
    -------
    Rehearsal
        Summary, history, human summary lines, the exit status (0, 3 for a station fault).

    Raises
    ------
    RehearsalError
        The model does not fit the station (DOF map, sizes).
    """
    from vcontroller.api import report
    from vcontroller.hybrid.integrators import make_integrator
    from vcontroller.loop.runner import _Driver
    from vcontroller.loop.watch import GrowthWatch
    from vcontroller.ports.server import HybridPort
    from vcontroller.ports.transport import Hub

    if clock not in ("fast", "realtime"):
        raise RehearsalError(f'clock must be "fast" or "realtime", not "{clock}"')
    if getattr(station, "_server", None) is not None:
        raise RehearsalError("the station is being served (Station.serve); a rehearsal runs "
                             "its loop itself: stop the server first")
    rt = station.runtime
    say = log or rt.log
    pcfg = _port_cfg(rt, model)
    spec = model.integrator
    rate = rt.system_rate
    ticks_per_step = max(1, round(pcfg.ramp_time * rate))
    if abs(ticks_per_step - pcfg.ramp_time * rate) > 1e-6 * ticks_per_step:
        say(f"rehearsal: dt x time_scale = {pcfg.ramp_time:g} s is not a whole number of "
            f"ticks at {rate} Hz: each step takes {ticks_per_step} tick(s) "
            f"({ticks_per_step / rate:g} s of station time)")
    n, exp = model.n, model.experimental
    idx = [e.dof for e in exp]
    if len(set(idx)) != len(idx) or not all(0 <= i < n for i in idx):
        raise RehearsalError(f"[[experimental]] dof values {idx} must be distinct model DOFs "
                             f"0 to {n - 1}")
    k = len(exp)
    names = [d.channel for d in pcfg.dofs]
    sig = rt.program.signals
    units = {"model_length": model.units.get("length", ""),
             "station_length": sig[pcfg.dofs[0].displacement].unit,
             "station_force": sig[pcfg.dofs[0].force].unit}
    bounds = []  # a trial beyond its channel's feedback full scale diverged (model units)
    for d in pcfg.dofs:
        lo, hi = rt.full_scale(rt.active_feedback(d.channel))
        bounds.append(min(abs(lo), abs(hi)) / abs(d.length_factor))

    recorder = None
    if record:
        recorder = station.start_recording(record, on_full="wait", command_line=command_line)
    hub = Hub(log=rt.log)
    watch = GrowthWatch(rt, rt.log)
    drive = _Driver(rt, watch)
    verdict = Verdict(names)
    verdict.watch_steps(bounds)
    timings = {"ticks": 0.0, "session": 0.0, "integrator": 0.0}
    rclock = None
    if clock == "realtime":
        from vcontroller.loop.clocks import RealtimeClock

        rclock = RealtimeClock(rate, strategy)
    done_ticks = [0]

    def advance(need: int) -> None:
        if rclock is None:
            drive.advance(need, split=False)
            return
        for _ in range(need):
            j = done_ticks[0]
            if j == 0:
                rclock.start()
                rclock.stats.add(0)
            else:
                due = rclock.deadline(j)
                rclock.stats.add(rclock.wait(due) - due)
            drive.advance(1, split=False)
            done_ticks[0] = j + 1

    if rclock is None:  # the fast clock: the driver's own call, no wrapper per step
        advance = partial(drive.advance, split=False)
    if profile:
        plain_advance = advance

        def advance(need: int) -> None:
            t0 = time.perf_counter()
            plain_advance(need)
            timings["ticks"] += time.perf_counter() - t0

    now = [0.0]  # model time of the trial being computed

    def held() -> None:
        if rt.interlocks():
            why = "interlock: " + "; ".join(rt.interlocks())
        elif rt.program_state() != "run":
            trips = [f'"{lim.signal}" {lim.kind} limit {lim.value:g} -> {lim.action}'
                     for lim in rt.limits() if lim.tripped]
            why = f"the program is {rt.program_state()}" + (
                " (" + "; ".join(trips) + ")" if trips else "")
        else:
            why = f"the station is not ready (HSM {rt.hsm_state()})"
        verdict.station_stopped(now[0], f"the station stopped the test: {why}")
        raise _Stop(why)

    seen_trips: set[str] = set()
    dof_of = {}  # a limit's signal -> the experimental DOF it belongs to
    for d in pcfg.dofs:
        for name in (d.displacement, d.force, f"{d.channel} Error",
                     rt.channel(d.channel).cfg.command_signal):
            dof_of[name] = d.channel

    def note_trips(t: float) -> None:
        new = [lim for lim in rt.limits() if lim.tripped
               and f"{lim.signal} {lim.kind}" not in seen_trips]
        if not new:
            return
        seen_trips.update(f"{lim.signal} {lim.kind}" for lim in new)
        dofs = {dof_of[lim.signal] for lim in new if lim.signal in dof_of}
        if not dofs and k == 1:
            dofs = {names[0]}  # one DOF: whatever tripped, it was its test
        verdict.note_trips(t, [f'"{lim.signal}" {lim.kind} limit {lim.value:g} -> '
                               f"{lim.action}" for lim in new], sorted(dofs))

    port = HybridPort(hub, rt, pcfg, rt.log, listen=False)
    conn = port.connect_in_process("rehearsal")
    link = _Link(rt, port, conn, advance, held)
    if profile:  # the port's own share of the session: decoding, ramps, replies
        timings["port"] = 0.0
        plain_write, plain_poll = link.write, link.poll

        def timed_write(data: bytes | bytearray) -> None:
            t0 = time.perf_counter()
            plain_write(data)
            timings["port"] += time.perf_counter() - t0

        def timed_poll() -> bool:
            t0 = time.perf_counter()
            try:
                return plain_poll()
            finally:
                timings["port"] += time.perf_counter() - t0

        link.write, link.poll = timed_write, timed_poll
    elem = GenericClientElement(k, link.write, link.recv)  # the bytes straight to the port

    nsteps = model.nsteps
    # the history, a row per finished step: lists while running (an append costs less than
    # a numpy row store), parked as arrays every _PARK_ROWS rows (a list row of floats takes
    # several times the memory of an array row)
    ST: list[int] = []  # station tick at each step's end
    D: list[list[float]] = []
    SIG: list[list[float]] = []  # command, measured, force per experimental DOF
    parked: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []

    def park() -> None:
        parked.append((np.array(ST, dtype=float), np.array(D, dtype=float).reshape(-1, n),
                       np.array(SIG, dtype=float).reshape(-1, 3 * k)))
        ST.clear()
        D.clear()
        SIG.clear()

    read = rt.reader([rt.channel(c).cfg.command_signal for c in names]
                     + [d.displacement for d in pcfg.dofs] + [d.force for d in pcfg.dofs])
    ix = np.array(idx)
    dt = spec.dt
    integ = None
    stopped_by = "end"
    refused = ""
    step = 0
    trips0 = rt.trip_count
    wall0, cpu0 = time.perf_counter(), time.process_time()
    try:
        elem.setup()
        elem.matrix(GET_MASS)  # the analysis asks once (§2.6); no station time
        k_exp = None
        if model.reference is not None:
            k_exp = _expand(np.asarray(model.reference.stiffness, dtype=float), idx, n)
        elif (rt.cfg.specimen.stiffness is not None
              and all(c in rt.cfg.specimen.channels for c in names)):
            k_exp = _expand(elem.matrix(GET_K_INIT), idx, n)
        integ = make_integrator(model, k_experimental=k_exp)

        # the experimental DOFs' entries of u and of the state [d, v, a, ...], as lists
        if idx == list(range(idx[0], idx[0] + k)):
            take_d = itemgetter(slice(idx[0], idx[0] + k))
            take_v = itemgetter(slice(n + idx[0], n + idx[0] + k))
            take_a = itemgetter(slice(2 * n + idx[0], 2 * n + idx[0] + k))
        else:
            take_d = itemgetter(*idx) if k > 1 else itemgetter(slice(idx[0], idx[0] + 1))
            take_v = (itemgetter(*[n + i for i in idx]) if k > 1
                      else itemgetter(slice(n + idx[0], n + idx[0] + 1)))
            take_a = (itemgetter(*[2 * n + i for i in idx]) if k > 1
                      else itemgetter(slice(2 * n + idx[0], 2 * n + idx[0] + 1)))
        bound = min(bounds)
        force = np.zeros(n)  # reused: the integrator copies it into its own state
        trial_force, trial_force_dva = elem.trial_force, elem.trial_force_dva
        i0 = idx[0]

        def measure(d: np.ndarray) -> np.ndarray:
            trial = take_d(d.tolist())
            t = now[0]
            if not (-bound <= min(trial) and max(trial) <= bound) and \
                    not verdict.check_trial(t, trial, bounds):
                raise _Stop("diverged")
            state = integ.s.tolist()
            q = trial_force(trial, take_v(state), take_a(state), t)
            total = sum(q)
            if total - total != 0.0 and not verdict.check_force(t, q):
                raise _Stop("diverged")
            if k == 1:
                force[i0] = q[0]
            else:
                force[ix] = q
            return force

        def measure_at(dva: tuple[float, ...]) -> Sequence[float]:
            """``measure`` for ``Integrator.stepper``: the same checks, the same bytes."""
            t = now[0]
            if k == 1:
                x = dva[0]
                if not -bound <= x <= bound and not verdict.check_trial(t, dva[:1], bounds):
                    raise _Stop("diverged")
                q = trial_force_dva(dva, t)
                total = q[0]
            else:
                trial = dva[:k]
                if not (-bound <= min(trial) and max(trial) <= bound) and \
                        not verdict.check_trial(t, trial, bounds):
                    raise _Stop("diverged")
                q = trial_force_dva(dva, t)
                total = sum(q)
            if total - total != 0.0 and not verdict.check_force(t, q):
                raise _Stop("diverged")
            return q

        if profile:
            plain_measure, plain_measure_at = measure, measure_at

            def measure(d: np.ndarray) -> np.ndarray:
                t0 = time.perf_counter()
                try:
                    return plain_measure(d)
                finally:
                    timings["session"] += time.perf_counter() - t0

            def measure_at(dva: tuple[float, ...]) -> Sequence[float]:
                t0 = time.perf_counter()
                try:
                    return plain_measure_at(dva)
                finally:
                    timings["session"] += time.perf_counter() - t0

        integ.start(measure)
        ST.append(rt.tick)
        D.append(integ.d.tolist())
        SIG.append(read())
        trips = rt.trip_count
        if trips != trips0:
            note_trips(0.0)
        looked = drive.next_look
        seen = watch.episodes
        commit = elem.commit
        fast = integ.stepper(idx, measure_at)  # None: newmark, its passes the plain way
        if fast is None:
            step_ = integ.step

            def fast() -> list[float]:
                step_(measure)
                return integ.d.tolist()

        add_tick, add_d, add_sig = ST.append, D.append, SIG.append
        note_step = verdict.note_step
        for step in range(1, nsteps + 1):
            now[0] = step * dt
            d_now = fast()[:n]
            add_d(d_now)
            add_tick(rt.tick)
            add_sig(read())
            if not step % _PARK_ROWS:
                park()
            commit()
            note_step(integ.t, take_d(d_now))
            if rt.trip_count != trips:  # a limit detector tripped this step
                trips = rt.trip_count
                note_trips(integ.t)
            if drive.next_look != looked:  # the growth watch took a sample
                looked = drive.next_look
                if watch.episodes != seen:
                    seen = watch.episodes
                    verdict.note_growth(integ.t, watch)
        elem.die()
    except _Stop as exc:
        stopped_by = str(exc)
        step -= 1  # the step in progress did not finish
        if isinstance(exc, _Closed):
            if step < 0:  # before the first state: the model does not fit the port
                refused = f"the station's port refused the model: {exc}"
            else:
                stopped_by = f"the port closed the connection: {exc}"
                verdict.station_stopped(now[0], stopped_by)
    finally:
        wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
        if not conn.closed:
            conn.close("peer closed the connection")
        hub.close()
        recording_error = station.stop_recording() if recorder is not None else None
    if refused:
        raise RehearsalError(refused)
    park()
    st_rows, d_rows, sig_rows = (np.concatenate(rows) for rows in zip(*parked, strict=True))
    done = max(0, step) + 1 if integ is not None and len(st_rows) else 0
    st_rows, d_rows, sig_rows = st_rows[:done], d_rows[:done], sig_rows[:done]
    result = drive.result(rt.tick, wall, stopped_by, None)
    rep = report(rt, clock, result, record, recorder, recording_error)
    if profile:
        timings["session"] -= timings["ticks"]
        timings["integrator"] = wall - timings["session"] - timings["ticks"]
        timings["wall"] = wall
    history = {"time": np.arange(done) * dt, "station_time": st_rows / rate,
               "displacement": d_rows,
               "command": sig_rows[:, :k], "measured": sig_rows[:, k:2 * k],
               "force": sig_rows[:, 2 * k:]}
    late = rclock.stats.late if rclock is not None else 0
    from vcontroller.hybrid.history import make_summary

    summary, lines = make_summary(
        model, history, verdict, names=names, units=units, station=rt.name,
        clock=clock, wall_s=wall, cpu_s=cpu, late_ticks=late, limit_trips=rt.trip_count - trips0,
        ticks_per_step=ticks_per_step, stopped_by=stopped_by, station_report=rep.summary,
        length_factors=[d.length_factor for d in pcfg.dofs],
        force_factors=[d.force_factor for d in pcfg.dofs])
    if log is not None:  # the caller wants the summary among its lines too
        for line in lines:
            log(line)
    return Rehearsal(summary, history, lines, rep.exit_status, names, units, verdict,
                     result, timings)


_GROWTH = re.compile(r'^control channel "(.+)": oscillation growing: .* at t = ([0-9.]+) s')
_TRIP = re.compile(r'^limit [^:]+: (".+" crossed its .+ -> .+) at tick \d+ \(t = ([0-9.]+) s\)')


def rehearse_client(station: Station, command: str | Sequence[str], *, clock: str = "fast",
                    strategy: str = "sleep-spin", record: str | None = None,
                    command_line: str | None = None, stall_s: float | None = 30.0,
                    connect_timeout_s: float | None = 60.0) -> Rehearsal:
    """An external model (``--client COMMAND``, vcontroller.hybrid.client) against the
    station, judged as an in-process rehearsal: the same verdict and summary keys.

    The station loop's growth watch logs a growing oscillation (its line is noted here), a
    trial or force that is not finite or beyond its channel's full scale stops the station
    (``stop_if``), and the client watchdog stops it when a limit acts.  There is no model
    file: J4-J9 are null and the history has no model displacements.

    Raises
    ------
    ClientError
        The command cannot be started, or the station has no hybrid port.
    """
    from vcontroller.api import report
    from vcontroller.hybrid.client import run_client
    from vcontroller.hybrid.history import make_summary

    rt = station.runtime
    ports = [p for p in rt.cfg.ports if p.protocol != "csi"]
    dofs = ports[0].dofs if ports else []
    names = [d.channel for d in dofs]
    verdict = Verdict(names)
    bounds = {}
    for d in dofs:
        lo, hi = rt.full_scale(rt.active_feedback(d.channel))
        bounds[d.channel] = min(abs(lo), abs(hi))
    growth: list[tuple[str, float]] = []
    trips: list[tuple[str, float]] = []
    station_log = rt.log

    def log(line: str) -> None:
        m = _GROWTH.match(line)
        if m:
            growth.append((m[1], float(m[2])))
        m = _TRIP.match(line)
        if m:
            trips.append((m[1], float(m[2])))
        station_log(line)

    verdict.watch_steps([bounds[name] for name in names])
    fed = [0]  # history rows the step watch has seen

    def stop_if(h: dict[str, np.ndarray]) -> str | None:
        cmd, force = h["command"], h["force"]
        if not len(cmd):
            return None
        for i in range(fed[0], len(cmd)):
            verdict.note_step(float(h["time"][i]), cmd[i].tolist())
        fed[0] = len(cmd)
        t = float(h["time"][-1])  # every DOF at once: the verdict zips them with its channels
        if not verdict.check_trial(t, [float(x) for x in np.abs(cmd[-1])],
                                   [bounds[name] for name in names]) or \
                not verdict.check_force(t, [float(x) for x in force[-1]]):
            return verdict.reason
        return None

    recorder = None
    if record:
        recorder = station.start_recording(record, on_full="wait", command_line=command_line)
    trips0 = rt.trip_count
    cpu0 = time.process_time()
    rt.log = log  # the loop's growth watch is made with the station's log (api.run_loop)
    try:
        run = run_client(station, command, clock=clock, strategy=strategy, stall_s=stall_s,
                         connect_timeout_s=connect_timeout_s, stop_if=stop_if,
                         log=station_log)
    finally:
        rt.log = station_log
        recording_error = station.stop_recording() if recorder is not None else None
    cpu = time.process_time() - cpu0
    h = run.history
    k = len(run.dof_names)
    verdict.channels = list(run.dof_names) or names
    for name, t_station in growth:
        if name in verdict.channels and len(h["time"]):
            t_model = float(np.interp(t_station, h["station_time"], h["time"]))
            verdict.unstable(t_model, f'growing oscillation of the tracking error on "{name}"',
                              [name])
    for what, t_station in trips:
        if len(h["time"]):
            t_model = float(np.interp(t_station, h["station_time"], h["time"]))
            verdict.note_trips(t_model, [what], verdict.channels[:1]
                               if len(verdict.channels) == 1 else [])
    if run.cause == "station" and verdict.stable:
        t_end = float(h["time"][-1]) if len(h["time"]) else 0.0
        verdict.station_stopped(t_end, f"the station stopped the test: {run.ended}")
    result = run.result
    rep = report(rt, clock, result, record, recorder, recording_error)
    sig = rt.program.signals
    units = {"model_length": "",
             "station_length": sig[dofs[0].displacement].unit if dofs else "",
             "station_force": sig[dofs[0].force].unit if dofs else ""}
    times = h["time"]
    history = {"time": times, "station_time": h["station_time"],
               "displacement": np.zeros((len(times), 0)), "command": h["command"],
               "measured": h["measured"], "force": h["force"]}
    client = run.summary()
    summary, lines = make_summary(
        None, history, verdict, names=list(run.dof_names), units=units, station=rt.name,
        clock=clock, wall_s=run.wall_s, cpu_s=cpu,
        late_ticks=(result.lateness or {}).get("late_ticks", 0) if result else 0,
        limit_trips=rt.trip_count - trips0, ticks_per_step=None, stopped_by=run.ended,
        station_report=rep.summary, length_factors=run.length_factors or [1.0] * k,
        force_factors=run.force_factors or [1.0] * k, dt=run.dt, client=client)
    lines = [lines[0], *("  " + line for line in run.lines()), *lines[1:]]
    return Rehearsal(summary, history, lines, rep.exit_status, list(run.dof_names), units,
                     verdict, result, timings=dict(run.timings))
