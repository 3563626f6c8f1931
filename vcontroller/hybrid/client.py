"""``--client COMMAND``: an external hybrid model against the station, under a watchdog.

The model (an openseespy or OpenSees Tcl script) runs in its own process and connects to the
station's hybrid port; the station loop runs in this process.  They cannot share a process:
openseespy holds the interpreter while it waits on its socket (wire-protocols.md §5.7), so a
station thread beside it would never run.  And neither side can be trusted to end: a
genericClient whose server stops answering waits forever, or spins at full CPU when the socket
closes (§5.8), and a held station (a limit's "program hold") never answers a client.  So a
watchdog ends one when the other stops:

* the client ends (finishes, exits with an error, crashes): the station loop stops;
* the station stops (a limit trips, an interlock latches, a calculation faults, the duration
  is reached, Ctrl-C): the client's whole process group is killed;
* the client stalls (no message for ``stall_s`` after it connected, while the station owes it
  nothing) or never connects (``connect_timeout_s``): it is killed and the station stops.

``ClientRun.ended`` says which, with the client's stderr tail.  Every reply on the port is
observed (``HybridPort.on_reply``): one row per model step, that is per model time the trials
carry (the last trial at that time and its reply: an implicit step's predictor and iterations
share the step's time and overwrite their row; a commit is no boundary, as OpenSees's Linear
algorithm has its last trial answered only after the commit), in the layout of an in-process
rehearsal's history, so its summary is computed the same way for both.  A row is made by a
reply: a trial nothing asks a reply for (the Linear algorithm's last trial of a step when no
recorder or ``eleResponse`` asks for the element's force) leaves the step's row with the
trial before it.
"""

from __future__ import annotations

import contextlib
import os
import shlex
import signal
import subprocess
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["ClientError", "ClientRun", "StepHistory", "client_command", "run_client"]

TAIL_LINES = 40  # of the client's stderr and stdout, kept for the report
KILL_GRACE_S = 2.0  # SIGTERM, then SIGKILL after this long
WATCH_PERIOD_S = 0.02  # how often the watchdog looks at the client process
INITIAL_ROWS = 4096  # history rows before the first growth (doubling)


class ClientError(ValueError):
    """The client cannot be started (empty command, no such program, no hybrid port)."""


# ----------------------------------------------------------------------------- history
class StepHistory:
    """Per model step of one client: its model time, the station time, and each DOF's
    command, measured displacement and force in the station's units, the columns an
    in-process rehearsal's history has (vcontroller.hybrid.rehearsal).

    Filled by the port's ``on_reply`` in the station loop's thread: preallocated rows that
    double when full, so a step costs a few array stores.

    Parameters
    ----------
    ndof : int
        The DOFs the port maps (a client may use fewer).
    rows : int
        Rows allocated before the first growth.
    """

    def __init__(self, ndof: int, rows: int = INITIAL_ROWS) -> None:
        self.ndof = ndof
        self.buf = np.full((max(1, rows), 2 + 3 * ndof), np.nan)
        self.n = 0
        self.used = 0  # DOFs the client has (its setup may map fewer than the port)
        self.client: Any = None  # the session the rows come from (the first that replied)
        self._trial: Any = None  # the trial the last row answered
        self._timed = False  # whether that trial carried a model time

    def on_reply(self, client: Any, values: list[float]) -> None:
        """The port's ``on_reply``: a data reply to a client.

        Parameters
        ----------
        client : vcontroller.ports.server._Client
            The port's client the reply goes to (its ``last_trial``, DOFs and factors).
        values : list of float
            The displacement signals, then the force signals, of its DOFs (station units).
        """
        trial = client.last_trial
        if trial is self._trial or trial is None or trial.disp is None:
            return  # another query on the same trial (a recorder's getForce): the step's row
        if self.client is None:
            self.client = client
        elif client is not self.client:
            return
        self._trial = trial
        n = len(client.dofs)
        now = client.port.station.time()
        t = trial.time
        buf = self.buf
        if t is not None and self._timed and self.n and buf[self.n - 1, 0] == t:
            row = self.n - 1  # an iteration of the same step: it replaces the row
        else:
            row = self.n
            if row == len(buf):
                buf = self.buf = np.concatenate((buf, np.full_like(buf, np.nan)))
            self.n += 1
        self._timed = t is not None
        k = self.ndof
        m = min(n, k)
        buf[row, 0] = now if t is None else t
        buf[row, 1] = now
        lf = client.length_factors
        for i in range(m):  # the command as the port makes it from the trial
            buf[row, 2 + i] = trial.disp[i] if client.unit else trial.disp[i] * lf[i]
            buf[row, 2 + k + i] = values[i]
            buf[row, 2 + 2 * k + i] = values[n + i]
        if m > self.used:
            self.used = m

    def arrays(self, copy: bool = True) -> dict[str, np.ndarray]:
        """The rows so far, as a rehearsal's history.

        Parameters
        ----------
        copy : bool
            False: views into the buffer, valid until the next reply.

        Returns
        -------
        dict of str to numpy array
            ``time``, ``station_time`` (steps,); ``command``, ``measured``, ``force`` (steps x
            the DOFs the client used).
        """
        b, k, m = self.buf[: self.n], self.ndof, self.used
        out = {"time": b[:, 0], "station_time": b[:, 1], "command": b[:, 2:2 + m],
               "measured": b[:, 2 + k:2 + k + m], "force": b[:, 2 + 2 * k:2 + 2 * k + m]}
        return {key: v.copy() for key, v in out.items()} if copy else out


