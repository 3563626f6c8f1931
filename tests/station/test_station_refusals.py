"""Refused StationControl operations leave the station exactly as it was.

Every operation a port, the console or the Python API asks of a running station checks all
of its arguments before it changes anything: a value must be a finite number, a command
(ramp target, setpoint) within its active mode's feedback full scale, a limit within its
signal's full scale, a time not negative and short enough to count in ticks, a gain no larger
than ``LARGEST``.  A refusal is a StationError with the reason, and the station's state (every
slot of the tick function, the ramps and setpoint changes under way, the interlock causes)
is the same before and after it: a refused ``set_limit(..., enabled=False)`` must not have
switched the safety limit off on its way to refusing.

The stations are the shipped station files, built in process as ``vcontroller run`` builds
them: stations/uniaxial.toml (full scales ±250 mm and ±500 kN, three limit detectors, two
conditioned sensors) and stations/ideal.toml (six channels, full scale ±1e15).
"""

from __future__ import annotations

import copy
import math
from collections.abc import Iterator

import pytest
from station_helpers import STATIONS, make_runtime

from vcontroller.station.control import StationError
from vcontroller.station.runtime import LARGEST, StationRuntime


def state(rt: StationRuntime) -> str:
    """Everything a refusal could change, as text (NaN compares equal to itself in a repr)."""
    return repr((rt.S, rt.tick, rt._ramp_seq, sorted(rt._ramps.items()), rt._ramp_end,
                 rt._sp_end, rt._causes, rt.trip_count))


@pytest.fixture(scope="module")
def uniaxial_running() -> StationRuntime:
    rt = make_runtime(STATIONS / "uniaxial.toml")
    rt.start()
    rt.run(int(1.2 * rt.system_rate))  # hydraulics high, the sine running
    assert rt.hsm_state() == "high" and rt.program_state() == "run"
    return rt


@pytest.fixture
def uniaxial(uniaxial_running: StationRuntime) -> Iterator[StationRuntime]:
    """The running uniaxial station, put back as it was after each test (a test that finds a
    refusal changing something must not pass that change on to the next one)."""
    rt = uniaxial_running
    saved = copy.deepcopy((rt.S, rt.tick, rt._ramp_seq, rt._ramps, rt._ramp_end, rt._sp_end,
                           rt._causes, rt.trip_count))
    yield rt
    S, rt.tick, rt._ramp_seq, rt._ramps, rt._ramp_end, rt._sp_end, rt._causes, rt.trip_count = (
        copy.deepcopy(saved))
    rt.S[:] = S  # in place: readers hold the list itself


@pytest.fixture(scope="module")
def ideal() -> StationRuntime:
    # three DOFs: the ideal station has as many channels as its stiffness has rows
    k3 = "specimen.stiffness=[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]"
    rt = make_runtime(STATIONS / "ideal.toml", [k3])
    rt.start()
    rt.run(200)
    return rt


