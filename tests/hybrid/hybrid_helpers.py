"""Helpers for the end-to-end hybrid tests: the real station and its clients, under a
watchdog.

* ``Station``: ``python -m vcontroller run STATION.toml …`` with stdout and stderr drained by
  threads (the station must never block on a full pipe), the ``listening <protocol> <port>``
  / ``console pty|tcp …`` lines parsed, and the log kept for assertions.  For the tests
  about the command line and the station's process (exit codes, signals, two processes on
  one port, the real-time clock), and one end-to-end test per protocol.
* ``InProcessStation``: the same interface over ``vcontroller.Station.serve`` (the loop in
  a thread of the test process), for the tests that only need a station to talk to
  (docs/python-api.md).  Its clients stay real: sockets, ptys, and openseespy in its own
  process (it holds the interpreter while it waits on its socket, wire-protocols.md §5.7).
* ``run_model``: an openseespy model (tests/clients/opensees_models.py) in its own process; a
  genericClient whose server died spins forever (wire-protocols.md §5.8), so a timeout kills
  the client *and* the station and fails the test with both outputs.
* ``Watchdog`` (the autouse ``watchdog`` fixture in conftest.py): every process started here
  is registered; if a test runs past its budget they are all killed, which unblocks any socket
  call in the test, and the test fails with the captured output.
* Small blocking clients with timeouts: ``GcClient`` (genericClient framing), ``ConsoleLink``
  (console over TCP or a serial port / pty), plus byte builders from tests/ports.

A plain module rather than conftest.py, so ``from hybrid_helpers import …`` is unambiguous.
The byte builders (``ids``, ``vector``, ``doubles``) are tests/ports/port_helpers.py's.
"""

from __future__ import annotations

import contextlib
import json
import math
import re
import signal
import socket
import subprocess
import sys
import threading
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

import pytest
from port_helpers import doubles, ids, vector  # tests/ports, on sys.path via conftest.py

REPO = Path(__file__).resolve().parents[2]
CLIENTS = REPO / "tests" / "clients"
MODELS = CLIENTS / "opensees_models.py"
NULL_SERVER = REPO / "tools" / "null_server.py"
IDEAL = REPO / "stations" / "ideal.toml"
UNIAXIAL = REPO / "stations" / "uniaxial.toml"
PY = sys.executable

START_TIMEOUT = 60.0  # a loaded machine can be slow to import numpy/scipy
MODEL_TIMEOUT = 120.0  # one openseespy run; normally well under a second
TEST_BUDGET = 240.0  # the per-test watchdog

K1 = [[100.0]]
K2 = [[100.0, -100.0], [-100.0, 100.0]]
K6 = [  # not symmetric: a row-major/column-major mix-up changes the answer
    [400.0, 20.0, 0.0, 0.0, 5.0, 0.0],
    [-10.0, 300.0, 15.0, 0.0, 0.0, 0.0],
    [0.0, 25.0, 500.0, 0.0, 0.0, 0.0],
    [0.0, 0.0, 0.0, 200.0, 0.0, 3.0],
    [2.0, 0.0, 0.0, 0.0, 250.0, 0.0],
    [0.0, 0.0, 0.0, -4.0, 0.0, 150.0],
]


# ----------------------------------------------------------------------------- watchdog


class Watchdog:
    """Kills every registered process when the budget runs out; remembers that it did."""

    def __init__(self) -> None:
        self.procs: list[subprocess.Popen] = []
        self.stoppers: list[Callable[[], object]] = []  # in-process stations' abort()
        self.fired = ""
        self._timer: threading.Timer | None = None
        self._lock = threading.Lock()

    def register(self, proc: subprocess.Popen) -> None:
        with self._lock:
            self.procs.append(proc)

    def register_stopper(self, stop: Callable[[], object]) -> None:
        """An in-process station: stopping it closes its sockets, which unblocks the test."""
        with self._lock:
            self.stoppers.append(stop)

    def unregister_stopper(self, stop: Callable[[], object]) -> None:
        with self._lock, contextlib.suppress(ValueError):
            self.stoppers.remove(stop)

    def arm(self, seconds: float, what: str) -> None:
        self.disarm()
        self._timer = threading.Timer(seconds, self._fire, args=(f"{what} ran past {seconds} s",))
        self._timer.daemon = True
        self._timer.start()

    def disarm(self) -> None:
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None

    def _fire(self, reason: str) -> None:
        self.fired = reason
        with self._lock:
            procs = list(self.procs)
            stoppers = list(self.stoppers)
        for proc in procs:
            kill(proc)
        for stop in stoppers:
            with contextlib.suppress(Exception):
                stop()


