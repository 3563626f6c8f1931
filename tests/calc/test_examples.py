"""The shipped scripts in calcs/ do what their comments (and the 793 manual) say."""

from __future__ import annotations

import math

import pytest
from calc_helpers import CALCS, run

from vcontroller.calc import compile_file
from vcontroller.calc.program import CalcProgram


def script(name: str) -> str:
    return (CALCS / "examples" / name).read_text("utf-8")


def test_stress():
    rows = run(script("stress.calc"), 1, inputs={"Axial Force": 10.0})
    assert rows == [{"Axial Stress": 0.1}]  # 10 kN / 100 mm^2
    rows = run(script("stress.calc"), 1, inputs={"Axial Force": 10.0}, params={"Area": 50.0})
    assert rows == [{"Axial Stress": 0.2}]


def test_stress_follows_the_force():
    forces = [0.0, 5.0, -20.0, 100.0]
    rows = run(script("stress.calc"), 4, inputs={"Axial Force": forces})
    assert [r["Axial Stress"] for r in rows] == [0.0, 0.05, -0.2, 1.0]


def test_strain_average():
    s1 = [0.001, 0.002, -0.004, 0.5]
    s2 = [0.003, 0.002, 0.001, 1.5]
    rows = run(script("strain_average.calc"), 4, inputs={"Strain1": s1, "Strain2": s2})
    assert [r["Ave Strain"] for r in rows] == [0.002, 0.002, -0.0015, 1.0]


@pytest.mark.parametrize("k", [0, 1, 10])
def test_running_average_of_a_step(k):
    ticks = k + 12
    step = [0.0] * k + [1.0] * (ticks - k)
    rows = run(script("running_average.calc"), ticks, rate=2048, inputs={"Aux Input A": step})
    out = [r["Aux Input B"] for r in rows]
    assert out[:k] == [0.0] * k
    assert out[k : k + 5] == [0.2, 0.4, 0.6, 0.8, 1.0]
    assert out[k + 5 :] == [1.0] * (ticks - k - 5)


