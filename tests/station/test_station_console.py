"""The console's sessions in process: greeting, prompt, events pushed to every session.

A StationRuntime built from a station file and a Console on a real TCP socket (``tcp:0``) or
a real pty share one Hub, serviced from the test as the runner services it between ticks.
Each session is greeted with the station's name and shown the prompt ``NAME> ``; events the
station reports (limit trips, interlocks, HSM changes, what a port reports through
``StationRuntime.notify``) reach every session as ``* `` lines at once, and after the reply in
the session whose command raised them; a listener that fails is dropped with a log line; a
pty nobody reads never blocks the station.
"""

from __future__ import annotations

import contextlib
import os
import re
import socket
import threading
from collections.abc import Callable, Iterator

import pytest
from station_helpers import header, runtime_from_text, valve_loop

from vcontroller.ports.console import MAX_PTY_PENDING, Console
from vcontroller.ports.transport import Hub
from vcontroller.station.runtime import StationRuntime

PROMPT = b"test station> "
GREETING = (b'* vcontroller console of station "test station": HSM off, program run, interlock '
            b"no.  Type help; lines starting with '* ' are station events.\r\n")


@pytest.fixture
def rt(tmp_path, scripts) -> StationRuntime:
    """The valve loop with an interlock limit on its position at 0.5 mm (hydraulics off)."""
    text = header(1000) + valve_loop(scripts, P=20.0, kv=10.0, pressure="HSM Pressure") + """
[[limits]]
signal = "Pos"
upper = 0.5
action = "interlock"
"""
    return runtime_from_text(tmp_path, text)


@pytest.fixture
def hub(rt: StationRuntime) -> Iterator[Hub]:
    h = Hub(log=rt.log)
    yield h
    h.close()


class Client:
    """A real TCP console client; ``until`` services the hub while it waits for bytes."""

    def __init__(self, hub: Hub, port: int) -> None:
        self.hub = hub
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=10.0)
        self.sock.setblocking(False)
        self.buf = b""

    def until(self, done: Callable[[bytes], bool], rounds: int = 2000) -> bytes:
        for _ in range(rounds):
            self.hub.service(0.005)
            try:
                data = self.sock.recv(1 << 16)
            except BlockingIOError:
                data = b""
            self.buf += data
            if done(self.buf):
                out, self.buf = self.buf, b""
                return out
        pytest.fail(f"the console never sent what was expected; got {self.buf!r}")

    def ends_with(self, tail: bytes) -> bytes:
        return self.until(lambda b: b.endswith(tail))

    def send(self, line: str) -> None:
        self.sock.sendall(line.encode() + b"\r\n")

    def close(self) -> None:
        self.sock.close()


def tcp_console(hub: Hub, rt: StationRuntime) -> Console:
    return Console(hub, rt, "tcp:0", log=rt.log)


def test_a_session_is_greeted_with_the_station_name_and_a_prompt(hub, rt) -> None:
    con = tcp_console(hub, rt)
    c = Client(hub, con.port)
    assert c.ends_with(PROMPT) == GREETING + PROMPT
    c.send("read Pos")
    assert c.ends_with(PROMPT) == b'"Pos" = 0.0 ok\r\nOK\r\n' + PROMPT
    c.send("")  # Enter on an empty line: the prompt again
    assert c.ends_with(PROMPT) == PROMPT
    c.send("prompt off")
    assert c.ends_with(b"\r\n") == b"OK prompt off\r\n"
    c.send("read Pos")
    assert c.ends_with(b"OK\r\n") == b'"Pos" = 0.0 ok\r\nOK\r\n'
    c.send("prompt on")
    assert c.ends_with(PROMPT) == b"OK prompt on\r\n" + PROMPT
    c.send("quit")
    assert c.until(lambda b: b.endswith(b"OK bye\r\n")) == b"OK bye\r\n"
    c.close()