# ----------------------------------------------------------------------------- the result
@dataclass
class ClientRun:
    """How a ``--client`` run went (``run_client`` makes it).

    Parameters
    ----------
    ended : str
        ``"client finished"``, ``"client exited with status N"``, ``"client crashed (signal
        S)"``, ``"client stalled for X s"``, ``"client never connected within X s"``,
        ``"station stopped: <reason>"`` or ``"timed out after X s"``.
    cause : str
        The same as one word: ``finished``, ``exited``, ``crashed``, ``stalled``,
        ``never-connected``, ``station`` or ``timeout``.
    command : list of str
        The client's argv, ``{port}`` replaced.
    port : int
        The hybrid port the client was given.
    pid : int
        The client's process id (and process group id: it leads its own group).
    returncode : int or None
        The client's exit status (negative: the signal that ended it), after the run.
    connected : bool
        Whether the client ever connected to the port.
    stderr_tail, stdout_tail : str
        The client's last lines of output.
    history : dict of str to numpy array
        Per model step, as an in-process rehearsal's: ``time`` (the model time the trial
        carries; the station time for protocols without one) and ``station_time`` (steps,),
        ``command``, ``measured`` and ``force`` (steps x DOFs, station units, column j for
        ``dof_names[j]``).
    result : RunResult
        The station loop's result (``vcontroller.api.report`` makes ``run``'s summary of it).
    wall_s : float
        Wall time from the client's start to the end of the run.
    dof_names : list of str
        The control channels of the DOFs the client used (the history's columns).
    length_factors, force_factors : list of float
        Station units per client unit of those DOFs (docs/station-file.md's DOF map).
    timings : dict
        Where the wall time went: ``client_cpu_s`` (the client and its children, from the
        kernel's accounting once they are reaped), ``station_cpu_s`` (this process: the
        station loop, its ports and the watchdog), and ``wall_s``; with the fast clock the
        two take turns, so the rest is the transport and the waits between them.
    """

    ended: str
    cause: str
    command: list[str]
    port: int
    pid: int
    returncode: int | None
    connected: bool
    stderr_tail: str
    stdout_tail: str
    history: dict[str, np.ndarray]
    result: Any
    wall_s: float
    dof_names: list[str] = field(default_factory=list)
    length_factors: list[float] = field(default_factory=list)
    force_factors: list[float] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)

    @property
    def client_ok(self) -> bool:
        """The client ran to its end by itself with status 0."""
        return self.cause == "finished"

    def summary(self) -> dict[str, Any]:
        """What happened, for a rehearsal's summary JSON (``client``)."""
        return {"command": shlex.join(self.command), "port": self.port, "ended": self.ended,
                "cause": self.cause, "returncode": self.returncode,
                "connected": self.connected, "steps": len(self.history["time"]),
                "wall_s": round(self.wall_s, 4), "stderr_tail": self.stderr_tail}

    def lines(self, tail: int = 10) -> list[str]:
        """What happened, for people: one line, then the client's last stderr lines when it
        did not finish by itself.

        Parameters
        ----------
        tail : int
            How many of its stderr lines to show at most.

        Returns
        -------
        list of str
            The lines, without line ends.
        """
        out = [f"client {shlex.join(self.command)} (port {self.port}): {self.ended}"]
        if self.cause != "finished" and self.stderr_tail.strip():
            out.append("  its stderr ended with:")
            out += ["    " + line for line in self.stderr_tail.rstrip().splitlines()[-tail:]]
        return out

    @property
    def dt(self) -> float | None:
        """The model's time step as its trials' times show it (the median step; None with
        fewer than two steps): what the benchmark metrics need without a model file."""
        t = self.history["time"]
        return float(np.median(np.diff(t))) if len(t) >= 2 else None


