"""Command sources (flextest-793.md §2.8): ramp, segments, cyclic (sine/triangle/square, a count
of cycles), profile (CSV), external; the setpoint with a ramp time; hold and stop freeze them.

The expected commands are closed forms of the time t_k = k / rate of tick k (the generator's
clock starts at 0 on the first tick): a linear ramp, np.interp through the points, the sine
A·sin(2π·f·t), a triangle and a square of the same phase built from the cycle fraction.
"""

from __future__ import annotations

import numpy as np
import pytest
from station_helpers import header, runtime_from_text, trace

RATE = 1000


def station(tmp_path, command: str, rate: int = RATE, setpoint: float = 0.0, sets=None,
            extra: str = ""):
    text = header(rate) + f"""
[[signals]]
name = "Fb"

[[channels]]
name = "Ch"
setpoint = {setpoint!r}
  [[channels.modes]]
  name = "M"
  feedback = "Fb"
  [channels.command]
{command}
{extra}"""
    return runtime_from_text(tmp_path, text, sets)


def commands(rt, n: int) -> np.ndarray:
    return trace(rt, n, ["Ch Command"])[:, 0]


def test_ramp_reaches_its_target_at_the_end_of_its_time(tmp_path):
    rt = station(tmp_path, 'type = "ramp"\ntarget = 2.5\ntime = 0.4', setpoint=1.0)
    c = commands(rt, 600)
    k = np.arange(600)
    np.testing.assert_allclose(c, 1.0 + 2.5 * np.minimum((k + 1) / 400, 1.0), rtol=0, atol=1e-12)
    assert c[399] == 3.5 and np.all(c[399:] == 3.5)


def test_ramp_operation_from_the_current_command(tmp_path):
    """StationControl.ramp: the command goes from where it is to the target (in command units,
    setpoint included) in ramp_time; ramp_done says when."""
    rt = station(tmp_path, 'type = "none"', setpoint=1.0)
    rt.run(10)
    rid = rt.ramp({"Ch": 3.0}, 0.25)
    assert not rt.ramp_done(rid)
    c = commands(rt, 300)
    k = np.arange(300)
    np.testing.assert_allclose(c, 1.0 + 2.0 * np.minimum((k + 1) / 250, 1.0), atol=1e-12)
    assert rt.ramp_done(rid)
    rid = rt.ramp({"Ch": -1.0}, 0.0)  # zero time: one tick
    assert commands(rt, 1)[0] == -1.0 and rt.ramp_done(rid)


def test_segments_from_zero(tmp_path):
    rt = station(tmp_path, 'type = "segments"\nsegments = [[2.0, 0.5], [2.0, 0.25], [-1.0, 0.25]]')
    c = commands(rt, 1300)
    t = np.arange(1300) / RATE
    exp = np.interp(t, [0.0, 0.5, 0.75, 1.0], [0.0, 2.0, 2.0, -1.0])
    np.testing.assert_allclose(c, exp, atol=1e-12)
    assert np.all(c[1000:] == -1.0)  # holds the last level


def test_points_table(tmp_path):
    rt = station(tmp_path, 'type = "segments"\npoints = [[0.0, 1.0], [0.2, -1.0], [0.6, 3.0]]')
    c = commands(rt, 700)
    t = np.arange(700) / RATE
    np.testing.assert_allclose(c, np.interp(t, [0.0, 0.2, 0.6], [1.0, -1.0, 3.0]), atol=1e-12)


def test_repeated_segments_play_again(tmp_path):
    rt = station(tmp_path, 'type = "segments"\nsegments = [[1.0, 0.5], [0.0, 0.5]]\nrepeat = true')
    c = commands(rt, 3100)
    # it comes back: the second and third passes start rising again from 0
    assert c[1000:1010].max() < 0.02 and c[1500:1520].max() > 0.98
    assert c[2500:2520].max() > 0.98 and c.min() >= 0.0 and c.max() <= 1.0


@pytest.mark.parametrize("f", [2.0, 7.3])
def test_cyclic_sine_triangle_square(tmp_path, f):
    amp = 3.0
    n = 1000
    t = np.arange(n) / RATE
    phase = (f * t) % 1.0
    expected = {
        "sine": amp * np.sin(2 * np.pi * f * t),
        "triangle": amp * np.where(phase < 0.25, 4 * phase,
                                   np.where(phase < 0.75, 2 - 4 * phase, 4 * phase - 4)),
        "square": amp * np.where(phase < 0.5, 1.0, -1.0),
    }
    for shape, exp in expected.items():
        rt = station(tmp_path, f'type = "cyclic"\nshape = "{shape}"\namplitude = {amp}\n'
                     f"frequency = {f}")
        c = commands(rt, n)
        if shape == "square":  # away from the switching instants (a tie there is either side)
            edge = np.minimum(np.abs(phase - 0.5), np.minimum(phase, 1 - phase)) * RATE / f
            ok = edge > 1.0
            assert np.array_equal(c[ok], exp[ok])
            assert set(np.unique(c)) <= {amp, -amp}
        else:
            np.testing.assert_allclose(c, exp, atol=1e-9 * amp)


def test_cyclic_count_of_cycles_then_back_to_the_setpoint(tmp_path):
    f, cycles = 4.0, 3
    rt = station(tmp_path, f'type = "cyclic"\nshape = "sine"\namplitude = 2.0\nfrequency = {f}\n'
                 f"cycles = {cycles}", setpoint=0.5)
    c = commands(rt, 1000)
    end = round(cycles * RATE / f)  # 750 ticks
    t = np.arange(end) / RATE
    np.testing.assert_allclose(c[:end], 0.5 + 2.0 * np.sin(2 * np.pi * f * t), atol=1e-9)
    assert np.all(c[end + 1 :] == 0.5)


