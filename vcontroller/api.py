"""``vcontroller.Station``: one door to a virtual station from Python (notebooks, tests, sweeps).

Everything ``vcontroller run`` does, as calls: build a station from a file, a TOML string or a
dict; run ticks; read signals; drive it as the console does (HSM, interlock reset, program
state, control mode, gains, setpoints, ramps, limits, offsets); record to HDF5; and serve its
hybrid ports and console from a background thread.  docs/python-api.md shows each with a
runnable snippet.

``vcontroller run`` is a user of this module: it builds a ``Station``, opens its ports and
console with ``serve(background=False)``, records with ``start_recording``, runs
``run_loop`` in its own (main) thread and prints ``report``'s summary.

The station runs in the caller's process.  ``serve()`` runs the loop in a thread, which suits
the fast clock (simulated time advances only as clients demand).  A real-time loop competes
for the interpreter with the caller, so a rehearsal that must keep the system rate belongs in
its own process, as ``vcontroller run --clock realtime`` does.  An openseespy client holds the
interpreter while it waits on its socket, so it must run in another process than the station.

Errors raise ``StationConfigError`` / ``StationBuildError`` whose ``str()`` is the text the
CLI prints, and ``StationError`` for a request the station refuses; never ``SystemExit``.
"""

from __future__ import annotations

import contextlib
import copy
import json
import math
import shlex
import sys
import threading
import time as _time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from vcontroller.loop.exit_status import (
    EXIT_ERROR,
    EXIT_OK,
    EXIT_RECORDING_LOST,
    EXIT_STATION_FAULT,
)
from vcontroller.station import layout as L
from vcontroller.station.build import StationBuildError, build_station
from vcontroller.station.config import PROTOCOLS, StationConfig, StationConfigError
from vcontroller.station.control import ChannelInfo, LimitInfo, StationError
from vcontroller.station.loading import config_from_text, toml_text
from vcontroller.station.runtime import StationRuntime

__all__ = ["EXIT_ERROR", "EXIT_OK", "EXIT_RECORDING_LOST", "EXIT_STATION_FAULT", "RunReport",
           "Server", "Station", "StationBuildError", "StationConfigError", "StationError",
           "report"]

IDLE_WAIT_S = 0.02  # how long the background fast loop waits for clients per turn



class _Gate:
    """The lock between the caller's thread and the background loop, with turns.

    A plain lock is not fair: the loop would take it back at once, turn after turn.  Callers
    say they are waiting, and the loop steps aside for them between its turns.
    """

    def __init__(self) -> None:
        self.lock = threading.RLock()
        self.waiting = 0

    def __enter__(self) -> None:
        self.waiting += 1
        self.lock.acquire()
        self.waiting -= 1

    def __exit__(self, *exc: object) -> None:
        self.lock.release()

    def step_aside(self) -> None:
        """Called by the loop without the lock: let a waiting caller in."""
        while self.waiting > 0:
            _time.sleep(0.0005)

    def turn(self) -> _Turn:
        """The loop's side: the lock for one turn, then a step aside for waiting callers."""
        return _Turn(self)


class _Turn:
    """One turn of the background loop under the gate (loop/runner.py's ``turn``)."""

    __slots__ = ("gate",)

    def __init__(self, gate: _Gate) -> None:
        self.gate = gate

    def __enter__(self) -> None:
        self.gate.lock.acquire()

    def __exit__(self, *exc: object) -> None:
        self.gate.lock.release()
        self.gate.step_aside()


# ----------------------------------------------------------------------------- loading
def build_error_text(exc: StationBuildError) -> str:
    """The text ``vcontroller run`` prints for a station that does not build.

    Parameters
    ----------
    exc : StationBuildError
        As ``build_station`` raised it.

    Returns
    -------
    str
        The scripts' diagnostics, then the station's problems, one per line.
    """
    lines = [exc.rendered] if exc.rendered else []
    lines += [p for p in exc.problems if not p.endswith("has errors")]
    return "\n".join(lines)


def _sets(overrides: Sequence[str] | str, seed: int | None) -> list[str]:
    """--set overrides (one string is one override) plus the seed's."""
    sets = [overrides] if isinstance(overrides, str) else list(overrides)
    return sets + ([f"station.seed={seed}"] if seed is not None else [])