def test_events_reach_every_session_as_they_happen(hub, rt) -> None:
    con = tcp_console(hub, rt)
    a = Client(hub, con.port)
    a.ends_with(PROMPT)
    b = Client(hub, con.port)
    b.ends_with(PROMPT)
    got = a.ends_with(PROMPT)  # a is told that b came in
    assert re.fullmatch(rb"\r\n\* console: 127\.0\.0\.1:\d+ connected\r\n" + PROMPT, got), got
    b.send("prompt off")
    b.ends_with(b"OK prompt off\r\n")

    # hydraulics: a asks, the ticks bring the pressure up, both hear of it
    a.send("hsm high")
    assert a.ends_with(PROMPT) == b"OK HSM high requested (now off)\r\n" + PROMPT
    rt.run(1)  # turn-on time 0: the HSM reaches high in the next tick (tick 0)
    assert a.ends_with(PROMPT) == (b"\r\n* HSM high at tick 0 (t = 0.000000 s)\r\n" + PROMPT)
    assert b.ends_with(b"\r\n") == b"* HSM high at tick 0 (t = 0.000000 s)\r\n"

    # a limit trips and interlocks the station: both see it on the tick it happens
    a.send('setpoint "Ch" 1.0')
    reply = a.ends_with(PROMPT)
    assert reply.startswith(b"OK setpoint 1.0 mm, added to the program command (0.0 mm now): "
                            b"command 1.0 mm\r\n"), reply
    for _ in range(1000):
        rt.run(1)
        if rt.interlocks():
            break
    tick = rt.tick - 1  # the tick just run
    event = (f'* limit limits[0]: "Pos" crossed its upper limit 0.5 -> interlock at tick '
             f"{tick} (t = {tick / rt.system_rate:.6f} s)").encode()
    event += b"; HSM off"  # the interlock dropped the hydraulics
    assert b.until(lambda buf: b"\r\n" in buf) == event + b"\r\n"
    assert a.ends_with(PROMPT) == b"\r\n" + event + b"\r\n" + PROMPT

    # what a port reports (a hybrid client connecting) reaches every session too
    rt.notify("genericclient (tcp 8090): 127.0.0.1:40000 connected")
    line = b"* genericclient (tcp 8090): 127.0.0.1:40000 connected\r\n"
    assert a.ends_with(PROMPT) == b"\r\n" + line + PROMPT
    assert b.ends_with(b"\r\n") == line

    # an event a command raises comes after that command's reply, in its own session
    a.send('limit "Pos" upper 1.0')  # the hydraulics are off: move the limit, not the piston
    a.ends_with(PROMPT)
    a.send("prompt off")
    a.ends_with(b"OK prompt off\r\n")
    a.send("reset")
    assert a.ends_with(b"interlocked\r\n") == (
        b"OK interlock reset\r\n* interlock reset: the station is no longer interlocked\r\n")
    assert b.ends_with(b"\r\n") == b"* interlock reset: the station is no longer interlocked\r\n"
    a.close()
    b.close()


def test_a_failing_listener_is_dropped_and_the_station_goes_on(hub, rt) -> None:
    heard: list[str] = []

    def broken(message: str) -> None:
        raise RuntimeError("listener bug")

    rt.add_listener(broken)
    rt.add_listener(heard.append)
    rt.request_hsm("high")
    rt.run(2)
    rt.request_hsm("off")
    rt.run(2)
    assert heard == ["HSM high at tick 0 (t = 0.000000 s)", "HSM off at tick 2 (t = 0.002000 s)"]
    assert any("event listener" in m and "listener bug" in m for m in rt.log), rt.log
    assert broken not in rt._listeners and rt.hsm_state() == "off"


def test_a_pty_nobody_reads_never_blocks_the_station(hub, rt) -> None:
    """Events keep coming after the far end of the pty has stopped reading: the console drops
    what the pty has no room for (with a log line) instead of waiting for it."""
    con = Console(hub, rt, "pty", log=rt.log)
    far = os.open(con.name, os.O_RDWR | os.O_NOCTTY)
    os.write(far, b"prompt off\r\n")  # a pty's session starts with its first line
    os.set_blocking(far, False)
    got = b""
    for _ in range(2000):
        hub.service(0.005)
        with contextlib.suppress(BlockingIOError):
            got += os.read(far, 4096)
        if got.endswith(b"OK prompt off\r\n"):
            break
    assert got == GREETING + b"OK prompt off\r\n"
    os.close(far)  # nobody reads from here on (the station keeps its end open)

    def flood() -> None:
        for i in range(4 * MAX_PTY_PENDING // 40):
            con.broadcast(f"event {i:06d} for a pty nobody reads")
            hub.service(0.0)

    worker = threading.Thread(target=flood, daemon=True)
    worker.start()
    worker.join(120.0)  # a watchdog, not a speed limit: a blocking write would wait forever
    assert not worker.is_alive(), "the console blocked on a pty nobody reads"
    assert any("nobody is reading; dropping" in m for m in rt.log), rt.log


def test_a_hybrid_client_connecting_is_pushed_to_the_console(hub, rt) -> None:
    """The port server tells the station's listeners when a hybrid client comes in."""
    from vcontroller.ports.server import open_ports
    from vcontroller.station.config import DofCfg, PortCfg

    con = tcp_console(hub, rt)
    a = Client(hub, con.port)
    a.ends_with(PROMPT)
    (port,) = open_ports(hub, rt, [PortCfg("genericclient", 0, dofs=[DofCfg("Ch", "Pos", "Pos")])],
                         rt.log)
    with socket.create_connection(("127.0.0.1", port.port), timeout=10.0):
        got = a.ends_with(PROMPT)
    assert re.fullmatch(rb"\r\n\* port \d+ \(genericclient/tcp\): 127\.0\.0\.1:\d+ connected\r\n"
                        + PROMPT, got), got
    a.close()
