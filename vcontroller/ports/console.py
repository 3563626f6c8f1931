"""The station console: a line-based ASCII command set over TCP, a serial port, or a pty.

Like a handset or a remote station console: status, signals, hydraulics, interlock reset,
program run/hold/stop, setpoints, control modes and limits.  One command per line (names with
spaces in double quotes); every reply ends with a line starting ``OK`` or ``ERR``, data lines
come before it.  Type ``help`` for the list; docs/console.md describes it all.

Each session is greeted with the station's name and gets a prompt (``NAME> ``, no end of
line; ``prompt off`` for a script that reads lines).  Station events (limit trips, interlocks,
HSM changes, calculation faults, clients connecting) are pushed to every session as they
happen, as lines starting with ``* ``; an event raised while a session's command is being
answered follows that reply.  A TCP session starts when it connects; a serial line or pty has
no connect, so its session starts with the first line it sends (press Enter).

Transports: ``tcp:PORT`` (bound to 127.0.0.1 unless --bind says otherwise), ``pty`` (the
station creates a pseudo-terminal and prints its name, for pyserial, miniterm or a LabVIEW
VISA client), or any pyserial URL (``/dev/ttyUSB0``, ``socket://host:port``, ``loop://``...).
Everything is non-blocking and serviced between ticks.
"""

from __future__ import annotations

import os
import selectors
import shlex
from collections.abc import Callable

from vcontroller.lines import LineBuffer, LineTooLong
from vcontroller.ports.transport import Hub, TcpConnection, TcpListener
from vcontroller.station.control import StationError

__all__ = ["EVENT", "HELP", "MAX_LINE", "MAX_PTY_PENDING", "Console", "ConsoleCommands", "Session"]

MAX_LINE = 4096
MAX_PTY_PENDING = 1 << 16  # output waiting for a pty nobody reads is dropped past this
EVENT = "* "  # the start of a pushed event line (and of the greeting)
HELP = [
    "status                          station time, HSM, program state, interlocks, channels",
    "signals                         every signal with unit, fullscale and status",
    'read NAME [NAME ...]            current values (quote names: "Ch 1 Force")',
    "hsm off|low|high                hydraulic service manifold",
    "reset                           interlock reset (prints what stays latched)",
    "interlocks                      the causes of a latched interlock",
    "run | hold | stop               program state",
    "setpoint CHANNEL VALUE [TIME]   setpoint in the active mode's units, over TIME s; it is",
    "                                ADDED to the program command: command = setpoint + program",
    "ramp CHANNEL VALUE TIME         ramp the command to VALUE over TIME s (absolute: the",
    "                                program command goes to VALUE - setpoint)",
    "mode CHANNEL MODE               switch the control mode",
    "gains CHANNEL P=.. I=.. D=.. F=..  change the active mode's PIDF gains",
    "autooffset SIGNAL               zero a sensor's reading (limited to half its full scale)",
    "offset SIGNAL VALUE             set a sensor's offset",
    "limits                          every limit detector",
    "limit SIGNAL upper|lower VALUE [on|off]",
    "channels                        control channels and their modes",
    "prompt on|off                   the NAME> prompt (off for scripts that read lines)",
    "help | quit",
    "Values must be finite and within full scale: a command within its active mode's",
    "feedback, a limit within its signal.  Lines starting with '* ' are station events:",
    "limit trips, interlocks, HSM changes, faults, clients connecting.",
]


def _fmt(v: float) -> str:
    return repr(float(v))


def _printable(text: str) -> str:
    """One line of text: control characters (a peer's name, a script's message) as spaces."""
    return "".join(c if c.isprintable() else " " for c in text)


class Session:
    """One console conversation: where its bytes go, whether it shows the prompt, and the
    events held back while its command is being answered."""

    def __init__(self, write: Callable[[bytes], object], label: str):
        self.write = write
        self.label = label
        self.prompt = True
        self.greeted = False
        self.held: list[str] = []