# ----------------------------------------------------------------------------- the station
class Station:
    """A virtual station in this process: build it, run ticks, drive it, record, serve.

    Make one with ``Station.from_file``, ``Station.from_toml`` or ``Station.from_dict``.  The
    station's start-up hydraulics state (``hydraulics.startup``) is requested at once; the
    pressure rises as ticks run.

    Parameters
    ----------
    cfg : StationConfig
        A validated station (``vcontroller.station.config.load_station``).
    log : callable, optional
        Called with each station log line (default: written to stderr, as the CLI does).
    overrides : sequence of str
        The ``"KEY=VALUE"`` overrides ``cfg`` was loaded with (a recording's provenance).
    startup : bool
        Request the start-up hydraulics state now (False: call ``startup()`` later, as
        ``vcontroller run`` does once its ports and recording are open).

    Raises
    ------
    StationBuildError
        The station does not build; ``str()`` is the CLI's report.
    """

    def __init__(self, cfg: StationConfig, log: Callable[[str], None] | None = None, *,
                 overrides: Sequence[str] = (), startup: bool = True):
        try:
            program = build_station(cfg)
        except StationBuildError as exc:
            err = StationBuildError(exc.problems, exc.rendered, exc.bags)
            err.args = (build_error_text(exc),)
            raise err from None
        self.diagnostics = "\n".join(b.render() for b in program.bags if b.items)
        self.runtime = StationRuntime(program, log=log)
        self.overrides = list(overrides)
        self._lock = _Gate()  # held by the background loop while it works
        self._server: Server | None = None
        self._recorder: Any = None
        if startup:
            self.runtime.start()

    def startup(self) -> None:
        """Request the station's start-up hydraulics state (``hydraulics.startup``)."""
        with self._lock:
            self.runtime.start()

    # ----- constructors
    @classmethod
    def from_file(cls, path: str | Path, overrides: Sequence[str] | str = (),
                  seed: int | None = None, log: Callable[[str], None] | None = None, *,
                  startup: bool = True) -> Station:
        """A station from its TOML file.

        Parameters
        ----------
        path : str or Path
            The station file; scripts and profiles are found relative to it.
        overrides : sequence of str or str
            ``"KEY=VALUE"`` changes by dotted path, as ``vcontroller run --set``.
        seed : int, optional
            Noise seed (overrides ``station.seed``), as ``--seed``.
        log : callable, optional
            Called with each station log line (default: stderr).
        startup : bool
            Request the start-up hydraulics state now (False: ``startup()`` does it later).

        Returns
        -------
        Station
            The built station at tick 0.
        """
        from vcontroller.station.config import load_station

        sets = _sets(overrides, seed)
        return cls(load_station(path, sets), log=log, overrides=sets, startup=startup)

    @classmethod
    def from_toml(cls, text: str, base_dir: str | Path = ".",
                  overrides: Sequence[str] | str = (), seed: int | None = None,
                  log: Callable[[str], None] | None = None) -> Station:
        """A station from TOML text.

        Parameters
        ----------
        text : str
            The station file's text.
        base_dir : str or Path
            Where relative script and profile paths start (the station file's folder).
        overrides : sequence of str or str
            ``"KEY=VALUE"`` changes by dotted path, as ``vcontroller run --set``.
        seed : int, optional
            Noise seed (overrides ``station.seed``).
        log : callable, optional
            Called with each station log line (default: stderr).

        Returns
        -------
        Station
            The built station at tick 0; messages name the file ``BASE_DIR/<string>``.
        """
        sets = _sets(overrides, seed)
        return cls(config_from_text(text, Path(base_dir) / "<string>", sets), log=log,
                   overrides=sets)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], base_dir: str | Path = ".",
                  overrides: Sequence[str] | str = (), seed: int | None = None,
                  log: Callable[[str], None] | None = None) -> Station:
        """A station from a dict shaped like the parsed station file.

        Parameters
        ----------
        d : mapping
            Tables and values as ``tomllib.load`` would give them (it is not modified).
        base_dir : str or Path
            Where relative script and profile paths start.
        overrides : sequence of str or str
            ``"KEY=VALUE"`` changes by dotted path, as ``vcontroller run --set``.
        seed : int, optional
            Noise seed (overrides ``station.seed``).
        log : callable, optional
            Called with each station log line (default: stderr).

        Returns
        -------
        Station
            The built station at tick 0.  It is built from ``toml_text(d)``, so line numbers
            in messages refer to that text (``Station.toml`` returns it).
        """
        text = toml_text(copy.deepcopy(dict(d)))
        sets = _sets(overrides, seed)
        return cls(config_from_text(text, Path(base_dir) / "<dict>", sets), log=log,
                   overrides=sets)

    # ----- what it is
    @property
    def name(self) -> str:
        """The station's name (``station.name``)."""
        return self.runtime.name

    @property
    def system_rate(self) -> int:
        """Ticks per second."""
        return self.runtime.system_rate

    @property
    def tick(self) -> int:
        """Ticks run so far."""
        return self.runtime.tick

    @property
    def time(self) -> float:
        """Station time in s (simulated time: ticks / system rate)."""
        return self.runtime.time()

    @property
    def toml(self) -> str:
        """The station file's text the station was built from (with no overrides applied)."""
        return self.runtime.cfg.text

    @property
    def source(self) -> str:
        """The generated tick function (as ``vcontroller check --dump-source`` prints it)."""
        return self.runtime.program.source

    @property
    def signals(self) -> list[str]:
        """Names of the station's signals, in state order."""
        return [s.name for s in self.runtime.signals()]

    @property
    def faults(self) -> list[str]:
        """Messages of the calculation faults so far (``file:line:col: run-time fault: ...``)."""
        return [f.message for f in self.runtime.faults]

    # ----- running
    def run(self, ticks: int | None = None, seconds: float | None = None) -> int:
        """Run ticks now, in this thread (give ``ticks`` or ``seconds``, not both).

        Parameters
        ----------
        ticks : int, optional
            How many ticks to run.
        seconds : float, optional
            Station time to run, rounded to whole ticks.

        Returns
        -------
        int
            The tick count after the run.

        Raises
        ------
        StationError
            Neither or both given, a negative amount, or the station is being served.
        """
        if (ticks is None) == (seconds is None):
            raise StationError("give ticks or seconds to run")
        if seconds is not None:
            if not (math.isfinite(seconds) and seconds >= 0):
                raise StationError(f"cannot run {seconds} s")
            n = round(float(seconds) * self.system_rate)
        else:
            n = int(ticks)  # type: ignore[arg-type]
        if n < 0:
            raise StationError(f"cannot run {n} ticks")
        if self._server is not None:
            raise StationError("the station is being served (its loop runs in the background); "
                               "stop the server first")
        with self._lock:
            self.runtime.run(int(n))
            return self.runtime.tick

    def settle(self, max_seconds: float = 3600.0) -> int:
        """Run the ticks what was asked needs: ramps, setpoint changes, hydraulics.

        Parameters
        ----------
        max_seconds : float
            Station time after which to give up (a ramp that holds never finishes).

        Returns
        -------
        int
            Ticks run.
        """
        start = self.tick
        end = start + round(max_seconds * self.system_rate)
        while self.tick < end:
            with self._lock:
                need = self.runtime.pending_ticks()
            if not need:
                break
            self.run(min(need, end - self.tick))
        return self.tick - start

    # ----- signals
    def value(self, name: str) -> float:
        """The signal's value now (NaN while INVALID).

        Parameters
        ----------
        name : str
            A signal name, e.g. ``"DOF 1 Force"``.

        Returns
        -------
        float
            Its value in the signal's unit.
        """
        with self._lock:
            return self.runtime.value(name)

    def read(self, names: Sequence[str]) -> list[float]:
        """Several signals read at the same tick.

        Parameters
        ----------
        names : sequence of str
            Signal names.

        Returns
        -------
        list of float
            Their values, in the order asked.
        """
        with self._lock:
            return self.runtime.read(list(names))

    def signal_status(self, name: str) -> str:
        """``"ok"``, ``"invalid"``, ``"saturated"`` or ``"out of range"``, as the console shows.

        Parameters
        ----------
        name : str
            A signal name.

        Returns
        -------
        str
            The signal's status.
        """
        with self._lock:
            return self.runtime.signal_status(name)

    # ----- commands
    def ramp(self, targets: Mapping[str, float], ramp_time: float) -> int:
        """Ramp each control channel's command to its target (at least one tick).

        Parameters
        ----------
        targets : mapping of str to float
            Control channel name -> command target.
        ramp_time : float
            Seconds the ramp takes.

        Returns
        -------
        int
            The ramp's id (``ramp_done(id)``); run ticks (``run``, ``settle``) to move.
        """
        with self._lock:
            return self.runtime.ramp(dict(targets), float(ramp_time))

    def ramp_done(self, ramp_id: int) -> bool:
        """Whether the ramp reached its targets.

        Parameters
        ----------
        ramp_id : int
            What ``ramp`` returned.

        Returns
        -------
        bool
            True once every channel of that ramp arrived.
        """
        with self._lock:
            return self.runtime.ramp_done(ramp_id)

    def set_setpoint(self, channel: str, value: float, ramp_time: float = 0.0) -> None:
        """Set a control channel's setpoint (rate-limited over ``ramp_time``), as the console.

        Parameters
        ----------
        channel : str
            Control channel name.
        value : float
            The new setpoint.
        ramp_time : float
            Seconds to get there (0: next tick).
        """
        with self._lock:
            self.runtime.set_setpoint(channel, float(value), float(ramp_time))

    # ----- control
    @property
    def hsm_state(self) -> str:
        """Hydraulics reached: ``"off"``, ``"low"`` or ``"high"``."""
        with self._lock:
            return self.runtime.hsm_state()

    def hsm(self, state: str) -> None:
        """Request hydraulic pressure (``off``, ``low``, ``high``); it rises as ticks run.

        Parameters
        ----------
        state : str
            ``"off"``, ``"low"`` or ``"high"``.

        Raises
        ------
        StationError
            The station is interlocked or a feedback is INVALID (the 793's messages).
        """
        with self._lock:
            self.runtime.request_hsm(state)

    @property
    def interlocks(self) -> list[str]:
        """Why the interlock is latched (empty when it is not)."""
        with self._lock:
            return self.runtime.interlocks()

    def reset(self) -> list[str]:
        """Interlock Reset: restart stopped calculations, clear latches whose cause is gone.

        Returns
        -------
        list of str
            The limits still beyond their bounds (empty when everything cleared).
        """
        with self._lock:
            return self.runtime.reset_interlocks()

    @property
    def program_state(self) -> str:
        """``"run"``, ``"hold"`` or ``"stop"``."""
        with self._lock:
            return self.runtime.program_state()

    def set_program_state(self, state: str) -> None:
        """Run, hold or stop the command generators, as the console's run/hold/stop.

        Parameters
        ----------
        state : str
            ``"run"``, ``"hold"`` or ``"stop"``.
        """
        with self._lock:
            self.runtime.set_program_state(state)

    def channels(self) -> list[ChannelInfo]:
        """Each control channel with its control modes and the active one.

        Returns
        -------
        list of ChannelInfo
            ``name``, ``modes`` (name and feedback each) and ``active_mode``.
        """
        with self._lock:
            return list(self.runtime.channels())

    def control_mode(self, channel: str) -> str:
        """The active control mode of a channel.

        Parameters
        ----------
        channel : str
            Control channel name.

        Returns
        -------
        str
            The mode's name.
        """
        with self._lock:
            self.runtime.active_feedback(channel)  # raises with the list of channels
            return next(c.active_mode for c in self.runtime.channels() if c.name == channel)

    def set_control_mode(self, channel: str, mode: str) -> None:
        """Switch a channel's control mode (bumpless: it commands what it now measures).

        Parameters
        ----------
        channel : str
            Control channel name.
        mode : str
            One of the channel's control modes.
        """
        with self._lock:
            self.runtime.set_control_mode(channel, mode)

    def gains(self, channel: str) -> dict[str, float]:
        """The active mode's PIDF gains.

        Parameters
        ----------
        channel : str
            Control channel name.

        Returns
        -------
        dict
            ``{"P": ..., "I": ..., "D": ..., "F": ...}``.
        """
        with self._lock:
            rt = self.runtime
            rt.active_feedback(channel)  # raises with the list of channels
            prefix = next(c.prefix for c in rt.program.channels if c.cfg.name == channel)
            return {k: float(rt.get(prefix + k)) for k in (L.CH_P, L.CH_I, L.CH_D, L.CH_F)}

    def set_gains(self, channel: str, **gains: float) -> None:
        """Change the active mode's gains (any of ``P``, ``I``, ``D``, ``F``).

        Parameters
        ----------
        channel : str
            Control channel name.
        **gains : float
            The gains to change, e.g. ``P=2.0``.
        """
        with self._lock:
            self.runtime.set_gains(channel, **gains)

    def limits(self) -> list[LimitInfo]:
        """Every limit detector: signal, kind, value, action, enabled, tripped.

        Returns
        -------
        list of LimitInfo
            One entry per upper or lower limit.
        """
        with self._lock:
            return list(self.runtime.limits())

    def set_limit(self, signal: str, kind: str, value: float,
                  enabled: bool | None = None) -> None:
        """Move a limit detector (and switch it on or off), as the console's ``limit``.

        Parameters
        ----------
        signal : str
            The signal the detector watches.
        kind : str
            ``"upper"`` or ``"lower"``.
        value : float
            The new limit.
        enabled : bool, optional
            Switch the detector on or off (unchanged when None).
        """
        with self._lock:
            self.runtime.set_limit(signal, kind, float(value), enabled=enabled)

    def auto_offset(self, signal: str) -> float:
        """Auto Offset a conditioned sensor signal (zero its reading).

        Parameters
        ----------
        signal : str
            A ``[[sensors]]`` signal.

        Returns
        -------
        float
            The new offset.
        """
        with self._lock:
            return self.runtime.auto_offset(signal)

    def set_offset(self, signal: str, offset: float) -> None:
        """Set a conditioned sensor signal's offset.

        Parameters
        ----------
        signal : str
            A ``[[sensors]]`` signal.
        offset : float
            The offset, within half the full scale.
        """
        with self._lock:
            self.runtime.set_offset(signal, float(offset))

    def status(self) -> str:
        """The one-line status ``vcontroller run`` shows (time, HSM, program, channels).

        Returns
        -------
        str
            The status line.
        """
        with self._lock:
            return self.runtime.status_line()

    # ----- recording
    def start_recording(self, path: str | Path, *, on_full: str | None = None,
                        command_line: str | None = None) -> Any:
        """Start recording the station's recorded signals to an HDF5 file.

        The file is written by a separate writer process (record/recorder.py); its attributes
        hold the provenance ``vcontroller run --record`` stores (the station as it ran after
        every override, the overrides, the seed, the version, the command line; see
        ``vcontroller.record.provenance``).  ``stop_recording`` finishes it.

        Parameters
        ----------
        path : str or Path
            The HDF5 file (overwritten).
        on_full : str, optional
            When the writer falls behind: ``"wait"`` (every row kept) or ``"drop"`` (drop a
            block, counted; the real-time clock never waits for a disk).  Default: ``"drop"``
            while served with the real-time clock, else ``"wait"``.
        command_line : str, optional
            The command line stored as provenance (default: ``"python API: "`` and this
            process's ``sys.argv``).

        Returns
        -------
        Recorder
            ``rows_written``, ``dropped_rows``, ``error``.

        Raises
        ------
        StationError
            Already recording, or the file or its writer cannot be set up (the CLI's message).
        """
        if on_full is None:
            served = self._server
            on_full = "drop" if served is not None and served.clock == "realtime" else "wait"
        if command_line is None:
            command_line = "python API: " + shlex.join(sys.argv)
        with self._lock:
            if self.runtime.recording is not None:
                raise StationError("the station is already recording")
            try:
                recorder = start_recording(self.runtime, str(path), on_full=on_full,
                                           overrides=self.overrides,
                                           command_line=command_line)
            except Exception as exc:  # the CLI's message; the station stays as it was
                self._detach_recording()
                raise StationError(f"cannot record to {path}: {exc}") from exc
            self._recorder = recorder
            return recorder

    def _detach_recording(self) -> None:
        rt = self.runtime
        if rt.recording is not None:
            rt.recording.flush()
        rt.recording = None
        rt.set(L.RECORDING, False)

    def stop_recording(self) -> str | None:
        """Write the last rows and finish the recording started by ``start_recording``.

        Returns
        -------
        str or None
            Why the recording was lost (its writer died; the file keeps the rows written
            before), or None when it went well or nothing was recording.
        """
        from vcontroller.record.recorder import RecorderError

        with self._lock:
            recorder, self._recorder = self._recorder, None
            self._detach_recording()
        if recorder is None:
            return None
        try:
            recorder.close()
        except RecorderError as exc:
            return str(exc)
        return recorder.error

    @contextlib.contextmanager
    def record(self, path: str | Path, *, on_full: str | None = None,
               command_line: str | None = None) -> Iterator[Any]:
        """Record the station's recorded signals to an HDF5 file while the block runs.

        ``start_recording`` on entering, and the file closed on leaving the block; read it
        with ``vcontroller.record.read_recording`` (``.provenance`` says how it was made).
        By default every row is kept (the station waits for the writer, as ``vcontroller run
        --clock fast`` does).

        Parameters
        ----------
        path : str or Path
            The HDF5 file (overwritten).
        on_full : str, optional
            ``"wait"`` or ``"drop"``, as for ``start_recording``.
        command_line : str, optional
            The command line stored as provenance, as for ``start_recording``.

        Returns
        -------
        contextlib.AbstractContextManager
            Yields the ``Recorder`` (``rows_written``, ``dropped_rows``).

        Raises
        ------
        RecorderError
            On leaving the block: the writer failed (the file keeps what it wrote).
        """
        recorder = self.start_recording(path, on_full=on_full, command_line=command_line)
        try:
            yield recorder
        finally:
            with self._lock:
                if self._recorder is recorder:
                    self._recorder = None
                    self._detach_recording()
            recorder.close()

    # ----- serving
    def serve(self, port: int | None = 0, protocol: str | None = "genericclient",
              clock: str = "fast", console: str | None = None, udp: bool = False,
              bind: str | None = None, ports: bool = True, *,
              background: bool = True, strategy: str = "sleep") -> Server:
        """Open the station's hybrid port (and console) and run its loop in the background.

        Use it as a context manager: leaving the block (or ``server.stop()``) stops the loop
        and closes the ports.  With the fast clock, simulated time advances only as clients
        demand (a trial's ramp runs at once, then the reply goes out).

        Parameters
        ----------
        port : int or None
            The first ``[[ports]]`` entry's port number (0: any free port, see
            ``server.port``; None: as the station file says).
        protocol : str or None
            The first ``[[ports]]`` entry's protocol (``genericclient``, ``shadowsite``,
            ``generictcp``, ``csi``; None: as the station file says).
        clock : str
            ``"fast"`` (simulated time) or ``"realtime"`` (paced by the wall clock in a
            thread; for rehearsals that must keep the rate use ``vcontroller run``).
        console : str, optional
            Also serve the console: ``"tcp:PORT"`` (``"tcp:0"``: any free port, see
            ``server.console_port``) or ``"pty"``.
        udp : bool
            Put a genericclient port on UDP.
        bind : str, optional
            Address the ports and console bind to (default: the station file's, 127.0.0.1).
        ports : bool
            Serve the station's ``[[ports]]`` (False: the console only).
        background : bool
            Run the loop in a background thread now (False: the ports are open and
            ``server.run(duration)`` runs the loop in the calling thread, as ``vcontroller
            run`` does; close them with ``stop()``).
        strategy : str
            How the real-time clock waits for a deadline (``sleep``, ``sleep-spin``, ``spin``;
            a background loop should sleep, so the caller's thread keeps running).

        Returns
        -------
        Server
            ``port``, ``ports``, ``console_port``, ``console_pty``, ``stop()``; after
            ``stop()``, ``result`` and ``summary`` (ticks, stopped_by, faults, exit_status).

        Raises
        ------
        StationConfigError
            Nothing to serve, an unknown protocol, or a port that cannot be opened.
        """
        if self._server is not None:
            raise StationError("the station is already being served")
        if clock not in ("fast", "realtime"):
            raise StationConfigError([f'clock must be "fast" or "realtime", not "{clock}"'])
        if protocol is not None and protocol not in PROTOCOLS:
            raise StationConfigError([f'unknown protocol "{protocol}" (protocols: '
                                      f"{', '.join(PROTOCOLS)})"])
        cfg = self.runtime.cfg
        port_cfgs = list(cfg.ports) if ports else []
        if port_cfgs:
            first = port_cfgs[0]
            changes: dict[str, Any] = {}
            if port is not None:
                changes["port"] = int(port)
            if protocol is not None:
                changes["protocol"] = protocol
            if udp:
                changes["udp"] = True
            if bind is not None:
                changes["bind"] = bind
            port_cfgs[0] = replace(first, **changes)
            if udp and port_cfgs[0].protocol != "genericclient":
                raise StationConfigError([f"{cfg.path}: UDP is for genericclient ports only"])
        if not port_cfgs and console is None:
            raise StationConfigError([f"{cfg.path}: nothing to serve: the station has no "
                                      "[[ports]] entry and no console was asked for"])
        server = Server(self, port_cfgs, clock, console,
                        bind if bind is not None else cfg.console.bind, strategy)
        self._server = server
        try:
            server._open()
            if background:
                server._start()
        except BaseException:
            server._close()
            self._server = None
            raise
        return server

    def run_loop(self, clock: str = "fast", duration: float | None = None, *,
                 strategy: str = "sleep-spin", server: Server | None = None,
                 status: Any = None, stop: threading.Event | None = None,
                 turn: Any = None, until_done: bool = False) -> Any:
        """Run the station loop (loop/runner.py) in this thread, as ``vcontroller run`` does.

        The growth watch (vcontroller.loop.watch) looks at the control channels between
        ticks; latched interlocks and stopping limits are noted for the result.

        Parameters
        ----------
        clock : str
            ``"fast"`` or ``"realtime"``.
        duration : float, optional
            Simulated seconds to run (None: until Ctrl-C, SIGTERM or ``stop``).
        strategy : str
            How the real-time clock waits for a deadline.
        server : Server, optional
            Service its ports and console between ticks (``serve(background=False)``).
        status : StatusLine, optional
            A live status line (loop/runner.py).
        stop : threading.Event, optional
            Set from another thread to end the loop at its next turn.
        turn : context manager, optional
            Entered around each turn of the loop (a lock shared with other threads).
        until_done : bool
            End the loop once a hybrid or CSI client has connected and the last one has
            left (needs ``server``), as ``vcontroller run --until-done``.

        Returns
        -------
        RunResult
            Ticks, wall and simulated time, what stopped it, faults, interlocks, stopping
            limits, growing oscillations (``report`` makes the CLI's summary of it).
        """
        from vcontroller.loop.runner import run_fast, run_realtime
        from vcontroller.loop.watch import GrowthWatch

        rt = self.runtime
        hub = server._hub if server is not None else None
        services = [hub] if hub is not None else []
        with self._lock:
            watch = GrowthWatch(rt, rt.log)
        if clock == "fast":
            return run_fast(rt, duration, services, status=status, idle_timeout=(
                IDLE_WAIT_S if stop is not None else 0.05),
                clients=server.clients if server is not None else None, watch=watch,
                stop=stop, turn=turn, until_done=until_done,
                engaged=server.engaged if server is not None else None)
        return run_realtime(rt, duration, strategy, services, status=status, watch=watch,
                            stop=stop, turn=turn, until_done=until_done,
                            clients=server.clients if server is not None else None,
                            engaged=server.engaged if server is not None else None)

    def __repr__(self) -> str:
        return f"<Station {self.name!r} at t={self.time:.6f} s>"