WATCHDOG = Watchdog()  # one per test session; the fixture below arms it around every test


@pytest.fixture(autouse=True)
def watchdog(request: pytest.FixtureRequest) -> Iterator[None]:
    """Kill every process the test started if it runs past TEST_BUDGET, and fail it (a
    conftest or test module imports this to put its tests under the watchdog)."""
    WATCHDOG.fired = ""
    WATCHDOG.arm(TEST_BUDGET, request.node.nodeid)
    yield
    WATCHDOG.disarm()
    if WATCHDOG.fired:
        pytest.fail(f"watchdog: {WATCHDOG.fired}; every process it started was killed")


def kill(proc: subprocess.Popen) -> None:
    """Kill one process we started (by its own pid) and reap it."""
    if proc.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            proc.kill()
    with contextlib.suppress(subprocess.TimeoutExpired):
        proc.wait(timeout=10)


class _Lines:
    """Lines arriving from another thread, and a wait for the ones a test looks for."""

    def __init__(self) -> None:
        self.lines: list[str] = []
        self.cond = threading.Condition()

    def add(self, line: str) -> None:
        with self.cond:
            self.lines.append(line)
            self.cond.notify_all()

    def text(self) -> str:
        with self.cond:
            return "\n".join(self.lines)

    def wait_for(self, pred: Callable[[list[str]], object], timeout: float,
                 running: Callable[[], bool]) -> object:
        """Wait until ``pred(lines)`` is truthy (returns it), or None once ``running()`` is
        false or the time is up."""
        deadline = time.monotonic() + timeout
        with self.cond:
            while True:
                got = pred(self.lines)
                if got:
                    return got
                left = deadline - time.monotonic()
                if left <= 0 or not running():
                    return None
                self.cond.wait(min(left, 0.5))


class _Drain(_Lines):
    """Reads a pipe line by line in a thread (so the writer never blocks)."""

    def __init__(self, pipe, on_line: Callable[[str], None] | None = None) -> None:
        super().__init__()
        self.closed = False
        self._on_line = on_line
        self._thread = threading.Thread(target=self._run, args=(pipe,), daemon=True)
        self._thread.start()

    def _run(self, pipe) -> None:
        try:
            for raw in pipe:
                line = raw.rstrip("\n")
                self.add(line)
                if self._on_line is not None:
                    self._on_line(line)
        except (OSError, ValueError):
            pass
        finally:
            with self.cond:
                self.closed = True
                self.cond.notify_all()

    def open(self) -> bool:
        return not self.closed

    def join(self, timeout: float = 10.0) -> None:
        self._thread.join(timeout)


# ----------------------------------------------------------------------------- the station


class _StationLog:
    """The log queries both station helpers answer, over ``_log`` (its lines) while
    ``_running()``."""

    _log: _Lines  # and each helper defines _running() and describe()

    def log(self) -> str:
        return self._log.text()

    def log_lines(self) -> list[str]:
        with self._log.cond:
            return list(self._log.lines)

    def mark(self) -> int:
        """A position in the log, for ``wait_log(..., since=mark)``."""
        with self._log.cond:
            return len(self._log.lines)

    def wait_log(
        self, pattern: str, timeout: float = 30.0, count: int = 1, since: int = 0
    ) -> list[str]:
        """Wait for ``count`` log lines matching the regex (among the lines from ``since``
        on); returns them, or fails the test with the station's output."""
        rx = re.compile(pattern)

        def pred(lines: list[str]) -> list[str]:
            hits = [ln for ln in lines[since:] if rx.search(ln)]
            return hits if len(hits) >= count else []

        got = self._log.wait_for(pred, timeout, self._running)
        if not got:
            pytest.fail(f"no {count} station log line(s) matching {pattern!r}:\n{self.describe()}")
        return got  # type: ignore[return-value]


