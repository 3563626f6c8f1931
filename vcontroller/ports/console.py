"""The station console: a line-based ASCII command set over TCP, a serial port, or a pty.

Like a handset or a remote station console: status, signals, hydraulics, interlock reset,
program run/hold/stop, setpoints, control modes and limits.  One command per line (names with
spaces in double quotes); every reply ends with a line starting ``OK`` or ``ERR``, data lines
come before it.  Type ``help`` for the list.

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

from vcontroller.ports.transport import Hub, TcpConnection, TcpListener
from vcontroller.station.control import StationError

MAX_LINE = 4096
HELP = [
    "status                          station time, HSM, program state, interlocks, channels",
    "signals                         every signal with unit, fullscale and status",
    'read NAME [NAME ...]            current values (quote names: "Ch 1 Force")',
    "hsm off|low|high                hydraulic service manifold",
    "reset                           interlock reset (prints what stays latched)",
    "interlocks                      the causes of a latched interlock",
    "run | hold | stop               program state",
    "setpoint CHANNEL VALUE [TIME]   setpoint in the active mode's units, over TIME s",
    "ramp CHANNEL VALUE TIME         ramp the command to VALUE over TIME s",
    "mode CHANNEL MODE               switch the control mode",
    "gains CHANNEL P=.. I=.. D=.. F=..  change the active mode's PIDF gains",
    "autooffset SIGNAL               zero a sensor's reading (limited to half its full scale)",
    "offset SIGNAL VALUE             set a sensor's offset",
    "limits                          every limit detector",
    "limit SIGNAL upper|lower VALUE [on|off]",
    "channels                        control channels and their modes",
    "help | quit",
]


def _fmt(v: float) -> str:
    return repr(float(v))


class ConsoleCommands:
    """Parse one command line, act on the station, return the reply lines."""

    def __init__(self, station):
        self.station = station

    def execute(self, line: str) -> tuple[list[str], bool]:
        """(reply lines, keep the connection open)."""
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

    def c_status(self, args):
        s = self.station
        lines = [f"time {s.time():.6f} s  HSM {s.hsm_state()}  program {s.program_state()}  "
                 f"interlock {'yes' if s.interlocks() else 'no'}"]
        for c in s.channels():
            fb = next(m.feedback for m in c.modes if m.name == c.active_mode)
            cmd, val = s.read([f"{c.name} Command", fb])
            lines.append(f'channel "{c.name}" mode {c.active_mode}: command {_fmt(cmd)} '
                         f'feedback "{fb}" {_fmt(val)} error {_fmt(cmd - val)}')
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
        self.station.set_setpoint(args[0], self._num(args[1], "setpoint"), t)
        return []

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


class _LineBuffer:
    def __init__(self):
        self.buf = bytearray()

    def lines(self, data: bytes) -> list[str] | None:
        """Complete lines; None when a line is too long (the connection is then dropped)."""
        self.buf += data
        out = []
        while True:
            i = self.buf.find(b"\n")
            if i < 0:
                break
            raw = bytes(self.buf[:i]).rstrip(b"\r")
            del self.buf[: i + 1]
            out.append(raw.decode("utf-8", "replace"))
        if len(self.buf) > MAX_LINE:
            return None
        return out


class Console:
    """Serves ConsoleCommands on one transport."""

    def __init__(self, hub: Hub, station, spec: str, bind: str = "127.0.0.1",
                 log: Callable[[str], None] | None = None):
        self.hub = hub
        self.commands = ConsoleCommands(station)
        self.log = log or hub.log
        self.spec = spec
        self.name = ""
        self.port: int | None = None
        if spec.startswith("tcp:"):
            self.listener = TcpListener(hub, bind, int(spec[4:]), "console", self._accept)
            self.port = self.listener.port
            self.name = f"tcp:{self.port}"
            self.log(f"console: listening on {bind}:{self.port}")
        elif spec == "pty":
            self._open_pty()
        else:
            self._open_serial(spec)

    # ----- TCP
    def _accept(self, sock, addr) -> None:
        lines = _LineBuffer()

        def on_data(conn: TcpConnection, data: bytes) -> None:
            got = lines.lines(data)
            if got is None:
                conn.close(f"line longer than {MAX_LINE} bytes")
                return
            for line in got:
                out, keep = self.commands.execute(line)
                conn.send(("\r\n".join(out) + "\r\n").encode() if out else b"")
                if not keep:
                    conn.flush()
                    conn.close("quit")
                    return

        def on_close(conn: TcpConnection, reason: str) -> None:
            self.log(f"console: {conn.peer} closed: {reason}")

        conn = TcpConnection(self.hub, sock, addr, "console", on_data, on_close)
        self.log(f"console: {conn.peer} connected")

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
        self.hub.register(master, selectors.EVENT_READ, self._pty_ready)
        self.hub.closers.append(self._close_pty)
        self.log(f"console: pty {self.name}")

    def _pty_ready(self, mask: int) -> None:
        try:
            data = os.read(self._master, 4096)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            return  # EIO when nobody has the slave open: wait for the next one
        self._serve(data, self._pty_write)

    def _pty_write(self, data: bytes) -> None:
        view = memoryview(data)
        while view:
            try:
                n = os.write(self._master, view)
            except BlockingIOError:
                import select

                select.select([], [self._master], [], 0.1)
                continue
            except OSError:
                return
            view = view[n:]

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
            self._serve(data, self._serial.write)

    def _serve(self, data: bytes, write: Callable[[bytes], object]) -> None:
        got = self._lines.lines(data)
        if got is None:
            self._lines = _LineBuffer()
            write(f"ERR line longer than {MAX_LINE} bytes\r\n".encode())
            return
        for line in got:
            out, _keep = self.commands.execute(line)
            if out:
                write(("\r\n".join(out) + "\r\n").encode())