class Server:
    """A station's hybrid ports and console, served by the station loop (loop/runner.py).

    Attributes
    ----------
    port : int or None
        The first hybrid port's bound port number.
    ports : list of int
        Every hybrid port's bound port number, in ``[[ports]]`` order.
    listening : list of (str, int)
        Every hybrid port's protocol and bound port number.
    console_port : int or None
        The console's TCP port (with ``console="tcp:..."``).
    console_pty : str
        The console's pty device (with ``console="pty"``).
    result : RunResult or None
        How the loop ended (after ``stop()`` or ``run()``).

    Parameters
    ----------
    station : Station
        The station to serve (``Station.serve`` makes the server; users do not).
    port_cfgs : list
        The ``[[ports]]`` entries to open, after ``serve``'s arguments were applied.
    clock : str
        ``"fast"`` or ``"realtime"``.
    console : str or None
        The console's spec (``tcp:PORT``, ``pty`` or a pyserial URL), or None.
    bind : str
        The address the ports and the console bind to.
    strategy : str
        How the real-time clock waits for a deadline.
    """

    def __init__(self, station: Station, port_cfgs: list, clock: str, console: str | None,
                 bind: str, strategy: str = "sleep"):
        self.station = station
        self.clock = clock
        self.strategy = strategy
        self._port_cfgs = port_cfgs
        self._console_spec = console
        self._bind = bind
        self.port: int | None = None
        self.ports: list[int] = []
        self.listening: list[tuple[str, int]] = []
        self.console_port: int | None = None
        self.console_pty = ""
        self.error: BaseException | None = None
        self.result: Any = None
        self._opened: list[Any] = []
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._hub: Any = None

    def _open(self) -> None:
        from vcontroller.ports.console import Console
        from vcontroller.ports.server import open_ports
        from vcontroller.ports.transport import Hub

        rt = self.station.runtime
        hub = Hub(log=rt.log)
        try:
            if rt.cfg.specimen.adapter:  # its poller first: a reply carries its force
                from vcontroller.ports.adapter_link import AdapterLink

                link = AdapterLink(rt, rt.log)
                link.connect()
                hub.pollers.append(link.poll)
                hub.closers.append(link.close)
            opened = open_ports(hub, rt, self._port_cfgs, rt.log)
            if self._console_spec:
                con = Console(hub, rt, self._console_spec, bind=self._bind, log=rt.log)
                self.console_port = con.port
                self.console_pty = con.name if self._console_spec == "pty" else ""
        except (OSError, ValueError) as exc:
            hub.close()
            raise StationConfigError([f"cannot open the ports: {exc}"]) from None
        self._opened = opened
        self.ports = [p.port for p in opened]
        self.listening = [(p.cfg.protocol, p.port) for p in opened]
        self.port = self.ports[0] if self.ports else None
        self._hub = hub

    def _start(self) -> None:
        self._thread = threading.Thread(target=self._guard,
                                        name=f"station {self.station.name}", daemon=True)
        self._thread.start()

    def _guard(self) -> None:
        try:
            self.result = self.station.run_loop(
                self.clock, None, strategy=self.strategy, server=self, stop=self._stop,
                turn=self.station._lock.turn())
        except BaseException as exc:  # reported by stop(); the station's state is kept
            self.error = exc

    def clients(self) -> int:
        """Clients connected to the hybrid and CSI ports (not the console)."""
        return sum(len(getattr(p, "clients", ())) + len(getattr(p, "conns", ()))
                   for p in self._opened)

    def engaged(self) -> int:
        """Clients that have sent the station a message (a port probe is not one)."""
        return sum(sum(1 for c in p.clients.values() if c.messages) if hasattr(p, "clients")
                   else len(getattr(p, "conns", ())) for p in self._opened)

    def run(self, duration: float | None = None, status: Any = None,
            until_done: bool = False) -> Any:
        """Run the loop in this thread (a server made with ``background=False``).

        Parameters
        ----------
        duration : float, optional
            Simulated seconds to run (None: until Ctrl-C or SIGTERM).
        status : StatusLine, optional
            A live status line.
        until_done : bool
            End once a client has connected and the last one has left.

        Returns
        -------
        RunResult
            As ``Station.run_loop``; also kept as ``result``.
        """
        if self._thread is not None:
            raise StationError("the loop already runs in the background")
        self.result = self.station.run_loop(self.clock, duration, strategy=self.strategy,
                                            server=self, status=status,
                                            until_done=until_done)
        return self.result

    @property
    def running(self) -> bool:
        """Whether the background loop is running."""
        return self._thread is not None and self._thread.is_alive()

    @property
    def summary(self) -> dict | None:
        """The run's summary as ``vcontroller run --summary-json`` writes it (None: no run).

        Ticks, simulated and wall time, ``stopped_by`` (``"stop"`` for ``stop()``), faults,
        interlocks, stopping limits, growing oscillations and ``exit_status``.
        """
        if self.result is None:
            return None
        return report(self.station.runtime, self.clock, self.result).summary

    @property
    def exit_status(self) -> int | None:
        """``vcontroller run``'s exit status for the run (0, 3; None: no run yet)."""
        summary = self.summary
        return None if summary is None else summary["exit_status"]

    def _close(self) -> None:
        if self._hub is not None:
            with self.station._lock:
                hub, self._hub = self._hub, None
                hub.close()

    def stop(self, timeout: float = 30.0) -> None:
        """Stop the loop at its next turn, close the ports and the console.

        Parameters
        ----------
        timeout : float
            Seconds to wait for the loop thread.

        Raises
        ------
        Exception
            What stopped the loop early, if something did.
        """
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)
        self._close()
        if self.station._server is self:
            self.station._server = None
        if self.error is not None:
            err, self.error = self.error, None
            raise err

    def __enter__(self) -> Server:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