class ConsoleCommands:
    """Parse one command line, act on the station, return the reply lines."""

    def __init__(self, station):
        self.station = station
        self.session: Session | None = None  # the session being answered (for `prompt`)

    def execute(self, line: str, session: Session | None = None) -> tuple[list[str], bool]:
        """(reply lines, keep the connection open)."""
        self.session = session
        try:
            words = shlex.split(line, posix=True)
        except ValueError as exc:
            return [f"ERR cannot read the line: {exc}"], True
        if not words:
            return [], True
        cmd, args = words[0].lower(), words[1:]
        handler = getattr(self, "c_" + cmd.replace("-", "_"), None)
        if handler is None:
            return [f"ERR unknown command '{words[0]}'; type help"], True
        try:
            out = handler(args)
        except StationError as exc:
            return [f"ERR {exc}"], True
        except (ValueError, IndexError, TypeError) as exc:
            return [f"ERR {exc}"], True
        except Exception as exc:  # the last guard: bad input never stops the station
            return [f"ERR cannot do {words[0]!r}: {type(exc).__name__}: {exc}"], True
        if cmd == "quit":
            return ["OK bye"], False
        if not (out and out[-1].startswith(("OK", "ERR"))):
            out = [*out, "OK"]
        return out, True

    def _num(self, text: str, what: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise ValueError(f"{what}: {text!r} is not a number") from None
        if v != v:
            raise ValueError(f"{what} must be a number")
        return v

    def c_help(self, args):
        return list(HELP)

    def c_quit(self, args):
        return []

    def c_prompt(self, args):
        if len(args) != 1 or args[0].lower() not in ("on", "off"):
            raise ValueError("usage: prompt on|off")
        if self.session is not None:
            self.session.prompt = args[0].lower() == "on"
        return [f"OK prompt {args[0].lower()}"]

    def _unit(self, signal: str) -> str:
        unit = next((i.unit for i in self.station.signals() if i.name == signal), "")
        return f" {unit}" if unit else ""

    def c_status(self, args):
        s = self.station
        lines = [f"time {s.time():.6f} s  HSM {s.hsm_state()}  program {s.program_state()}  "
                 f"interlock {'yes' if s.interlocks() else 'no'}"]
        for c in s.channels():
            fb = next(m.feedback for m in c.modes if m.name == c.active_mode)
            cmd, val = s.read([f"{c.name} Command", fb])
            sp, prog = s.command_parts(c.name)
            lines.append(f'channel "{c.name}" mode {c.active_mode}: command {_fmt(cmd)} '
                         f'feedback "{fb}" {_fmt(val)} error {_fmt(cmd - val)} '
                         f"(setpoint {_fmt(sp)} + program {_fmt(prog)})")
        return lines

    def c_signals(self, args):
        s = self.station
        return [f'"{i.name}" {_fmt(s.read([i.name])[0])} {i.unit or "-"} '
                f"[{i.fullscale_min:g}, {i.fullscale_max:g}] {s.signal_status(i.name)}"
                for i in s.signals()]

    def c_read(self, args):
        if not args:
            raise ValueError("read needs signal names")
        s = self.station
        values = s.read(args)
        return [f'"{n}" = {_fmt(v)} {s.signal_status(n)}' for n, v in zip(args, values,
                                                                          strict=True)]

    def c_hsm(self, args):
        if len(args) != 1:
            raise ValueError("usage: hsm off|low|high")
        self.station.request_hsm(args[0])
        return [f"OK HSM {args[0].lower()} requested (now {self.station.hsm_state()})"]

    def c_reset(self, args):
        left = self.station.reset_interlocks()
        if left:
            return [*left, "ERR still latched: " + "; ".join(left)]
        return ["OK interlock reset"]

    def c_interlocks(self, args):
        return self.station.interlocks() or ["none"]

    def c_run(self, args):
        self.station.set_program_state("run")
        return []

    def c_hold(self, args):
        self.station.set_program_state("hold")
        return []

    def c_stop(self, args):
        self.station.set_program_state("stop")
        return []

    def c_setpoint(self, args):
        if len(args) not in (2, 3):
            raise ValueError("usage: setpoint CHANNEL VALUE [TIME]")
        t = self._num(args[2], "time") if len(args) == 3 else 0.0
        s, channel, value = self.station, args[0], self._num(args[1], "setpoint")
        s.set_setpoint(channel, value, t)
        prog = s.command_parts(channel)[1]
        unit = self._unit(f"{channel} Command")
        when = f" in {t:g} s" if t > 0 else ""
        return [f"OK setpoint {_fmt(value)}{unit}, added to the program command ({_fmt(prog)}"
                f"{unit} now): command {_fmt(value + prog)}{unit}{when}"]

    def c_ramp(self, args):
        if len(args) != 3:
            raise ValueError("usage: ramp CHANNEL VALUE TIME")
        rid = self.station.ramp({args[0]: self._num(args[1], "value")},
                                self._num(args[2], "time"))
        return [f"OK ramp {rid}"]

    def c_mode(self, args):
        if len(args) != 2:
            raise ValueError("usage: mode CHANNEL MODE")
        self.station.set_control_mode(args[0], args[1])
        return []

    def c_gains(self, args):
        if len(args) < 2:
            raise ValueError("usage: gains CHANNEL P=1.0 [I=...] [D=...] [F=...]")
        gains = {}
        for item in args[1:]:
            k, _, v = item.partition("=")
            gains[k.upper()] = self._num(v, k)
        self.station.set_gains(args[0], **gains)
        return []

    def c_autooffset(self, args):
        if len(args) != 1:
            raise ValueError("usage: autooffset SIGNAL")
        return [f"OK offset {_fmt(self.station.auto_offset(args[0]))}"]

    def c_offset(self, args):
        if len(args) != 2:
            raise ValueError("usage: offset SIGNAL VALUE")
        self.station.set_offset(args[0], self._num(args[1], "offset"))
        return []

    def c_limits(self, args):
        return [f'"{lim.signal}" {lim.kind} {lim.value:g} {lim.action} '
                f"{'on' if lim.enabled else 'off'}{' TRIPPED' if lim.tripped else ''}"
                for lim in self.station.limits()] or ["none"]

    def c_limit(self, args):
        if len(args) not in (3, 4):
            raise ValueError("usage: limit SIGNAL upper|lower VALUE [on|off]")
        enabled = None
        if len(args) == 4:
            if args[3].lower() not in ("on", "off"):
                raise ValueError("the last word must be on or off")
            enabled = args[3].lower() == "on"
        self.station.set_limit(args[0], args[1].lower(), self._num(args[2], "limit"),
                               enabled=enabled)
        return []

    def c_channels(self, args):
        return [f'"{c.name}" active {c.active_mode}: '
                + ", ".join(f'{m.name} <- "{m.feedback}"' for m in c.modes)
                for c in self.station.channels()]


class _LineBuffer(LineBuffer):
    """The console's lines (vcontroller/lines.py): text, CRs before the LF dropped."""

    def __init__(self) -> None:
        super().__init__(MAX_LINE + 1)  # MAX_LINE bytes, then the LF

    def lines(self, data: bytes) -> list[str] | None:
        """Complete lines; None when a line is too long (the connection is then dropped)."""
        try:
            raw = self.feed(data)
        except LineTooLong:
            return None
        return [line.rstrip(b"\r").decode("utf-8", "replace") for line in raw]


class Console:
    """Serves ConsoleCommands on one transport, to one session per TCP connection (or the one
    session of a serial line or pty), and pushes the station's events to every session."""

    def __init__(self, hub: Hub, station, spec: str, bind: str = "127.0.0.1",
                 log: Callable[[str], None] | None = None):
        self.hub = hub
        self.station = station
        self.commands = ConsoleCommands(station)
        self.log = log or hub.log
        self.spec = spec
        self.name = ""
        self.port: int | None = None
        self.sessions: list[Session] = []
        self._answering: Session | None = None
        self.prompt = _printable(str(getattr(station, "name", "station"))) + "> "
        add = getattr(station, "add_listener", None)
        remove = getattr(station, "remove_listener", None)
        if add is not None and remove is not None:
            add(self.broadcast)
            hub.closers.append(lambda: remove(self.broadcast))
        if spec.startswith("tcp:"):
            self.listener = TcpListener(hub, bind, int(spec[4:]), "console", self._accept)
            self.port = self.listener.port
            self.name = f"tcp:{self.port}"
            self.log(f"console: listening on {bind}:{self.port}")
        elif spec == "pty":
            self._open_pty()
        else:
            self._open_serial(spec)

    # ----- sessions
    def greeting(self) -> str:
        s = self.station
        return (f'{EVENT}vcontroller console of station "{_printable(s.name)}": HSM '
                f"{s.hsm_state()}, program {s.program_state()}, interlock "
                f"{'yes' if s.interlocks() else 'no'}.  Type help; lines starting with "
                f"'{EVENT}' are station events.")

    def _greet(self, session: Session) -> None:
        session.greeted = True
        session.write((self.greeting() + "\r\n" + (self.prompt if session.prompt else ""))
                      .encode())

    def _answer(self, session: Session, lines: list[str]) -> bool:
        """Answer a session's complete lines; False when it asked to quit."""
        out: list[str] = []
        if not session.greeted:  # a serial line or pty: the first line starts the session
            session.greeted = True
            out.append(self.greeting())
        keep = True
        self._answering = session
        try:
            for line in lines:
                reply, keep = self.commands.execute(line, session)
                out += reply
                out += session.held  # events the command raised come after its reply
                session.held.clear()
                if not keep:
                    break
        finally:
            self._answering = None
        data = "\r\n".join(out) + "\r\n" if out else ""
        if keep and session.prompt:
            data += self.prompt
        if data:
            session.write(data.encode())
        return keep

    def broadcast(self, text: str) -> None:
        """Push one event line to every session (the station's listener; ports may call it)."""
        line = EVENT + _printable(text)
        for session in list(self.sessions):
            if not session.greeted:
                continue  # a serial line nobody has spoken on yet
            if session is self._answering:
                session.held.append(line)
                continue
            data = line + "\r\n"
            if session.prompt:  # the prompt was showing: the event on its own line, then again
                data = "\r\n" + data + self.prompt
            session.write(data.encode())

    # ----- TCP
    def _accept(self, sock, addr) -> None:
        lines = _LineBuffer()

        def on_data(conn: TcpConnection, data: bytes) -> None:
            got = lines.lines(data)
            if got is None:
                conn.close(f"line longer than {MAX_LINE} bytes")
                return
            if got and not self._answer(session, got):
                conn.flush()
                conn.close("quit")

        def on_close(conn: TcpConnection, reason: str) -> None:
            if session in self.sessions:
                self.sessions.remove(session)
            self.log(f"console: {conn.peer} closed: {reason}")
            self.broadcast(f"console: {conn.peer} closed: {reason}")

        conn = TcpConnection(self.hub, sock, addr, "console", on_data, on_close)
        session = Session(conn.send, conn.peer)
        self.log(f"console: {conn.peer} connected")
        self.broadcast(f"console: {conn.peer} connected")  # to the sessions already there
        self.sessions.append(session)
        self._greet(session)

    # ----- pty / serial
    def _open_pty(self) -> None:
        import termios
        import tty

        master, slave = os.openpty()
        tty.setraw(slave, termios.TCSANOW)  # the far end sets its own mode; start raw
        os.set_blocking(master, False)
        self._master = master
        self._slave = slave  # keep it open so the pty survives the far end closing
        self.name = os.ttyname(slave)
        self._lines = _LineBuffer()
        self._pending = bytearray()  # output the pty has no room for yet
        self._writing = False
        self._dropping = False
        self.hub.register(master, selectors.EVENT_READ, self._pty_ready)
        self.hub.closers.append(self._close_pty)
        self.sessions.append(Session(self._pty_write, self.name))
        self.log(f"console: pty {self.name}")

    def _pty_ready(self, mask: int) -> None:
        if mask & selectors.EVENT_WRITE:
            self._pty_flush()
        if not mask & selectors.EVENT_READ:
            return
        try:
            data = os.read(self._master, 4096)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            return  # EIO when nobody has the slave open: wait for the next one
        self._serve(data)

    def _pty_write(self, data: bytes) -> None:
        """Never blocks: what the pty has no room for waits (bounded) for it to drain."""
        if not self._pending:
            try:
                n = os.write(self._master, data)
            except (BlockingIOError, InterruptedError):
                n = 0
            except OSError:
                return
            if n == len(data):
                return
            data = data[n:]
        self._pending += data
        if len(self._pending) > MAX_PTY_PENDING:
            if not self._dropping:
                self.log(f"console: pty {self.name}: nobody is reading; dropping "
                         f"{len(self._pending)} bytes of output")
            self._dropping = True
            self._pending.clear()
        self._pty_flush()

    def _pty_flush(self) -> None:
        while self._pending:
            try:
                n = os.write(self._master, self._pending)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                self._pending.clear()
                break
            del self._pending[:n]
        if not self._pending:
            self._dropping = False
        want = bool(self._pending)
        if want != self._writing:
            self._writing = want
            self.hub.modify(self._master, selectors.EVENT_READ | (selectors.EVENT_WRITE if want
                                                                  else 0), self._pty_ready)

    def _close_pty(self) -> None:
        self.hub.unregister(self._master)
        os.close(self._master)
        os.close(self._slave)

    def _open_serial(self, url: str) -> None:
        import serial

        try:
            self._serial = serial.serial_for_url(url, timeout=0, write_timeout=1.0)
        except (serial.SerialException, ValueError) as exc:
            raise ValueError(f"console {url}: {exc}") from None
        self.name = url
        self._lines = _LineBuffer()
        try:
            fd = self._serial.fileno()
        except Exception:  # URL handlers without a descriptor (loop://) refuse in their own ways
            fd = None
        if fd is not None:
            self.hub.register(fd, selectors.EVENT_READ, lambda mask: self._serial_read())
        else:
            self.hub.pollers.append(self._serial_poll)  # e.g. loop://: no descriptor
        self.hub.closers.append(self._serial.close)
        self.sessions.append(Session(self._serial_write, url))
        self.log(f"console: serial {url}")

    def _serial_poll(self) -> bool:
        self._serial_read()
        return False

    def _serial_read(self) -> None:
        try:
            data = self._serial.read(self._serial.in_waiting or 1)
        except Exception as exc:  # a vanished device must not stop the station
            self.log(f"console {self.name}: read failed: {exc}")
            return
        if data:
            self._serve(data)

    def _serial_write(self, data: bytes) -> None:
        try:
            self._serial.write(data)
        except Exception as exc:  # a write timeout or a vanished device: not the station's end
            self.log(f"console {self.name}: write failed: {exc}")

    def _serve(self, data: bytes) -> None:
        """Input from the one session of a pty or serial line."""
        session = self.sessions[0]
        got = self._lines.lines(data)
        if got is None:
            self._lines = _LineBuffer()
            session.write(f"ERR line longer than {MAX_LINE} bytes\r\n".encode())
            return
        if got and not self._answer(session, got):
            session.greeted = False  # quit: the next line starts a new session (greeted)
            session.prompt = True