def test_profile_from_a_csv_file(tmp_path):
    csv = tmp_path / "profile.csv"
    csv.write_text("time, displacement\n# a comment line\n0.0, 0.0\n0.1, 1.0\n0.3, -1.0\n"
                   "0.35, 0.5\n")
    rt = station(tmp_path, f'type = "profile"\nfile = "{csv.name}"\nscale = 2.0')
    c = commands(rt, 500)
    t = np.arange(500) / RATE
    exp = 2.0 * np.interp(t, [0.0, 0.1, 0.3, 0.35], [0.0, 1.0, -1.0, 0.5])
    np.testing.assert_allclose(c, exp, atol=1e-12)


def test_profile_file_errors_name_the_file_and_row(tmp_path):
    from vcontroller.station.config import StationConfigError

    csv = tmp_path / "bad.csv"
    csv.write_text("t, v\n0.0, 0.0\n0.1, oops\n")
    with pytest.raises(StationConfigError) as exc:
        station(tmp_path, f'type = "profile"\nfile = "{csv.name}"')
    assert "channels[0].command.file" in str(exc.value) and f"{csv}:3" in str(exc.value)
    with pytest.raises(StationConfigError) as exc:
        station(tmp_path, 'type = "profile"\nfile = "missing.csv"')
    assert "missing.csv" in str(exc.value)


def test_external_command_follows_a_signal(tmp_path):
    """type = external: command = setpoint + gain * signal; here the station's Time."""
    rt = station(tmp_path, 'type = "external"\nsignal = "Time"\ngain = 4.0', setpoint=1.0)
    c = commands(rt, 300)
    np.testing.assert_allclose(c, 1.0 + 4.0 * np.arange(300) / RATE, atol=1e-12)


def test_external_command_from_a_calculation_is_one_tick_late(tmp_path, scripts):
    """The command is made before the calculations run: a calculated source is last tick's."""
    extra = f"""
[[calculated]]
name = "Source"
script = "{scripts['linear']}"
params = {{ k = 1.0 }}
bind = {{ "In" = "System Tick Count", "Out" = "Src" }}
"""
    rt = station(tmp_path, 'type = "external"\nsignal = "Src"', extra=extra)
    c = commands(rt, 50)
    np.testing.assert_array_equal(c, np.r_[0.0, np.arange(49.0)])


def test_setpoint_with_a_ramp_time(tmp_path):
    rt = station(tmp_path, 'type = "none"', setpoint=1.0)
    rt.run(5)
    rt.set_setpoint("Ch", 3.0, ramp_time=0.2)
    c = commands(rt, 300)
    k = np.arange(300)
    exp = np.minimum(1.0 + 2.0 * (k + 1) / 200, 3.0)
    np.testing.assert_allclose(c, exp, atol=1e-9)
    assert np.all(c[200:] == 3.0)
    rt.set_setpoint("Ch", 2.0)  # no ramp time: at once
    assert commands(rt, 1)[0] == 2.0


def test_setpoint_adds_to_the_program(tmp_path):
    rt = station(tmp_path, 'type = "cyclic"\nshape = "sine"\namplitude = 1.0\nfrequency = 5.0')
    rt.set_setpoint("Ch", 10.0)
    c = commands(rt, 200)
    np.testing.assert_allclose(c, 10.0 + np.sin(2 * np.pi * 5.0 * np.arange(200) / RATE),
                               atol=1e-9)


COMMANDS = {
    "ramp": 'type = "ramp"\ntarget = 5.0\ntime = 1.0',
    "segments": 'type = "segments"\nsegments = [[5.0, 1.0]]',
    "cyclic": 'type = "cyclic"\nshape = "triangle"\namplitude = 5.0\nfrequency = 0.7',
    "profile": 'type = "profile"\npoints = [[0.0, 0.0], [1.0, 5.0]]',
}


@pytest.mark.parametrize("kind", list(COMMANDS))
@pytest.mark.parametrize("state", ["hold", "stop"])
def test_hold_and_stop_freeze_the_command_and_run_resumes_it(tmp_path, kind, state):
    ref = commands(station(tmp_path, COMMANDS[kind]), 500)  # uninterrupted
    rt = station(tmp_path, COMMANDS[kind])
    first = commands(rt, 200)
    rt.set_program_state(state)
    assert rt.program_state() == state
    frozen = commands(rt, 150)
    assert np.all(frozen == first[-1])
    assert rt.value("Hold") == (1.0 if state == "hold" else 0.0)
    assert rt.value("Run/Stop") == 0.0
    rt.set_program_state("run")
    assert rt.value("Run/Stop") == 1.0
    resumed = commands(rt, 300)
    # it carries on from where it was frozen: the uninterrupted command, 150 ticks later
    np.testing.assert_allclose(resumed, ref[200:500], atol=1e-12)
    assert np.array_equal(first, ref[:200])


def test_hold_freezes_an_operator_ramp_too(tmp_path):
    rt = station(tmp_path, 'type = "none"')
    rt.ramp({"Ch": 1.0}, 0.1)
    rt.run(50)
    held = rt.value("Ch Command")
    rt.set_program_state("hold")
    assert np.all(commands(rt, 100) == held)
    assert rt.pending_ticks() == 0  # the fast clock does not wait for a held ramp
    rt.set_program_state("run")
    c = commands(rt, 60)
    assert c[-1] == 1.0 and c[48] < 1.0