# ----------------------------------------------------------------------------- the summary
@dataclass
class RunReport:
    """What ``vcontroller run`` prints and writes at the end of a run.

    Attributes
    ----------
    summary : dict
        The ``--summary-json`` document, ``exit_status`` last.
    lines : list of str
        The summary lines written to stderr.
    exit_status : int
        ``EXIT_OK``, ``EXIT_STATION_FAULT`` or ``EXIT_RECORDING_LOST`` (docs/running.md).
    """

    summary: dict
    lines: list[str]
    exit_status: int


def report(runtime: StationRuntime, clock: str, result: Any, recording: str | None = None,
           recorder: Any = None, recording_error: str | None = None) -> RunReport:
    """The summary of a run of the station loop, its lines and its exit status.

    Parameters
    ----------
    runtime : StationRuntime
        The station after the run.
    clock : str
        ``"fast"`` or ``"realtime"``.
    result : RunResult
        What the loop returned.
    recording : str, optional
        The recording's path, when one was made.
    recorder : Recorder, optional
        Its recorder (rows written and dropped).
    recording_error : str, optional
        Why the recording was lost (``Station.stop_recording``).

    Returns
    -------
    RunReport
        A station fault (3) takes precedence over a lost recording (4).
    """
    summary = {
        "station": runtime.name,
        "clock": clock,
        "ticks": result.ticks,
        "simulated_s": round(result.sim_s, 6),
        "wall_s": round(result.wall_s, 3),
        "stopped_by": result.stopped_by,
        "faults": result.faults,
        "interlocks": runtime.interlocks(),
        "interlocks_during_run": result.interlocks,
        "stopping_limits": result.stops,
        "limit_trips": runtime.trip_count,
        "growing_oscillations": result.oscillations,
    }
    if result.lateness:
        summary["lateness"] = result.lateness
    if recorder is not None:
        summary["recording"] = {"path": recording, "rows": recorder.rows_written,
                                "dropped_rows": recorder.dropped_rows,
                                "error": recording_error}
    lines = [f"{runtime.name}: {result.ticks} ticks, {result.sim_s:.3f} s simulated in "
             f"{result.wall_s:.3f} s ({result.stopped_by})"]
    if result.lateness:
        lat = result.lateness
        lines.append(f"  real time ({lat['strategy']}): {lat['late_ticks']} late ticks of "
                     f"{lat['ticks']} ({lat['late_fraction']:.2e}); lateness p50 "
                     f"{lat['lateness_p50_us']:.0f} us, p99 {lat['lateness_p99_us']:.0f} us, max "
                     f"{lat['lateness_max_us']:.0f} us")
    if runtime.interlocks():
        lines.append("  interlocked: " + "; ".join(runtime.interlocks()))
    code = EXIT_OK
    if recording_error is not None:
        lines.append(f"  recording lost: {recording_error}; {recording} keeps the "
                     f"{recorder.rows_written} rows written before (vcontroller plot reads it; "
                     "vcontroller.record.repair_recording makes a plain-HDF5 copy)")
        code = EXIT_RECORDING_LOST
    if result.station_fault:
        what = [f"{len(result.faults)} calculation fault(s)"] if result.faults else []
        what += [f"interlock ({c})" for c in result.interlocks]
        what += [f"limit {s}" for s in result.stops]
        lines.append("  station fault: " + "; ".join(what))
        code = EXIT_STATION_FAULT
    summary["exit_status"] = code
    return RunReport(summary, lines, code)