CH = "Ch 1"
DISP = "Ch 1 Displacement"
UNIAXIAL_REFUSALS = [
    # (what, call, words of the message)
    ("negative ramp time", lambda rt: rt.ramp({CH: 1.0}, -0.5), "must not be negative"),
    ("NaN ramp time", lambda rt: rt.ramp({CH: 1.0}, math.nan), "finite number"),
    ("infinite ramp time", lambda rt: rt.ramp({CH: 1.0}, math.inf), "finite number"),
    ("overflowing ramp time", lambda rt: rt.ramp({CH: 1.0}, 1e308), "too long"),
    ("NaN ramp target", lambda rt: rt.ramp({CH: math.nan}, 0.1), "finite number"),
    ("infinite ramp target", lambda rt: rt.ramp({CH: math.inf}, 0.1), "finite number"),
    ("ramp target of 1e308", lambda rt: rt.ramp({CH: 1e308}, 0.1),
     f'beyond the full scale of "{DISP}" (Displacement mode) [-250, 250]'),
    ("ramp target beyond the stroke", lambda rt: rt.ramp({CH: 250.5}, 0.1), "[-250, 250]"),
    ("ramp of an unknown channel", lambda rt: rt.ramp({"Ch 9": 1.0}, 0.1),
     'no control channel "Ch 9"'),
    ("NaN setpoint", lambda rt: rt.set_setpoint(CH, math.nan), "finite number"),
    ("infinite setpoint", lambda rt: rt.set_setpoint(CH, math.inf), "finite number"),
    ("setpoint beyond full scale", lambda rt: rt.set_setpoint(CH, -300.0), "[-250, 250]"),
    ("negative setpoint time", lambda rt: rt.set_setpoint(CH, 1.0, -1.0), "must not be negative"),
    ("setpoint time of 1e308", lambda rt: rt.set_setpoint(CH, 1.0, 1e308), "too long"),
    ("setpoint of an unknown channel", lambda rt: rt.set_setpoint("Ch 9", 1.0),
     'no control channel "Ch 9"'),
    ("infinite gain", lambda rt: rt.set_gains(CH, P=math.inf), "gain P must be a finite"),
    ("NaN gain", lambda rt: rt.set_gains(CH, I=math.nan), "gain I must be a finite"),
    ("gain of 1e308", lambda rt: rt.set_gains(CH, P=1e308), "gain P 1e+308 is beyond"),
    ("a good gain with an unknown one", lambda rt: rt.set_gains(CH, P=3.0, Q=1.0),
     "unknown gain Q"),
    ("a good gain with an infinite one", lambda rt: rt.set_gains(CH, P=3.0, D=-math.inf),
     "gain D must be a finite"),
    ("gains of an unknown channel", lambda rt: rt.set_gains("Ch 9", P=1.0), "no control channel"),
    ("unknown control mode", lambda rt: rt.set_control_mode(CH, "Velocity"),
     'no control mode "Velocity"'),
    ("bad limit action, switching it off", lambda rt: rt.set_limit(
        DISP, "upper", 1.0, action="indicate", enabled=False), "needs a station file change"),
    ("limit at inf", lambda rt: rt.set_limit(DISP, "upper", math.inf), "finite number"),
    ("limit at NaN, switching it off", lambda rt: rt.set_limit(DISP, "lower", math.nan,
                                                               enabled=False), "finite number"),
    ("limit beyond full scale", lambda rt: rt.set_limit("Ch 1 Force", "lower", -501.0),
     'the full scale of "Ch 1 Force" [-500, 500]'),
    ("limit of 1e308 on a signal without full scale",
     lambda rt: rt.set_limit("Ch 1 Error", "upper", 1e308), f"[{-LARGEST:g}, {LARGEST:g}]"),
    ("upper limit below the lower", lambda rt: rt.set_limit(DISP, "upper", -245.0),
     "must be above the lower limit -240"),
    ("lower limit above the upper", lambda rt: rt.set_limit("Ch 1 Error", "lower", 6.0),
     "must be below the upper limit 5"),
    ("limit of another kind", lambda rt: rt.set_limit(DISP, "middle", 1.0), "upper"),
    ("limit on a signal without a detector", lambda rt: rt.set_limit("Ch 1 Command", "upper",
                                                                     1.0), "no upper limit"),
    ("enabled not a bool", lambda rt: rt.set_limit(DISP, "upper", 1.0, enabled="no"),
     "true or false"),
    ("infinite offset", lambda rt: rt.set_offset("Ch 1 Force", math.inf), "finite number"),
    ("NaN offset", lambda rt: rt.set_offset("Ch 1 Force", math.nan), "finite number"),
    ("offset beyond half the full scale", lambda rt: rt.set_offset("Ch 1 Force", 250.5),
     "beyond half the full scale"),
    ("offset of a signal without a sensor", lambda rt: rt.set_offset("Ch 1 Command", 1.0),
     "not a conditioned sensor"),
    ("auto offset of a signal without a sensor", lambda rt: rt.auto_offset("Ch 1 Error"),
     "not a conditioned sensor"),
    ("unknown HSM state", lambda rt: rt.request_hsm("medium"), "off, low or high"),
    ("unknown program state", lambda rt: rt.set_program_state("pause"), "run, hold or stop"),
]


@pytest.mark.parametrize("call,words", [(c, w) for _, c, w in UNIAXIAL_REFUSALS],
                         ids=[what for what, _, _ in UNIAXIAL_REFUSALS])