class Station(_StationLog):
    """``vcontroller run`` in its own process; ports and console parsed from stdout."""

    def __init__(
        self,
        station: Path | str = IDEAL,
        *args: str,
        clock: str = "fast",
        sets: Sequence[str] = (),
        port: int | None = 0,
        wait_for: Sequence[str] = ("listening",),
    ) -> None:
        cmd = [PY, "-m", "vcontroller", "run", str(station), "--clock", clock, "-q"]
        if port is not None:
            cmd += ["--port", str(port)]
        for s in sets:
            cmd += ["--set", s]
        cmd += list(args)
        self.cmd = cmd
        self.proc = subprocess.Popen(
            cmd,
            cwd=REPO,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            bufsize=1,
        )
        WATCHDOG.register(self.proc)
        self.out = _Drain(self.proc.stdout)
        self.err = _Drain(self.proc.stderr)
        self._log = self.err
        self.ports: dict[str, int] = {}
        self.console_pty = ""
        self.console_tcp: int | None = None
        for key in wait_for:
            got = self.out.wait_for(lambda lines, k=key: self._parse(lines, k), START_TIMEOUT,
                                    self.out.open)
            if not got:
                self.stop()
                pytest.fail(f"station did not print {key!r}:\n{self.describe()}")

    def _parse(self, lines: list[str], key: str) -> bool:
        found = False
        for line in lines:
            words = line.split()
            if line.startswith("listening ") and len(words) == 3:
                self.ports[words[1]] = int(words[2])
            elif line.startswith("console pty "):
                self.console_pty = words[2]
            elif line.startswith("console tcp "):
                self.console_tcp = int(words[2])
            found = found or line.startswith(key)
        return found

    @property
    def port(self) -> int:
        """The first (usually only) hybrid port."""
        return next(iter(self.ports.values()))

    def alive(self) -> bool:
        return self.proc.poll() is None

    def abort(self) -> None:
        """Kill the station at once (a hung client's watchdog)."""
        kill(self.proc)

    def _running(self) -> bool:
        return self.err.open()

    def describe(self, tail: int = 60) -> str:
        rc = self.proc.poll()
        err = self.log_lines()
        return (
            f"$ {' '.join(self.cmd)}\n(exit code {rc})\n--- station stdout\n{self.out.text()}\n"
            f"--- station stderr (last {tail} lines of {len(err)})\n" + "\n".join(err[-tail:])
        )

    def stop(self, timeout: float = 20.0) -> int | None:
        """SIGTERM (the loop ends at the next tick boundary), then kill; returns the code."""
        if self.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                kill(self.proc)
        self.out.join()
        self.err.join()
        return self.proc.returncode

    def __enter__(self) -> Station:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


class _LogLines(_Lines):
    """The station's log lines as ``vcontroller run`` writes them to stderr, collected from
    the facade's ``log=`` callable (called from the loop's thread)."""

    def __call__(self, message: str) -> None:
        self.add(f"vcontroller: {message}")  # station/runtime.py's stderr format


def _serve_args(args: Sequence[str]) -> dict:
    """The ``vcontroller run`` options an in-process station takes, as ``serve()`` keywords.

    Only the options ``Station.serve`` has; anything else (``--duration``, ``--record``,
    ``--strategy`` …) belongs to a test of the command line, which uses ``Station``.
    """
    import argparse

    p = argparse.ArgumentParser(prog="InProcessStation", add_help=False, exit_on_error=False)
    p.add_argument("--protocol", default=None)
    p.add_argument("--udp", action="store_true")
    p.add_argument("--bind", default=None)
    p.add_argument("--console", default=None)
    p.add_argument("--no-ports", dest="ports", action="store_false")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("-q", "--quiet", action="store_true")
    ns, rest = p.parse_known_args(list(args))
    if rest:
        raise ValueError(f"InProcessStation: not a serve() option: {rest} (use Station)")
    return vars(ns)