# ----------------------------------------------------------------------------- recording
def start_recording(runtime: StationRuntime, path: str, on_full: str = "wait",
                    overrides: Sequence[str] = (), command_line: str = "") -> Any:
    """Spawn the HDF5 writer and attach a preallocated block buffer to the station.

    The file's attributes hold the recording's provenance (vcontroller.record.provenance):
    the station as it ran after every override, the overrides, the seed, the command line.
    """
    import numpy as np

    from vcontroller.record.provenance import to_toml
    from vcontroller.record.recorder import Recorder
    from vcontroller.station.runtime import RecordingBuffer

    prog = runtime.program
    names = prog.recorded
    meta = [(n, prog.signals[n].unit, prog.signals[n].dimension) for n in names]
    attrs = {
        "station": prog.cfg.name,
        "system_units": "mm, kN, s",
        "station_file": prog.cfg.text,
        "station_path": str(prog.cfg.path),
        "seed": prog.cfg.seed,
        "station_effective": to_toml(prog.cfg.raw),
        "overrides": json.dumps(list(overrides)),
        "command_line": command_line,
    }
    recorder = Recorder(path, meta, runtime.system_rate, decimation=runtime.every,
                        attrs=attrs, overwrite=True, on_full=on_full)
    recorder.start()
    cols = 1 + len(names)

    def sink(view: memoryview, n: int) -> None:
        block = np.frombuffer(view, dtype="<f8").reshape(n, cols)
        recorder.write_decimated(block, n)

    runtime.attach_recording(RecordingBuffer(cols, recorder.slot_rows, sink))
    return recorder