def client_command(command: str | Sequence[str], port: int) -> list[str]:
    """The client's argv: ``command`` split as a shell would (shlex), ``{port}`` replaced.

    Parameters
    ----------
    command : str or sequence of str
        A command line, or an argv used as it is.
    port : int
        The number ``{port}`` stands for.

    Returns
    -------
    list of str
        The argv to start.

    Raises
    ------
    ClientError
        An empty command or one shlex cannot split (an unclosed quote).
    """
    if isinstance(command, str):
        try:
            argv = shlex.split(command)
        except ValueError as exc:
            raise ClientError(f"--client {command!r}: {exc}") from None
    else:
        argv = [str(a) for a in command]
    if not argv:
        raise ClientError("--client needs a command, e.g. 'python model.py --port {port}'")
    return [a.replace("{port}", str(port)) for a in argv]


class _Tail:
    """Drains one pipe of the client in a thread (a full pipe would block it) and keeps the
    last lines."""

    def __init__(self, stream: Any, lines: int = TAIL_LINES) -> None:
        self.lines: deque[str] = deque(maxlen=lines)
        self.thread = threading.Thread(target=self._drain, args=(stream,), daemon=True,
                                       name="client output")
        self.thread.start()

    def _drain(self, stream: Any) -> None:
        with contextlib.suppress(ValueError, OSError):
            for line in iter(stream.readline, ""):
                self.lines.append(line)
        with contextlib.suppress(OSError):
            stream.close()

    def text(self) -> str:
        self.thread.join(5.0)
        return "".join(self.lines)


def _signal_name(num: int) -> str:
    try:
        return signal.Signals(num).name
    except ValueError:
        return str(num)


def _kill_group(proc: subprocess.Popen, grace: float = KILL_GRACE_S) -> None:
    """End the client and every process of its group: SIGTERM, then SIGKILL."""
    pgid = proc.pid  # start_new_session: the client leads its own group
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(pgid, signal.SIGTERM)
    with contextlib.suppress(subprocess.TimeoutExpired):
        proc.wait(grace)
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(pgid, signal.SIGKILL)  # children that outlived it, or a client deaf to TERM
    with contextlib.suppress(subprocess.TimeoutExpired):
        proc.wait(10.0)


class _Watch:
    """What both threads share: the loop thread notes the port's activity and the station's
    state (``poll``, a hub poller), the watchdog thread the client's; the first reason to
    stop wins."""

    def __init__(self, runtime: Any, ports: list[Any], history: StepHistory,
                 stop_if: Callable[[dict[str, np.ndarray]], str | None] | None) -> None:
        self.rt = runtime
        self.ports = ports
        self.history = history
        self.stop_if = stop_if
        self.stop = threading.Event()
        self.lock = threading.Lock()
        self.ended = ""
        self.cause = ""
        self.connected = False
        self.activity = 0  # connections + messages seen on the ports
        self.last_activity = time.monotonic()
        self.trips = runtime.trip_count
        self.faults = len(runtime.faults)
        self._checked_rows = 0
        self.every = 1  # rows between stop_if calls
        self.end_tick: int | None = None  # the fast clock's duration (see run_client)
        self.duration = 0.0

    def end(self, ended: str, cause: str) -> None:
        with self.lock:
            if not self.ended:
                self.ended, self.cause = ended, cause
        self.stop.set()

    def poll(self) -> bool:
        """In the loop thread, every cycle: the station's stop conditions and the activity."""
        rt = self.rt
        if rt.trip_count != self.trips:
            self.trips = rt.trip_count
            tripped = [f'limit "{lim.signal}" {lim.kind} {lim.value:g} -> {lim.action}'
                       for lim in rt.limits() if lim.tripped and lim.action != "indicate"]
            if tripped:
                self.end("station stopped: " + "; ".join(tripped), "station")
        if len(rt.faults) != self.faults:
            self.end(f"station stopped: {rt.faults[self.faults].message}", "station")
        causes = rt.interlocks()
        if causes:
            self.end("station stopped: interlock (" + "; ".join(causes) + ")", "station")
        if self.end_tick is not None and rt.tick >= self.end_tick:
            self.end(f"station stopped: duration {self.duration:g} s reached", "station")
        activity = 0
        waiting = False
        for p in self.ports:
            activity += p.connections
            for c in p.clients.values():
                activity += c.messages
            waiting = waiting or bool(p.waiting)
        if activity != self.activity or waiting:  # a client waiting for the station is not
            self.activity = activity  # stalled: the station owes it a reply
            self.last_activity = time.monotonic()
            if activity:
                self.connected = True
        if self.stop_if is not None and self.history.n >= self._checked_rows + self.every:
            self._checked_rows = self.history.n
            why = self.stop_if(self.history.arrays(copy=False))
            if why:
                self.end(f"station stopped: {why}", "station")
        return False

    def watch(self, proc: subprocess.Popen, t0: float, timeout: float | None,
              stall_s: float | None, connect_timeout_s: float | None) -> None:
        """In the watchdog thread: the client's exit, stall, connection and the time budget."""
        while not self.stop.is_set():
            rc = proc.poll()
            if rc is not None:
                if rc == 0:
                    self.end("client finished", "finished")
                elif rc > 0:
                    self.end(f"client exited with status {rc}", "exited")
                else:
                    self.end(f"client crashed (signal {_signal_name(-rc)})", "crashed")
                return
            now = time.monotonic()
            if timeout is not None and now - t0 > timeout:
                self.end(f"timed out after {timeout:g} s", "timeout")
            elif not self.connected:
                if connect_timeout_s is not None and now - t0 > connect_timeout_s:
                    self.end(f"client never connected within {connect_timeout_s:g} s",
                             "never-connected")
            elif stall_s is not None and now - self.last_activity > stall_s:
                self.end(f"client stalled for {now - self.last_activity:.1f} s", "stalled")
            self.stop.wait(WATCH_PERIOD_S)