class InProcessStation(_StationLog):
    """``Station.serve`` in this process, with ``Station``'s interface (ports, console,
    ``wait_log``, ``alive``, ``stop``, ``describe``).

    ``args`` are ``vcontroller run`` options (``--protocol``, ``--udp``, ``--bind``,
    ``--console``, ``--no-ports``, ``--seed``); ``wait_for`` is accepted for the same call
    shape and needs no waiting: ``serve()`` returns with every port bound.
    """

    def __init__(
        self,
        station: Path | str = IDEAL,
        *args: str,
        clock: str = "fast",
        sets: Sequence[str] = (),
        port: int | None = 0,
        wait_for: Sequence[str] = ("listening",),
    ) -> None:
        from vcontroller import Station as Facade

        self.cmd = ["Station.serve", str(station), "--clock", clock, *args,
                    *(f"--set {s}" for s in sets)]
        opts = _serve_args(args)
        self.logs = self._log = _LogLines()
        self.error = ""
        self.facade = Facade.from_file(REPO / station, overrides=list(sets),
                                       seed=opts["seed"], log=self.logs)
        for line in self.facade.diagnostics.splitlines():  # the CLI prints them first
            self.logs.add(line)
        self.server = self.facade.serve(
            port=port, protocol=opts["protocol"], clock=clock, console=opts["console"],
            udp=opts["udp"], bind=opts["bind"], ports=opts["ports"])
        WATCHDOG.register_stopper(self.abort)
        cfgs = self.facade.runtime.cfg.ports if opts["ports"] else []
        self.ports: dict[str, int] = {}
        for i, (cfg, bound) in enumerate(zip(cfgs, self.server.ports, strict=True)):
            name = opts["protocol"] if i == 0 and opts["protocol"] else cfg.protocol
            self.ports[name] = bound
        self.console_pty = self.server.console_pty
        self.console_tcp: int | None = (self.server.console_port if not self.console_pty
                                        else None)

    @property
    def port(self) -> int:
        """The first (usually only) hybrid port."""
        return next(iter(self.ports.values()))

    def alive(self) -> bool:
        return self.server.running and not self.error

    def abort(self) -> None:
        """Stop the loop and close every socket (a hung client's watchdog)."""
        self._stop(5.0)

    def _running(self) -> bool:
        return self.server.running

    def describe(self, tail: int = 60) -> str:
        lines = self.log_lines()
        state = "running" if self.server.running else "stopped"
        return (
            f"$ {' '.join(self.cmd)}\n(in process, {state}; t = {self.facade.time:.6f} s)\n"
            + (f"--- loop error\n{self.error}\n" if self.error else "")
            + f"--- station log (last {tail} lines of {len(lines)})\n" + "\n".join(lines[-tail:])
        )

    def _stop(self, timeout: float) -> None:
        try:
            self.server.stop(timeout)
        except Exception:  # what ended the loop early; kept for describe()
            self.error = self.error or traceback.format_exc()

    def stop(self, timeout: float = 20.0) -> int:
        """Stop the loop and close the ports; 0, or the test fails with what broke the loop."""
        self._stop(timeout)
        WATCHDOG.unregister_stopper(self.abort)
        if self.error:
            pytest.fail(f"the in-process station's loop failed:\n{self.describe()}")
        return 0

    def __enter__(self) -> InProcessStation:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


AnyStation = Station | InProcessStation


# ----------------------------------------------------------------------------- openseespy


def model_args(
    ndof: int, analysis: str, steps: int, k: Sequence[Sequence[float]], *extra: str
) -> list[str]:
    return [
        *("--ndof", str(ndof), "--analysis", analysis, "--steps", str(steps)),
        *("--k-json", json.dumps(k)),
        *extra,
    ]