def test_running_average_forgets_after_five_ticks():
    pulse = [0.0, 5.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    rows = run(script("running_average.calc"), 8, inputs={"Aux Input A": pulse})
    assert [r["Aux Input B"] for r in rows] == [0.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.0, 0.0]


def pulse_run(counts: list[float], rate: int = 1024, **kw) -> list[float]:
    rows = run(script("segment_pulse.calc"), len(counts), rate=rate,
               inputs={"Channel 1 Integer Count": counts}, **kw)
    return [r["Digital Output 2"] for r in rows]


def test_segment_pulse_on_a_count_change():
    counts = [0.0] * 20 + [1.0] * 40
    out = pulse_run(counts)
    # pulseTime = 0.01 s at 1024 Hz: on while (k - 20) / 1024 <= 0.01, i.e. 11 ticks
    expected = [0.0] * 20 + [1.0] * 11 + [0.0] * 29
    assert out == expected


def test_segment_pulse_length_follows_the_parameter():
    counts = [0.0] * 5 + [3.0] * 60
    out = pulse_run(counts, params={"pulseTime": 0.05})
    on = [k for k, v in enumerate(out) if v == 1.0]
    assert on == list(range(5, 5 + math.floor(0.05 * 1024) + 1))


def test_segment_pulse_restarts_on_each_change_and_ignores_a_steady_count():
    counts = [0.0] * 10 + [1.0] * 5 + [2.0] * 40 + [2.0] * 20
    out = pulse_run(counts)
    on = [k for k, v in enumerate(out) if v == 1.0]
    assert on == list(range(10, 15 + 11))
    assert pulse_run([0.0] * 50) == [0.0] * 50


def despike(xs: list[float], **kw) -> list[float]:
    rows = run(script("spike_filter.calc"), len(xs), inputs={"Aux Input A": xs}, **kw)
    return [r["Aux Input B"] for r in rows]


def test_spike_filter_rejects_a_single_spike():
    assert despike([0.0, 0.0, 0.0, 5.0, 0.0, 0.0, 0.0]) == [0.0] * 7
    assert despike([1.0, 1.0, 1.0, -4.0, 1.0, 1.0, 1.0]) == [0.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0]


def test_spike_filter_passes_steps_and_small_changes_one_tick_late():
    step = [0.0, 0.0, 1.0, 1.0, 1.0, 1.0]
    assert despike(step) == [0.0, 0.0, 0.0, 1.0, 1.0, 1.0]
    small = [0.0, 0.0, 0.4, 0.0, 0.0]  # a change below maxChange is credible
    assert despike(small) == [0.0, 0.0, 0.0, 0.4, 0.0]
    double = [0.0, 0.0, 5.0, 5.0, 0.0, 0.0]  # two samples are not a spike
    assert despike(double) == [0.0, 0.0, 0.0, 5.0, 5.0, 0.0]
    assert despike(small, params={"maxChange": 0.1}) == [0.0, 0.0, 0.0, 0.0, 0.0]


# ------------------------------------------------------------------ the reference servo loop
P = {"amp": 10.0, "freq": 1.0, "kp": 2.0, "ki": 20.0, "ilim": 5.0, "tv": 0.005, "kv": 50.0,
     "fc": 0.2, "vs": 1.0, "k": 2.0, "fcut": 200.0}


def reference_twin(n: int, rate: int) -> list[tuple[float, ...]]:
    """calcs/reference.calc written out in Python, statement by statement."""
    dt = 1.0 / rate
    alpha = 1.0 - math.exp(-2.0 * math.pi * P["fcut"] / rate)
    integ = spool = pos = fb = prev = pk = 0.0
    first = False
    reversals = lastdir = 0
    rows = []
    for tick in range(n):
        cmd = P["amp"] * math.sin(2.0 * math.pi * P["freq"] * (tick / rate))
        err = cmd - fb
        integ = integ + P["ki"] * err * dt
        if integ > P["ilim"]:
            integ = P["ilim"]
        elif integ < -P["ilim"]:
            integ = -P["ilim"]
        u = min(max(P["kp"] * err + integ, -10.0), 10.0)
        spool = spool + (u - spool) * dt / P["tv"]
        vel = P["kv"] * spool
        pos = pos + vel * dt
        force = P["k"] * pos + P["fc"] * math.tanh(vel / P["vs"])
        fb += alpha * (pos - fb)
        frate = (force - prev) * rate if first else 0.0
        prev, first = force, True
        direction = 1 if vel >= 0.0 else -1
        if direction != lastdir:
            reversals += 1
            lastdir = direction
        pk = max(pk, abs(force))
        rows.append((cmd, u, pos, force, frate, err))
    return rows


@pytest.mark.parametrize("rate", [1024, 5000])
def test_reference_script_agrees_with_a_hand_written_twin(rate):
    result = compile_file(CALCS / "reference.calc", rate=rate)
    assert result.ok and not result.bag.items
    assert result.unit.writes == ["Command", "Output", "Displacement", "Force", "Force Rate",
                                  "Error"]
    n = 3 * rate  # three seconds: three command cycles
    prog = CalcProgram(result.unit, rate)
    rows = prog.run(n)
    assert prog.fault is None and len(rows) == n
    twin = reference_twin(n, rate)
    for k in range(n):
        assert rows[k][0] == k
        assert rows[k][1:] == pytest.approx(twin[k], rel=1e-12, abs=1e-12), k
    # the loop does something: it tracks the command with a small error
    assert max(abs(r[3]) for r in rows) > 5.0
    assert max(abs(r[6]) for r in rows[rate:]) < 2.0


def test_reference_script_in_chunks_equals_one_run():
    result = compile_file(CALCS / "reference.calc")
    whole = CalcProgram(result.unit, 1024).run(3000)
    prog = CalcProgram(result.unit, 1024)
    parts = prog.run(1000) + prog.run(1) + prog.run(1999)
    assert parts == whole


def test_examples_document_their_signals_and_parameters():
    for path in sorted((CALCS / "examples").glob("*.calc")):
        result = compile_file(path)
        assert result.ok, result.bag.render()
        documented_out = {s.name for s in result.pragmas.signals if s.direction == "output"}
        documented_in = {s.name for s in result.pragmas.signals if s.direction == "input"}
        assert set(result.unit.writes) == documented_out, path.name
        assert set(result.unit.reads) - {"Time"} == documented_in, path.name