# ----------------------------------------------------------------------------- the run
def run_client(
    station: Any,
    command: str | Sequence[str],
    *,
    clock: str = "fast",
    port: int = 0,
    bind: str = "127.0.0.1",
    duration: float | None = None,
    timeout: float | None = None,
    stall_s: float | None = 30.0,
    connect_timeout_s: float | None = 60.0,
    stop_if: Callable[[dict[str, np.ndarray]], str | None] | None = None,
    stop_if_every: int = 16,
    cwd: str | Path | None = None,
    env: Mapping[str, str] | None = None,
    strategy: str = "sleep-spin",
    log: Callable[[str], None] | None = None,
) -> ClientRun:
    """Serve the station's hybrid port to an external model started from ``command``.

    The station's first hybrid port is opened on ``port`` (0: a free one), then the client is
    started in its own process group with ``{port}`` in its arguments replaced by the port
    number and ``VCONTROLLER_PORT`` / ``VCONTROLLER_HOST`` in its environment.  The station
    loop runs in this thread (Ctrl-C and SIGTERM end it cleanly), a watchdog thread watches
    the client; when either stops, the other is ended (module docstring).  The ports are
    closed on return.

    Parameters
    ----------
    station : vcontroller.Station
        A built station, not being served, with its start-up hydraulics requested.
    command : str or sequence of str
        The client's command line (split with shlex) or argv.
    clock : str
        ``"fast"`` (simulated time advances as the client asks) or ``"realtime"``.
    port : int
        The hybrid port's number (0: any free port).
    bind : str
        The address the ports bind to.
    duration : float, optional
        Simulated seconds after which the station stops (None: as long as the client runs);
        with the fast clock, the seconds the client's steps take (time does not run freely
        while the client starts up).
    timeout : float, optional
        Wall seconds after which both are ended (None: no limit).
    stall_s : float, optional
        A connected client that sends nothing this long, while the station owes it no reply,
        has stalled (None: never).
    connect_timeout_s : float, optional
        A client that has not connected this long after its start never will (None: wait).
    stop_if : callable, optional
        Called in the loop with the history so far (views into it) every ``stop_if_every``
        model steps; a non-empty string stops the station with that reason (an online
        stability verdict: ``ended`` is then ``"station stopped: <it>"``).
    stop_if_every : int
        Model steps between ``stop_if`` calls (counted in steps, so a run stops at the
        same step however fast the machine).
    cwd : str or Path, optional
        The client's working folder (default: this process's).
    env : mapping, optional
        Extra environment variables for the client.
    strategy : str
        How the real-time clock waits for a deadline.
    log : callable, optional
        Called with the watchdog's lines (default: the station's log).

    Returns
    -------
    ClientRun
        ``ended`` says what happened; ``history`` per model step; ``result`` the station loop's.

    Raises
    ------
    ClientError
        The command is empty, cannot be started, or the station has no hybrid port.
    StationConfigError
        The ports cannot be opened (e.g. the port is in use).
    StationError
        The station is being served already.
    """
    from vcontroller.ports.server import HybridPort

    rt = station.runtime
    say = log if log is not None else rt.log
    server = station.serve(port=port, protocol=None, clock=clock, bind=bind, background=False,
                           strategy=strategy)
    proc: subprocess.Popen | None = None
    try:
        opened = list(getattr(server, "_opened", ()))  # api.Server's ports, in [[ports]] order
        hybrid = [p for p in opened if isinstance(p, HybridPort)]
        if not hybrid:
            raise ClientError(f"{rt.cfg.path}: no hybrid [[ports]] entry for a client to "
                              "connect to (a genericclient, shadowsite or generictcp port)")
        first = hybrid[0]
        history = StepHistory(len(first.cfg.dofs))
        first.on_reply = history.on_reply
        argv = client_command(command, first.port)
        child_env = {**os.environ, **(env or {}), "VCONTROLLER_PORT": str(first.port),
                     "VCONTROLLER_HOST": bind}
        watch = _Watch(rt, hybrid, history, stop_if)
        watch.every = max(1, int(stop_if_every))
        loop_duration = duration
        if duration is not None and clock == "fast":
            # the fast clock runs freely while no client is connected (docs/hybrid.md), which
            # would spend the duration before the client has started: count only the ticks
            # the client asks for
            watch.end_tick = rt.tick + round(duration * rt.system_rate)
            watch.duration = duration
            loop_duration = None
        hub = server._hub  # api.Server's hub: the watch looks at the ports every cycle
        hub.pollers.append(watch.poll)
        t0 = time.monotonic()
        cpu0 = time.process_time()
        children0 = _children_cpu()
        try:
            proc = subprocess.Popen(argv, cwd=cwd, env=child_env, stdin=subprocess.DEVNULL,
                                    stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                    errors="replace", start_new_session=True)
        except OSError as exc:
            raise ClientError(f"cannot start the client {shlex.join(argv)}: "
                              f"{exc.strerror or exc}") from None
        say(f"client started (pid {proc.pid}): {shlex.join(argv)}; port {first.port}")
        out_tail, err_tail = _Tail(proc.stdout), _Tail(proc.stderr)
        watcher = threading.Thread(target=watch.watch, name="client watchdog", daemon=True,
                                   args=(proc, t0, timeout, stall_s, connect_timeout_s))
        watcher.start()
        result = None
        try:
            result = station.run_loop(clock, loop_duration, strategy=strategy, server=server,
                                      stop=watch.stop)
        finally:
            reason = result.stopped_by if result is not None else "an error in the station loop"
            if reason != "stop":  # the loop ended by itself: duration, Ctrl-C, SIGTERM
                watch.end(f"station stopped: {_loop_reason(reason, duration)}", "station")
            watch.stop.set()
            watcher.join(5.0)
            running = proc.poll() is None
            _kill_group(proc)
            say(f"watchdog: {watch.ended}" + (f"; the client (pid {proc.pid}) and its process "
                                              "group were ended" if running else ""))
        wall = time.monotonic() - t0
        timings = {"wall_s": wall, "client_cpu_s": _children_cpu() - children0,
                   "station_cpu_s": time.process_time() - cpu0}
        dofs = first.cfg.dofs[: history.used]
        return ClientRun(
            ended=watch.ended, cause=watch.cause, command=argv, port=first.port, pid=proc.pid,
            returncode=proc.returncode, connected=watch.connected,
            stderr_tail=err_tail.text(), stdout_tail=out_tail.text(),
            history=history.arrays(), result=result, wall_s=wall, timings=timings,
            dof_names=[d.channel for d in dofs], length_factors=[d.length_factor for d in dofs],
            force_factors=[d.force_factor for d in dofs])
    finally:
        if proc is not None and proc.poll() is None:
            _kill_group(proc)
        server.stop()


def _children_cpu() -> float:
    """User + system CPU seconds of this process's reaped children so far."""
    import resource

    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def _loop_reason(stopped_by: str, duration: float | None) -> str:
    if stopped_by == "duration" and duration is not None:
        return f"duration {duration:g} s reached"
    return stopped_by