def run_model(
    port: int | None,
    args: Sequence[str],
    out: Path,
    station: AnyStation | None = None,
    timeout: float = MODEL_TIMEOUT,
) -> dict:
    """Run opensees_models.py (``port`` None: ``--reference``); returns its JSON result.

    On a hang both the client and the station are killed and the test fails with both
    outputs; a non-zero exit fails it too.
    """
    cmd = [PY, str(MODELS), *(["--reference"] if port is None else ["--port", str(port)])]
    cmd += [*args, "--out", str(out)]
    proc = subprocess.Popen(
        cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    WATCHDOG.register(proc)
    try:
        stdout, stderr = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        kill(proc)
        stdout, stderr = proc.communicate()
        if station is not None:
            station.abort()
        pytest.fail(
            f"openseespy client hung for {timeout} s (watchdog killed it and the station)\n"
            f"$ {' '.join(cmd)}\n--- client stdout\n{stdout[-3000:]}\n--- client stderr\n"
            f"{stderr[-3000:]}\n" + (station.describe() if station is not None else "")
        )
    if proc.returncode != 0 or not out.exists():
        pytest.fail(
            f"openseespy client failed (exit {proc.returncode})\n$ {' '.join(cmd)}\n"
            f"--- client stderr\n{stderr[-3000:]}\n"
            + (station.describe() if station is not None else "")
        )
    return json.loads(out.read_text())


def max_rel_diff(a: Sequence[Sequence[float]], b: Sequence[Sequence[float]]) -> float:
    """max |a - b| over all samples, relative to max |b|."""
    assert len(a) == len(b), (len(a), len(b))
    scale = max(abs(v) for row in b for v in row) or 1.0
    worst = 0.0
    for ra, rb in zip(a, b, strict=True):
        for x, y in zip(ra, rb, strict=True):
            worst = max(worst, abs(x - y))
    return worst / scale


# ----------------------------------------------------------------------------- bytes


def matvec(k: Sequence[Sequence[float]], d: Sequence[float]) -> list[float]:
    """K·d summed left to right, as the station's specimen script does (so the comparison
    can be exact; ``sum()`` is compensated from Python 3.12 on)."""
    out = []
    for row in k:
        acc = 0.0
        for kij, dj in zip(row, d, strict=True):
            acc = acc + kij * dj
        out.append(acc)
    return out


def recv_exact(sock: socket.socket, size: int) -> bytes:
    buf = bytearray()
    while len(buf) < size:
        chunk = sock.recv(size - len(buf))
        if not chunk:
            raise ConnectionError(f"server closed after {len(buf)} of {size} bytes")
        buf += chunk
    return bytes(buf)


def wait_closed(sock: socket.socket, timeout: float = 30.0) -> bytes:
    """Read until the server closes the connection; returns what it sent meanwhile."""
    sock.settimeout(timeout)
    got = bytearray()
    with contextlib.suppress(ConnectionResetError):
        while chunk := sock.recv(1 << 16):
            got += chunk
    return bytes(got)


def connect(port: int, host: str = "127.0.0.1", timeout: float = 30.0) -> socket.socket:
    sock = socket.create_connection((host, port), timeout=timeout)
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    return sock


def local_peer(sock: socket.socket) -> str:
    """How the station names this client in its log (``host:port``)."""
    host, port = sock.getsockname()[:2]
    return f"{host}:{port}"


class GcClient:
    """A well-behaved genericClient over TCP: ID, then trial/query messages; timeouts."""

    def __init__(self, port: int, n: int, data_size: int = 256, timeout: float = 30.0) -> None:
        self.n = n
        self.ds = max(data_size, 1 + 3 * n + 1, n * n)
        self.sock = connect(port, timeout=timeout)
        self.sock.sendall(ids(n, n, n, 0, 1, 0, 0, 0, n, 0, self.ds))
        self.trial_values: list[float] = [0.0] * (3 * n + 1)

    @property
    def peer(self) -> str:
        return local_peer(self.sock)

    def msg(self, code: float) -> bytes:
        return vector((code, *self.trial_values), self.ds)

    def trial(self, d: Sequence[float], t: float = 0.0) -> None:
        n = self.n
        self.trial_values = [*d, *([0.0] * n), *([0.0] * n), t]
        self.sock.sendall(self.msg(3.0))

    def query(self, code: float) -> tuple[float, ...]:
        self.sock.sendall(self.msg(code))
        return doubles(recv_exact(self.sock, 8 * self.ds))

    def force(self, d: Sequence[float]) -> list[float]:
        """Trial then getForce, as genericClient does every iteration."""
        self.trial(d)
        return list(self.query(10.0)[: self.n])

    def stiffness(self) -> list[list[float]]:
        flat = self.query(13.0)
        n = self.n
        return [[flat[j * n + i] for j in range(n)] for i in range(n)]  # column-major

    def die(self) -> None:
        self.sock.sendall(self.msg(99.0))

    def close(self) -> None:
        self.sock.close()


class UdpGc:
    """genericClient -udp: 'a'/'b' greeting, then one datagram per message.

    UDP may drop datagrams (a station whose receive buffer a flood has just filled drops the
    next ones), so the greeting is retried like UDP_Socket does; once it is answered the
    station is reading again, and a late extra 'b' is skipped.
    """

    def __init__(self, port: int, n: int = 2, tries: int = 10) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.connect(("127.0.0.1", port))
        self.n = n
        self.sock.settimeout(2.0)
        for _ in range(tries):
            self.sock.send(b"a")
            try:
                reply = self.sock.recv(16)
            except TimeoutError:
                continue
            assert reply == b"b", reply
            break
        else:
            raise TimeoutError(f"no reply to {tries} UDP greetings")
        self.sock.settimeout(30.0)
        self.sock.send(ids(n, n, n, 0, 1, 0, 0, 0, n, 0, 256))

    @property
    def peer(self) -> str:
        return local_peer(self.sock)

    def force(self, d: Sequence[float]) -> list[float]:
        self.sock.send(vector((3.0, *d)))
        self.sock.send(vector((10.0, *d)))
        while (reply := self.sock.recv(4096)) == b"b":
            pass
        assert len(reply) == 2048, len(reply)
        return list(doubles(reply)[: self.n])


# ----------------------------------------------------------------------------- CSI

MTSCS = """<?xml version='1.0' encoding='utf-8' ?>
<Configuration name='ideal station' version='1.0'>
  <ControlPointSet>
{points}
  </ControlPointSet>
  <DimensionUnitSet>
    <DimensionUnit dimension='Length' unit='{length}' />
    <DimensionUnit dimension='Force' unit='{force}' />
    <DimensionUnit dimension='Time' unit='Sec' />
  </DimensionUnitSet>
</Configuration>
"""
MTSCS_POINT = """    <ControlPoint name='Control Point #{i}'>
      <DegreeOfFreedomSet>
        <DegreeOfFreedom name='Actuator {i}' mts793ControlChannel='DOF {i}'
                         mts793ControlMode='Displacement' />
      </DegreeOfFreedomSet>
      <FeedbackSignalSet>
        <FeedbackSignal name='DOF {i} Displacement' mts793Signal='DOF {i} Displacement' />
        <FeedbackSignal name='DOF {i} Force' mts793Signal='DOF {i} Force' />
      </FeedbackSignalSet>
    </ControlPoint>"""


def mtscs(path: Path, ndof: int, length: str = "mm", force: str = "kN") -> Path:
    """An .mtscs for the ideal station: one control point per DOF ('DOF i', Displacement
    mode) with feedback 'DOF i Displacement' and 'DOF i Force'."""
    points = "\n".join(MTSCS_POINT.format(i=i) for i in range(1, ndof + 1))
    path.write_text(MTSCS.format(points=points, length=length, force=force))
    return path


def ramp_to(ctl, targets: Sequence[float], ramp_time: float = 0.05, wait: bool = True) -> int:
    """CsiFactory.newRamp() to ``targets``, run; returns the ramp id."""
    from vcontroller.csi import CsiFactory

    ramp = CsiFactory.newRamp()
    ramp.setWaitUntilCompletion(wait)
    ramp.setChannelCount(len(targets))
    ramp.setRampTime(ramp_time)
    for i, v in enumerate(targets):
        ramp[i] = v
    return ctl.runRamp(ramp)


# ----------------------------------------------------------------------------- console


class ConsoleLink:
    """Line-based console client over a TCP socket or a pyserial port (pty)."""

    def __init__(self, write: Callable[[bytes], object], readline: Callable[[], bytes]) -> None:
        self._write = write
        self._readline = readline
        self.events: list[str] = []  # pushed event lines ("* ..."), in order, set aside by cmd

    def _start(self) -> ConsoleLink:
        """Past the greeting, with the prompt off: from here on every line is a whole line."""
        self._write(b"prompt off\r\n")
        while True:
            raw = self._readline()
            if not raw:
                raise TimeoutError("console: no reply to 'prompt off'")
            if raw.decode("utf-8", "replace").rstrip("\r\n").endswith("OK prompt off"):
                return self

    @classmethod
    def tcp(cls, port: int, timeout: float = 30.0) -> ConsoleLink:
        sock = connect(port, timeout=timeout)
        f = sock.makefile("rwb")

        def write(data: bytes) -> None:
            f.write(data)
            f.flush()

        link = cls(write, f.readline)
        link.close = lambda: (f.close(), sock.close())  # type: ignore[method-assign]
        return link._start()

    @classmethod
    def serial(cls, port) -> ConsoleLink:
        link = cls(port.write, port.readline)
        link.close = port.close  # type: ignore[method-assign]
        return link._start()

    def close(self) -> None:  # replaced per transport
        pass

    def send(self, data: bytes) -> None:
        """Raw bytes (no end of line added)."""
        self._write(data)

    def cmd(self, line: str) -> list[str]:
        """Send one command; the reply lines up to and including the OK/ERR line."""
        self._write((line + "\r\n").encode())
        out: list[str] = []
        while True:
            raw = self._readline()
            if not raw:
                raise TimeoutError(f"console: no reply to {line!r} (got {out!r})")
            text = raw.decode("utf-8", "replace").rstrip("\r\n")
            if text.startswith("* "):  # an event pushed by the station, not part of the reply
                self.events.append(text)
                continue
            out.append(text)
            if text.startswith(("OK", "ERR")):
                return out

    def ok(self, line: str) -> list[str]:
        out = self.cmd(line)
        assert out[-1].startswith("OK"), f"{line!r} -> {out!r}"
        return out

    def read(self, *names: str) -> list[float]:
        """``read NAME …`` -> the values (``"NAME" = VALUE status`` lines)."""
        out = self.ok("read " + " ".join(f'"{n}"' for n in names))
        values = []
        for name, line in zip(names, out[:-1], strict=True):
            m = re.fullmatch(r'"(.*)" = (\S+) (.+)', line)
            assert m and m.group(1) == name, line
            values.append(float(m.group(2)))
        return values

    def wait_read(self, name: str, pred: Callable[[float], bool], timeout: float = 60.0) -> float:
        """Poll ``read NAME`` until ``pred(value)``; fails with the last value."""
        deadline = time.monotonic() + timeout
        value = math.nan
        while time.monotonic() < deadline:
            value = self.read(name)[0]
            if pred(value):
                return value
            time.sleep(0.02)
        pytest.fail(f"console: {name!r} never satisfied the condition (last {value!r})")


def other_addresses() -> list[str]:
    """Non-loopback IPv4 addresses of this machine (may be empty in a sandbox)."""
    found: set[str] = set()
    with contextlib.suppress(OSError):
        for info in socket.getaddrinfo(socket.gethostname(), None, socket.AF_INET):
            found.add(str(info[4][0]))
    with contextlib.suppress(OSError), socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.connect(("192.0.2.1", 9))  # TEST-NET: no packet is sent for a UDP connect
        found.add(s.getsockname()[0])
    return sorted(a for a in found if not a.startswith("127.") and a != "0.0.0.0")


__all__ = [
    "CLIENTS",
    "IDEAL",
    "K1",
    "K2",
    "K6",
    "MODELS",
    "NULL_SERVER",
    "PY",
    "REPO",
    "UNIAXIAL",
    "WATCHDOG",
    "AnyStation",
    "ConsoleLink",
    "GcClient",
    "InProcessStation",
    "Station",
    "UdpGc",
    "connect",
    "doubles",
    "ids",
    "kill",
    "local_peer",
    "matvec",
    "max_rel_diff",
    "model_args",
    "mtscs",
    "other_addresses",
    "ramp_to",
    "recv_exact",
    "run_model",
    "vector",
    "wait_closed",
]