def test_a_refusal_leaves_the_station_as_it_was(uniaxial: StationRuntime, call, words) -> None:
    before = state(uniaxial)
    with pytest.raises(StationError) as exc:
        call(uniaxial)
    assert words in str(exc.value)
    assert state(uniaxial) == before
    uniaxial.run(3)  # and it keeps running: nothing was left half set for the next ticks
    assert uniaxial.interlocks() == [] and uniaxial.hsm_state() == "high"


def test_the_refused_limit_stays_on_and_still_trips(tmp_path) -> None:
    """The refused ``set_limit(..., action=..., enabled=False)`` once moved the threshold and
    switched the detector off before it raised; the detector must still guard its 240 mm."""
    rt = make_runtime(STATIONS / "uniaxial.toml")
    rt.start()
    rt.run(rt.system_rate)
    with pytest.raises(StationError):
        rt.set_limit(DISP, "upper", 300.0, action="indicate", enabled=False)
    (upper,) = [lim for lim in rt.limits() if lim.signal == DISP and lim.kind == "upper"]
    assert (upper.value, upper.enabled, upper.action) == (240.0, True, "interlock")
    rt.set_limit("Ch 1 Error", "upper", 5.0, enabled=False)  # the error detector would hold
    rt.ramp({CH: 245.0}, 2.0)  # within full scale, beyond the limit
    rt.run(3 * rt.system_rate)
    assert any(f'"{DISP}" crossed its upper limit 240 -> interlock' in c
               for c in rt.interlocks()), rt.log


def test_the_checks_let_legal_values_through() -> None:
    """The positive control: the same operations at legal values do change the station, and a
    command at the full scale itself is legal."""
    rt = make_runtime(STATIONS / "uniaxial.toml")
    rt.start()
    rt.run(rt.system_rate)
    rt.set_limit("Ch 1 Error", "upper", 5.0, enabled=False)  # a command step would hold
    before = state(rt)
    rid = rt.ramp({CH: 250.0}, 0.0)
    assert state(rt) != before
    rt.run(1)
    assert rt.ramp_done(rid) and rt.read(["Ch 1 Command"]) == [250.0]
    rt.ramp({CH: 0.0}, 0.0)
    rt.set_setpoint(CH, -250.0)
    rt.run(1)
    assert rt.command_parts(CH) == (-250.0, 0.0)  # the command is setpoint + program
    assert rt.read(["Ch 1 Command"]) == [-250.0]
    rt.set_setpoint(CH, 0.0, 0.5)
    rt.set_gains(CH, P=1.5, I=0.0, D=0.0, F=0.0)
    rt.set_limit("Ch 1 Error", "upper", 6.0, enabled=True)
    rt.set_offset("Ch 1 Force", 0.0)
    rt.run(rt.system_rate)
    assert rt.command_parts(CH) == (0.0, 0.0)
    assert rt.read(["Ch 1 Command"]) == [0.0]
    assert ('"Ch 1 Error" upper 6.0 on' in
            [f'"{lim.signal}" {lim.kind} {lim.value} {"on" if lim.enabled else "off"}'
             for lim in rt.limits()])


def test_a_refused_ramp_of_several_channels_starts_none(ideal: StationRuntime) -> None:
    """One bad target in a multi-channel ramp: no channel ramps, no ramp id is used."""
    before = state(ideal)
    for bad in (math.nan, math.inf, -math.inf, 1e16, 1e308):
        with pytest.raises(StationError) as exc:
            ideal.ramp({"DOF 1": 1.0, "DOF 2": 2.0, "DOF 3": bad}, 0.1)
        assert '"DOF 3"' in str(exc.value)
        assert state(ideal) == before
    with pytest.raises(StationError):
        ideal.ramp({"DOF 1": 1.0, "DOF 7": 2.0}, 0.1)
    assert state(ideal) == before
    rid = ideal.ramp({"DOF 1": 1e15, "DOF 2": -1e15}, 0.0)  # the full scale: legal
    ideal.run(1)
    assert ideal.ramp_done(rid)
    assert ideal.read(["DOF 1 Command", "DOF 2 Command"]) == [1e15, -1e15]
