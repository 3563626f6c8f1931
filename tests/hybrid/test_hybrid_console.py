"""issue #4 §6: the station console, over a real pty and over TCP.

``vcontroller run … --console pty`` creates a pseudo-terminal and prints ``console pty
/dev/pts/N``; pyserial opens it as a serial port, as a handset, miniterm or a LabVIEW VISA
client would.  ``--console tcp:0`` serves the same commands on a free TCP port and prints
``console tcp PORT``.  Every command is checked for its real effect on the running station:
hydraulics (HSM Pressure), interlocks and reset, setpoints, ramps, control modes, limits,
auto offset, and the replies to bad commands.

The pty test runs stations/uniaxial.toml on the real-time clock (``--strategy sleep``): a
setpoint or a hydraulic pressure change then happens over wall-clock ticks, as on a real
controller, and the test polls for it without any assertion on wall time.  The TCP test runs
stations/ideal.toml on the fast clock, where values are exact.  The pty and the first TCP test
go through ``vcontroller run``; the hostile-value and setpoint tests serve the console from the
test process (``Station.serve(console="tcp:0")``, docs/python-api.md).
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterator

import pytest
import serial
from hybrid_helpers import (
    IDEAL,
    UNIAXIAL,
    ConsoleLink,
    InProcessStation,
    Station,
    connect,
    matvec,
)

STATUS = re.compile(
    r"time (\S+) s  HSM (off|low|high)  program (run|hold|stop)  interlock (yes|no)$"
)


def status(con: ConsoleLink) -> dict[str, str]:
    out = con.ok("status")
    m = STATUS.match(out[0])
    assert m, out
    lines = {"time": m.group(1), "hsm": m.group(2), "program": m.group(3), "interlock": m.group(4)}
    for line in out[1:-1]:
        ch = re.match(r'channel "(.+?)" mode (\S+): command (\S+) feedback "(.+?)" (\S+)', line)
        assert ch, line
        lines[ch.group(1)] = ch.group(2)
    return lines


def wait_status(con: ConsoleLink, key: str, value: str, timeout: float = 60.0) -> dict:
    import time

    deadline = time.monotonic() + timeout
    st = status(con)
    while st[key] != value and time.monotonic() < deadline:
        time.sleep(0.02)
        st = status(con)
    assert st[key] == value, st
    return st


@pytest.fixture(scope="module")
def pty_station() -> Iterator[Station]:
    st = Station(
        UNIAXIAL,
        "--no-ports",
        "--console",
        "pty",
        "--strategy",
        "sleep",
        clock="realtime",
        port=None,
        wait_for=("console pty",),
        # swivel friction cut to 1 % (fc 25 N, fs 37.5 N): these tests are about the console;
        # a full LuGre swivel (3.75 kN) sticks wherever a stall of this shared machine leaves
        # it, which moved the force readings by kilonewtons from run to run
        sets=['calculated["Swivel friction"].params.fc=0.025',
              'calculated["Swivel friction"].params.fs=0.0375'],
    )
    yield st
    st.stop()


@pytest.fixture
def pty(pty_station: Station) -> Iterator[ConsoleLink]:
    assert re.fullmatch(r"/dev/pts/\d+", pty_station.console_pty), pty_station.console_pty
    port = serial.Serial(pty_station.console_pty, baudrate=115200, timeout=30.0)
    link = ConsoleLink.serial(port)
    yield link
    link.close()


def test_pty_console_reads_the_station(pty_station: Station, pty: ConsoleLink) -> None:
    pty_station.wait_log(rf"console: pty {re.escape(pty_station.console_pty)}$")
    assert pty.wait_read("HSM Pressure", lambda p: p == 1.0) == 1.0  # start-up: off->low->high
    st = wait_status(pty, "hsm", "high")
    assert st["program"] == "run" and st["interlock"] == "no" and st["Ch 1"] == "Displacement"
    signals = pty.ok("signals")
    assert any(re.fullmatch(r'"Ch 1 Displacement" \S+ mm \[-250, 250\] ok', s) for s in signals)
    assert any(re.fullmatch(r'"Ch 1 Force" \S+ kN \[-500, 500\] ok', s) for s in signals)
    assert any(s.startswith('"HSM Pressure" 1.0 ') for s in signals)
    t1 = float(status(pty)["time"])
    t2 = pty.wait_read("Time", lambda t: t > t1)  # real time: the station ticks by itself
    assert t2 > t1
    help_text = "\n".join(pty.ok("help"))
    for cmd in (
        "status",
        "signals",
        "read",
        "hsm",
        "reset",
        "setpoint",
        "mode",
        "limits",
        "autooffset",
    ):
        assert cmd in help_text
    assert pty.ok("channels")[0] == (
        '"Ch 1" active Displacement: Displacement <- "Ch 1 Displacement", Force <- "Ch 1 Force"'
    )
    for bad, why in [
        ("frobnicate", "unknown command 'frobnicate'"),
        ('read "No Such Signal"', 'no signal "No Such Signal"'),
        ('setpoint "Ch 1" abc', "'abc' is not a number"),
        ("hsm medium", "HSM state must be off, low or high"),
        ('mode "Ch 1" Velocity', 'has no control mode "Velocity"'),
        ('read "unterminated', "cannot read the line"),
    ]:
        out = pty.cmd(bad)
        assert out[-1].startswith("ERR") and why in out[-1], (bad, out)


def test_pty_console_commands_act_on_the_station(pty_station: Station, pty: ConsoleLink) -> None:
    pty.wait_read("HSM Pressure", lambda p: p == 1.0)
    # take the channel over from its cyclic command, then a setpoint moves the command
    assert re.fullmatch(r"OK ramp \d+", pty.ok('ramp "Ch 1" 0 0.5')[0])
    pty.wait_read("Ch 1 Command", lambda c: c == 0.0)
    pty.ok('setpoint "Ch 1" 2.0 1.0')
    pty.wait_read("Ch 1 Command", lambda c: c == 2.0)  # exactly: setpoint + held ramp (0)
    pty.wait_read("Ch 1 Displacement", lambda x: abs(x - 2.0) < 0.05)  # the servo follows
    # and its error settles (read a moment later, it may still be on the way: the shipped
    # tune approaches with about 0.06 mm of lag and settles within 0.01 mm)
    pty.wait_read("Ch 1 Error", lambda e: abs(e) < 0.05)
    # half a second of station time for the servo and the swivel to settle, so the readings
    # below are taken at rest
    arrived = pty.read("Time")[0]
    pty.wait_read("Time", lambda t: t > arrived + 0.5)

    # auto offset: the force reading is zeroed.  At rest the swivel's presliding friction
    # follows the servo's micrometre dither, so compare with the spread of a few readings.
    before = [pty.read("Ch 1 Force")[0] for _ in range(5)]
    assert min(before) > 1.0  # 1.19 kN/mm at 2 mm
    m = re.fullmatch(r"OK offset (\S+)", pty.ok('autooffset "Ch 1 Force"')[0])
    after = [pty.read("Ch 1 Force")[0] for _ in range(5)]
    assert m and min(before) - 1.0 < float(m.group(1)) < max(before) + 1.0
    assert abs(sum(after) / len(after)) < 1.0 < min(before)  # zeroed around its offset
    out = pty.cmd('autooffset "Ch 1 Command"')
    assert out[-1].startswith("ERR") and "not a conditioned sensor" in out[-1]
    pty.ok('offset "Ch 1 Force" 0.0')

    # limits: list them, then one that trips interlocks the station and drops the HSM
    limits = pty.ok("limits")
    assert '"Ch 1 Displacement" upper 240 interlock on' in limits
    assert '"Ch 1 Force" lower -450 station power off on' in limits
    assert '"Ch 1 Error" upper 5 program hold on' in limits
    pty.ok('limit "Ch 1 Displacement" upper 1.0')
    st = wait_status(pty, "interlock", "yes")
    pty.wait_read("HSM Pressure", lambda p: p == 0.0)
    assert st["program"] == "stop"
    cause = pty.ok("interlocks")
    # (the cause quotes the station file's limit, 240, not the 1.0 set here: reported)
    assert any('"Ch 1 Displacement" crossed its upper limit' in c for c in cause), cause
    out = pty.cmd("reset")  # still beyond the limit: stays latched
    assert out[-1].startswith("ERR still latched") and "still beyond its upper limit" in out[-1]
    out = pty.cmd("hsm low")
    assert out[-1].startswith("ERR") and "interlocked" in out[-1]
    pty.ok('limit "Ch 1 Displacement" upper 240')
    assert pty.ok("reset") == ["OK interlock reset"]
    assert status(pty)["interlock"] == "no"
    assert '"Ch 1 Displacement" upper 240 interlock on' in pty.ok("limits")

    # hydraulics: low, high, off, and back (turn-on time 0.5 s per stage)
    assert pty.ok("hsm low")[0].startswith("OK HSM low requested")
    assert pty.wait_read("HSM Pressure", lambda p: p == 0.3) == 0.3
    wait_status(pty, "hsm", "low")
    pty.ok("hsm high")
    pty.wait_read("HSM Pressure", lambda p: p == 1.0)
    wait_status(pty, "hsm", "high")
    pty.ok("hsm off")
    pty.wait_read("HSM Pressure", lambda p: p == 0.0)
    wait_status(pty, "hsm", "off")
    pty.ok("hsm low")
    pty.wait_read("HSM Pressure", lambda p: p == 0.3)
    pty.ok("hsm high")
    pty.wait_read("HSM Pressure", lambda p: p == 1.0)
    pty.ok("run")
    assert status(pty)["program"] == "run"

    # control mode: bumpless switch to force control (the command jumps to the force it
    # measures at that moment, and stays there) and back
    mark = pty_station.mark()
    pty.ok('mode "Ch 1" Force')
    assert status(pty)["Ch 1"] == "Force"
    assert pty.ok("channels")[0].startswith('"Ch 1" active Force:')
    line = pty_station.wait_log(
        r'control channel "Ch 1": control mode Force \(command ', since=mark
    )[0]
    m = re.search(r"-> (\S+), its feedback\)", line)
    assert m, line
    assert pty.read("Ch 1 Command")[0] == pytest.approx(float(m.group(1)), rel=1e-5, abs=1e-5)
    pty.ok('mode "Ch 1" Displacement')
    assert status(pty)["Ch 1"] == "Displacement"
    pty.wait_read("Ch 1 Displacement", lambda x: abs(x - pty.read("Ch 1 Command")[0]) < 0.1)
    pty_station.wait_log(r'limit .*"Ch 1 Displacement" crossed its upper limit .*-> interlock')
    assert pty_station.alive()


K = [[40.0, -10.0], [5.0, 25.0]]


def test_tcp_console_on_the_fast_clock() -> None:
    """tcp:0 prints the chosen port; on the ideal station every effect is exact."""
    with Station(
        IDEAL,
        "--no-ports",
        "--console",
        "tcp:0",
        port=None,
        sets=[f"specimen.stiffness={json.dumps(K)}"],
        wait_for=("console tcp",),
    ) as st:
        assert st.console_tcp
        st.wait_log(rf"console: listening on 127\.0\.0\.1:{st.console_tcp}$")
        con = ConsoleLink.tcp(st.console_tcp)
        s = status(con)
        assert (s["hsm"], s["program"], s["interlock"]) == ("high", "run", "no")
        assert [s[f"DOF {i}"] for i in range(1, 3)] == ["Displacement"] * 2
        assert "DOF 3" not in s  # the 2x2 stiffness makes a 2-channel station
        assert con.ok('ramp "DOF 1" 3.5 0.1')[0].startswith("OK ramp ")
        assert con.ok('ramp "DOF 2" -1.25 0.05')[0].startswith("OK ramp ")
        d = con.read("DOF 1 Displacement", "DOF 2 Displacement")
        assert d == [3.5, -1.25]  # the fast clock ran exactly the ticks the ramps needed
        assert con.read("DOF 1 Force", "DOF 2 Force") == matvec(K, d)
        ticks = con.read("System Tick Count")[0]
        assert 102 + 51 <= ticks <= 102 + 51 + 2  # only the demanded time passed (+ start-up)
        con.ok("hsm off")
        assert con.read("HSM Pressure") == [0.0]
        assert status(con)["hsm"] == "off"
        con.ok("hsm low")
        assert con.read("HSM Pressure") == [0.3]
        con.ok("hsm high")
        assert con.read("HSM Pressure") == [1.0]
        assert con.ok("limits") == ["none", "OK"]
        assert con.ok("reset") == ["OK interlock reset"]
        out = con.cmd('autooffset "DOF 1 Force"')
        assert out[-1].startswith("ERR") and "not a conditioned sensor" in out[-1]
        con.ok('mode "DOF 1" Displacement')
        out = con.cmd('mode "DOF 1" Force')
        assert out[-1].startswith("ERR") and 'has no control mode "Force"' in out[-1]
        mark = st.mark()
        con.send(b"x" * 5000)  # no end of line in sight: that client is dropped
        st.wait_log(r"console: 127\.0\.0\.1:\d+ closed: line longer than 4096 bytes$", since=mark)
        con.close()
        con = ConsoleLink.tcp(st.console_tcp)  # the console keeps serving
        assert con.read("DOF 1 Command") == [3.5]
        assert con.cmd("quit") == ["OK bye"]
        con.close()
        st.wait_log(r"console: 127\.0\.0\.1:\d+ closed: quit")
        assert st.alive()


def test_hostile_values_are_refused_and_the_console_stays_up() -> None:
    """Non-finite values, values beyond full scale and values so large they overflow are
    refused with the reason; the station keeps its command and keeps serving."""
    with InProcessStation(IDEAL, "--no-ports", "--console", "tcp:0", port=None,
                          wait_for=("console tcp",)) as st:
        assert st.console_tcp
        with connect(st.console_tcp) as sock, sock.makefile("rb") as f:  # what a person sees
            greeting = f.readline()
            assert greeting == (b'* vcontroller console of station "Ideal virtual test system": '
                                b"HSM high, program run, interlock no.  Type help; lines "
                                b"starting with '* ' are station events.\r\n")
            sock.sendall(b"prompt off\r\n")
            assert f.readline() == b"Ideal virtual test system> OK prompt off\r\n"
        con = ConsoleLink.tcp(st.console_tcp)
        assert con.ok('ramp "DOF 1" 3.5 0.1')[0].startswith("OK ramp ")
        for bad, why in [
            ('ramp "DOF 1" 1 1e308', "ramp time 1e+308 s is too long"),
            ('ramp "DOF 1" 1 inf', "ramp time must be a finite number (got inf)"),
            ('ramp "DOF 1" 1e308 0.1', 'ramp target for "DOF 1" 1e+308 is beyond the full '
             'scale of "DOF 1 Displacement" (Displacement mode) [-1e+15, 1e+15]'),
            ('ramp "DOF 1" -inf 0.1', 'ramp target for "DOF 1" must be a finite number'),
            ('setpoint "DOF 1" inf', 'setpoint for "DOF 1" must be a finite number'),
            ('setpoint "DOF 1" 1e308', "is beyond the full scale"),
            ('setpoint "DOF 1" 1 -2', "setpoint time must not be negative"),
            ('setpoint "DOF 1" 1 1e308', "setpoint time 1e+308 s is too long"),
            ('gains "DOF 1" P=inf', "gain P must be a finite number"),
            ('gains "DOF 1" P=1e308', "gain P 1e+308 is beyond"),
            ('gains "DOF 1" P=2 Q=1', "unknown gain Q"),
        ]:
            out = con.cmd(bad)
            assert len(out) == 1 and out[0].startswith("ERR") and why in out[0], (bad, out)
        assert con.read("DOF 1 Command", "DOF 1 Displacement") == [3.5, 3.5]
        status_line = con.ok("status")[1]
        assert status_line.endswith("(setpoint 0.0 + program 3.5)"), status_line
        assert st.alive()


def test_setpoint_adds_to_the_running_sine_and_the_trip_shows_on_the_console() -> None:
    """docs/console.md: a setpoint is added to the program command, as on the 793.  On the
    uniaxial station's running sine a 20 mm setpoint moves the command by 20 mm, the error
    detector (5 mm, program hold) trips, and the console is told as it happens."""
    with InProcessStation(UNIAXIAL, "--no-ports", "--console", "tcp:0", port=None,
                          wait_for=("console tcp",)) as st:
        assert st.console_tcp
        con = ConsoleLink.tcp(st.console_tcp)
        con.ok("status")
        (reply,) = con.ok('setpoint "Ch 1" 20')
        m = re.fullmatch(r"OK setpoint 20\.0 mm, added to the program command \((\S+) mm now\): "
                         r"command (\S+) mm", reply)
        assert m, reply
        assert float(m.group(2)) == 20.0 + float(m.group(1))
        out = con.ok("status")
        assert STATUS.match(out[0]).group(3) == "hold", out  # the error detector held it
        ch = re.search(r"command (\S+) .*\(setpoint (\S+) \+ program (\S+)\)$", out[1])
        assert ch, out
        assert float(ch.group(2)) == 20.0
        assert float(ch.group(1)) == float(ch.group(2)) + float(ch.group(3))
        assert any(re.fullmatch(r'\* limit limits\[2\]: "Ch 1 Error" crossed its upper limit 5 '
                                r"-> program hold at tick \d+ \(t = \S+ s\)", e)
                   for e in con.events), con.events
        help_text = "\n".join(con.ok("help"))
        assert "ADDED to the program command: command = setpoint + program" in help_text
        assert con.cmd('limit "Ch 1 Displacement" upper inf') == [
            'ERR upper limit of "Ch 1 Displacement" must be a finite number (got inf)']
        assert con.cmd('ramp "Ch 1" 1 1e308') == [
            "ERR ramp time 1e+308 s is too long (at most 8.79609e+12 s, 9.0072e+15 ticks)"]
        assert '"Ch 1 Displacement" upper 240 interlock on' in con.ok("limits")
        assert st.alive()
