"""Delay compensators against their algebra on the ideal station (docs/compensation.md).

The ideal station's actuators follow "DOF k Compensated Command", `actuator.delay` seconds
late; its DOF 1 is driven by the hybrid port, so the [compensator] acts on it.  The command
here comes from a small script bound as the channel's external command (a polynomial of time
or a sum of sines), so each law can be checked sample by sample against its formula.
"""

from __future__ import annotations

import math
import re
import shlex

import numpy as np
import pytest
from station_helpers import ROOT, STATIONS, Log, make_runtime, record, run_cli, sine_phasor

from vcontroller.station.build import build_station
from vcontroller.station.compensator import (
    ATS_BOUNDS,
    BENCHMARK_LEAD,
    lagrange_weights,
    tustin_lead,
)
from vcontroller.station.config import StationConfigError, load_station, load_station_text
from vcontroller.station.runtime import StationRuntime

IDEAL = STATIONS / "ideal.toml"
RATE = 1024

POLY = """\
// a polynomial of time: Out = c0 + c1 t + c2 t^2 + c3 t^3
// @output "Out"  mm  the command
// @param  c0 = 0.0  mm
// @param  c1 = 0.0  mm/s
// @param  c2 = 0.0  mm/s^2
// @param  c3 = 0.0  mm/s^3
real t;
t = "Time";
"Out" = "c0" + t * ("c1" + t * ("c2" + t * "c3"));
"""

SINES = """\
// a sum of two sines: Out = A1 sin(2 pi f1 t) + A2 sin(2 pi f2 t)
// @output "Out"  mm  the command
// @param  A1 = 5.0  mm
// @param  f1 = 1.0  Hz
// @param  A2 = 0.0  mm
// @param  f2 = 3.0  Hz
"Out" = "A1" * sin(2.0 * Pi() * "f1" * "Time") + "A2" * sin(2.0 * Pi() * "f2" * "Time");
"""

FIRST_ORDER = """\
// a discrete first-order actuator: y += a (x - y), a = 1 - exp(-2 pi fc / rate)
// @input  "Command"       mm
// @output "Displacement"  mm
// @param  fc = 10.0  Hz
"Displacement" = lowpass("Command", "fc");
"""


def ideal(tmp_path, command: str, params: dict[str, float], overrides=(),
          plant: str | None = None) -> StationRuntime:
    """The ideal station with DOF 1 following a command script (and optionally DOF 1's
    actuator replaced by another plant script)."""
    script = tmp_path / "command.calc"
    script.write_text(command)
    text = IDEAL.read_text()
    if plant is not None:
        (tmp_path / "plant.calc").write_text(plant)
        text = text.replace('script = "../calcs/plant/ideal_actuator.calc"\n'
                            'params = { delay = "@actuator.delay" }\n'
                            'bind = { "Command" = "DOF 1 Compensated Command"',
                            f'script = "{(tmp_path / "plant.calc").as_posix()}"\n'
                            'bind = { "Command" = "DOF 1 Compensated Command"', 1)
    inline = ", ".join(f"{k} = {float(v)!r}" for k, v in params.items())
    text += (f'\n[[calculated]]\nname = "Target"\nscript = "{script.as_posix()}"\n'
             f'params = {{ {inline} }}\nbind = {{ "Out" = "Target" }}\n')
    sets = ['channels[0].command={type="external", signal="Target"}', *overrides]
    cfg = load_station_text(text, IDEAL, sets)
    return StationRuntime(build_station(cfg), log=Log())


def poly(c, t):
    return c[0] + t * (c[1] + t * (c[2] + t * c[3]))


# ----------------------------------------------------------------- polynomial (Horiuchi)
@pytest.mark.parametrize("order", [1, 2, 3])
def test_polynomial_of_order_k_cancels_a_whole_tick_delay_on_a_degree_k_command(tmp_path, order):
    c = [0.5, 2.0, -1.5, 0.75][: order + 1] + [0.0] * (3 - order)
    delay = 7 / RATE
    rt = ideal(tmp_path, POLY, dict(zip(("c0", "c1", "c2", "c3"), c, strict=True)),
               ["compensator.type=polynomial", f"compensator.order={order}",
                f"compensator.delay={delay!r}", f"actuator.delay={delay!r}"])
    rec = record(rt, 2 * RATE)
    cmd, disp = rec["DOF 1 Command"], rec["DOF 1 Displacement"]
    comp = rec["DOF 1 Compensated Command"]
    k = np.arange(len(cmd))
    # the command follows the script with one tick of lag: x_t(k) = P((k - 1) / rate)
    assert np.allclose(cmd[2:], poly(c, (k[2:] - 1) / RATE), rtol=0, atol=1e-12)
    # the compensated command is the command extrapolated 7 ticks ahead...
    w = 20  # past the start (histories fill)
    assert np.allclose(comp[w:], poly(c, (k[w:] - 1 + 7) / RATE), rtol=0, atol=1e-9)
    # ... so the delayed actuator lands exactly on the command
    assert np.allclose(disp[w:], cmd[w:], rtol=0, atol=1e-9)
    err_without = np.max(np.abs(np.diff(cmd[w:]))) * 7  # what 7 ticks of delay cost
    assert err_without > 1e-3


def test_polynomial_extrapolates_over_a_fractional_delay(tmp_path):
    delay = 0.0123  # 12.5952 ticks at 1024 Hz
    c = [1.0, 3.0, 0.0, 0.0]
    rt = ideal(tmp_path, POLY, {"c0": c[0], "c1": c[1]},
               ["compensator.type=polynomial", "compensator.order=1",
                f"compensator.delay={delay!r}", f"actuator.delay={delay!r}"])
    rec = record(rt, RATE)
    k = np.arange(RATE)
    w = 20
    assert np.allclose(rec["DOF 1 Compensated Command"][w:],
                       poly(c, (k[w:] - 1) / RATE + delay), rtol=0, atol=1e-9)
    # linear interpolation inside the actuator is exact on a ramp too
    assert np.allclose(rec["DOF 1 Displacement"][w:], rec["DOF 1 Command"][w:], rtol=0,
                       atol=1e-9)


def test_lagrange_weights_are_horiuchis_order_3_formulas_and_pass_through_at_zero():
    a = 2.6
    assert lagrange_weights(3, a) == pytest.approx([
        (1 + a) * (2 + a) * (3 + a) / 6, -a * (2 + a) * (3 + a) / 2,
        a * (1 + a) * (3 + a) / 2, -a * (1 + a) * (2 + a) / 6], rel=1e-14)
    for order in (1, 2, 3):
        assert lagrange_weights(order, 0.0) == [1.0] + [0.0] * order


def test_zero_delay_compensators_pass_the_command_through_exactly(tmp_path):
    for typ in ("polynomial", "inverse", "feedforward"):
        rt = ideal(tmp_path, SINES, {"A1": 5.0, "f1": 2.0},
                   [f"compensator.type={typ}", "compensator.delay=0.0"])
        rec = record(rt, RATE // 2)
        assert np.array_equal(rec["DOF 1 Compensated Command"], rec["DOF 1 Command"]), typ
        assert np.all(np.isfinite(rec["DOF 1 Displacement"]))


def test_the_compensator_acts_on_the_ramps_a_hybrid_port_makes():
    """runtime.ramp is what a port's trial calls: its ramp output is the compensator's input,
    and once the ramp holds, the compensated command is the command again."""
    delay = 4 / RATE
    rt = StationRuntime(build_station(load_station(IDEAL, [
        "compensator.type=polynomial", "compensator.order=1", f"compensator.delay={delay!r}",
        f"actuator.delay={delay!r}"])), log=Log())
    rt.start()
    rt.ramp({"DOF 1": 8.0}, 16 / RATE)
    rec = record(rt, 64)
    cmd, comp, disp = (rec[f"DOF 1 {s}"] for s in ("Command", "Compensated Command",
                                                    "Displacement"))
    assert np.allclose(comp[2:15], cmd[2:15] + 4 * 0.5, rtol=0, atol=1e-12)  # 0.5 mm a tick
    assert np.allclose(disp[6:16], cmd[6:16], rtol=0, atol=1e-12)  # on the ramp: no lag
    assert np.all(comp[24:] == 8.0) and np.all(disp[32:] == 8.0)


def test_a_control_mode_change_restarts_the_compensator_without_a_jump():
    """The benchmark station moving under its PI with a polynomial compensator, switched to
    its open-loop "Direct" mode: the command restarts at the feedback (bumpless) and the
    compensator from that command, so the first compensated command is the command itself."""
    rt = make_runtime(STATIONS / "rths-benchmark-2020.toml", [
        'channels[0].command={type="cyclic", amplitude=2.0, frequency=2.0}',
        "compensator.type=polynomial", "compensator.delay=0.01"])
    rt.start()
    rt.run(4096 // 3)
    assert rt.get("c0_kf") is False
    rt.set_control_mode("Actuator", "Direct")
    assert rt.get("c0_kf") is True
    rec = record(rt, 3)
    assert rec["Actuator Compensated Command"][0] == rec["Actuator Command"][0]
    assert rec["Actuator Output"][0] == pytest.approx(0.1 * rec["Actuator Command"][0],
                                                      abs=1e-12)


# ----------------------------------------------------------------- inverse (Chen & Ricles)
def test_inverse_compensation_inverts_the_first_order_actuator_model(tmp_path):
    fc = 10.0
    a = 1.0 - math.exp(-2.0 * math.pi * fc / RATE)  # x_m += (x_c - x_m) / alpha, alpha = 1/a
    rt = ideal(tmp_path, SINES, {"A1": 5.0, "f1": 2.0, "A2": 1.0, "f2": 7.0},
               ["compensator.type=inverse", f"compensator.alpha={1.0 / a!r}"],
               plant=FIRST_ORDER.replace("fc = 10.0", f"fc = {fc!r}"))
    rec = record(rt, 2 * RATE)
    cmd, comp, disp = (rec[f"DOF 1 {s}"] for s in ("Command", "Compensated Command",
                                                    "Displacement"))
    alpha = 1.0 / a
    assert np.allclose(comp[1:], alpha * cmd[1:] - (alpha - 1.0) * cmd[:-1], rtol=0,
                       atol=1e-12)
    assert np.allclose(disp[5:], cmd[5:], rtol=0, atol=1e-9)
    # without it the same actuator lags by about alpha - 1 ticks
    rt = ideal(tmp_path, SINES, {"A1": 5.0, "f1": 2.0, "A2": 1.0, "f2": 7.0},
               plant=FIRST_ORDER.replace("fc = 10.0", f"fc = {fc!r}"))
    plain = record(rt, 2 * RATE)
    assert np.max(np.abs(plain["DOF 1 Displacement"] - plain["DOF 1 Command"])[RATE:]) > 0.5


def test_inverse_alpha_defaults_to_one_plus_the_delay_in_ticks():
    cfg = load_station(IDEAL, ["compensator.type=inverse", "compensator.delay=0.01"])
    assert cfg.compensator.alpha == pytest.approx(1.0 + 0.01 * RATE, rel=1e-15)


def test_adaptive_inverse_raises_alpha_until_the_lag_is_gone_and_stays_in_bounds(tmp_path):
    sets = ["compensator.type=inverse", "compensator.adaptive=true", "compensator.kp=0.5",
            "compensator.alpha_max=30.0", "actuator.delay=0.01"]
    rt = ideal(tmp_path, SINES, {"A1": 5.0, "f1": 1.0}, sets)
    rec = record(rt, 8 * RATE)
    alpha = rec["DOF 1 Compensator Alpha"]
    ti = rec["DOF 1 Tracking Indicator"]
    assert np.all((alpha >= 1.0) & (alpha <= 30.0))
    assert ti[RATE] > 0  # the actuator lags: the tracking indicator grows
    err = np.abs(rec["DOF 1 Displacement"] - rec["DOF 1 Command"])
    assert np.max(err[-RATE:]) < 0.1 * np.max(err[RATE // 2: RATE])
    # toward the alpha that inverts 10.24 ticks of delay on a slow command: 1 + 10.24
    assert 9.5 < alpha[-1] < 1.0 + 0.01 * RATE


def test_adaptive_inverse_without_lag_keeps_alpha(tmp_path):
    """On the delay-free ideal actuator the command one tick back is what the feedback reads,
    so the tracking indicator stays 0 and alpha where it started."""
    rt = ideal(tmp_path, SINES, {"A1": 5.0, "f1": 1.0},
               ["compensator.type=inverse", "compensator.adaptive=true", "compensator.kp=1.0",
                "compensator.ki=1.0"])
    rec = record(rt, 2 * RATE)
    assert np.max(np.abs(rec["DOF 1 Tracking Indicator"])) < 1e-9
    assert np.all(rec["DOF 1 Compensator Alpha"] == 1.0)


# ----------------------------------------------------------------- feedforward
def test_feedforward_is_a0_to_a3_on_backward_difference_derivatives(tmp_path):
    a = (0.98, 0.012, 4.0e-5, 2.0e-7)
    rt = ideal(tmp_path, SINES, {"A1": 5.0, "f1": 1.5, "A2": 1.0, "f2": 6.0},
               ["compensator.type=feedforward",
                *(f"compensator.a{j}={v!r}" for j, v in enumerate(a))])
    rec = record(rt, RATE)
    x = rec["DOF 1 Command"]
    r = float(RATE)
    k = slice(3, None)
    want = (a[0] * x[3:] + a[1] * r * (x[3:] - x[2:-1])
            + a[2] * r * r * (x[3:] - 2 * x[2:-1] + x[1:-2])
            + a[3] * r ** 3 * (x[3:] - 3 * x[2:-1] + 3 * x[1:-2] - x[:-3]))
    assert np.allclose(rec["DOF 1 Compensated Command"][k], want, rtol=1e-12, atol=1e-9)


# ----------------------------------------------------------------- the benchmark's lead
@pytest.mark.parametrize("f", [1.0, 5.0, 20.0, 60.0])
def test_benchmark_lead_frequency_response_is_tustins_of_the_continuous_lead(tmp_path, f):
    rate = 4096
    rt = ideal(tmp_path, SINES, {"A1": 1.0, "f1": f, "A2": 0.0},
               ["compensator.type=benchmark", f"station.system_rate={rate}"])
    n = rate * 2
    rec = record(rt, n)
    x, y = rec["DOF 1 Command"][rate:], rec["DOF 1 Compensated Command"][rate:]
    t = np.arange(len(x)) / rate
    basis = np.column_stack([np.sin(2 * np.pi * f * t), np.cos(2 * np.pi * f * t)])
    cx = np.linalg.lstsq(basis, x, rcond=None)[0]
    cy = np.linalg.lstsq(basis, y, rcond=None)[0]
    h = complex(cy[0], cy[1]) / complex(cx[0], cx[1])  # sin/cos coefficients as a phasor
    b, c = BENCHMARK_LEAD
    w = 2 * np.pi * f
    wa = 2 * rate * math.tan(w / (2 * rate))  # Tustin maps w to this analog frequency
    g = (b * 1j * w + c) / (1j * w + c)
    g_warped = (b * 1j * wa + c) / (1j * wa + c)
    assert abs(g_warped - h) < 1e-6 * abs(g)  # exactly Tustin's, up to the fit
    assert abs(h - g) <= abs(g_warped - g) + 1e-6 * abs(g)  # within the warping error
    b0, b1, a1 = tustin_lead(rate)
    assert (b0 + b1) / (1 + a1) == pytest.approx(1.0, rel=1e-12)  # DC gain 1


def test_the_benchmark_lead_before_the_pi_takes_its_phase_lead_off_the_loop_delay():
    """The benchmark station at 2 Hz: the PI alone tracks with about 10 ms of delay
    (plant-models.md §1.5: 10.4 ms), and the lead before it removes exactly the lead's own
    phase (5.8 ms at 2 Hz), leaving about 4.4 ms; the amplitude stays within 1 %."""
    f, rate = 2.0, 4096
    delays = []
    for sets in ([], ["compensator.type=benchmark"]):
        rt = make_runtime(STATIONS / "rths-benchmark-2020.toml", [
            *sets, 'channels[0].command={type="cyclic", amplitude=2.0, frequency=2.0}'])
        rt.start()
        rec = record(rt, 3 * rate)
        t = rec["Time"][rate:]
        h = (sine_phasor(rec["True Displacement"][rate:], t, f)
             / sine_phasor(rec["Actuator Command"][rate:], t, f))
        assert abs(h) == pytest.approx(1.0, abs=0.01)
        delays.append(-math.atan2(h.imag, h.real) / (2 * math.pi * f))
    b, c = BENCHMARK_LEAD
    w = 2 * math.pi * f
    lead = math.atan2(b * w, c) - math.atan2(w, c)  # the phase G_T adds at 2 Hz
    assert delays[0] == pytest.approx(10.2e-3, abs=0.5e-3)
    assert delays[0] - delays[1] == pytest.approx(lead / w, abs=0.05e-3)


# ----------------------------------------------------------------- force-rate
def test_force_rate_correction_is_gain_times_the_measured_force_rate_on_a_ramp(tmp_path):
    gain, v = 0.002, 4.0  # mm s/kN, mm/s
    rt = ideal(tmp_path, POLY, {"c1": v},
               ["compensator.type=force-rate", f"compensator.gain={gain!r}",
                "compensator.cutoff=20.0", "specimen.stiffness=[[2.5]]"])
    rec = record(rt, 2 * RATE)
    cmd, comp = rec["DOF 1 Command"], rec["DOF 1 Compensated Command"]
    rate_sig, force = rec["DOF 1 Force Rate"], rec["DOF 1 Force"]
    assert np.allclose(comp - cmd, gain * rate_sig, rtol=1e-12, atol=1e-15)
    measured = np.diff(force) * RATE  # the force's rate, tick by tick
    late = slice(RATE, None)
    assert np.allclose(rate_sig[late], measured[RATE - 1:], rtol=1e-6)
    assert rate_sig[-1] == pytest.approx(2.5 * v, rel=1e-6)  # dF/dt = K v on the ramp
    assert comp[-1] - cmd[-1] == pytest.approx(gain * 2.5 * v, rel=1e-6)


# ----------------------------------------------------------------- ATS
def test_ats_converges_to_a0_one_and_a1_the_delay_on_a_pure_delay(tmp_path):
    tau = 0.012
    rt = ideal(tmp_path, SINES, {"A1": 5.0, "f1": 1.0, "A2": 2.0, "f2": 2.7},
               ["compensator.type=ats", f"actuator.delay={tau!r}"])
    rec = record(rt, 6 * RATE)
    a0, a1, a2 = (rec[f"DOF 1 Compensator a{j}"] for j in range(3))
    for arr, (lo, hi) in zip((a0, a1, a2), ATS_BOUNDS, strict=True):
        assert np.all((arr >= lo) & (arr <= hi))
    assert a0[-1] == pytest.approx(1.0, abs=0.02)
    assert a1[-1] == pytest.approx(tau, rel=0.1)
    err = np.abs(rec["DOF 1 Displacement"] - rec["DOF 1 Command"])
    plain = np.abs(np.diff(rec["DOF 1 Command"])).max() * tau * RATE
    assert np.max(err[-RATE:]) < 0.2 * plain


# ----------------------------------------------------------------- none, and actuator.delay
def test_type_none_and_zero_actuator_delay_are_bit_identical_to_the_command(tmp_path):
    rt = ideal(tmp_path, SINES, {"A1": 5.0, "f1": 3.0, "A2": 0.5, "f2": 40.0})
    plain = record(rt, RATE)
    rt = ideal(tmp_path, SINES, {"A1": 5.0, "f1": 3.0, "A2": 0.5, "f2": 40.0},
               ['compensator.type="none"', "actuator.delay=0.0"])
    none = record(rt, RATE)
    assert plain.keys() == none.keys()
    for name in plain:
        assert np.array_equal(plain[name], none[name]), name
    assert np.array_equal(plain["DOF 1 Displacement"], plain["DOF 1 Command"])
    assert np.array_equal(plain["DOF 1 Force"], plain["DOF 1 Command"])  # K = 1 kN/mm


def test_type_none_generates_the_same_tick_as_no_compensator_table():
    a = build_station(load_station(IDEAL)).source
    b = build_station(load_station(IDEAL, ['compensator.type="none"'])).source
    assert a == b
    assert "compensator" not in a.split("def _run", 1)[1]


@pytest.mark.parametrize("delay", [0.0123, 3 / RATE, 0.5 / RATE])
def test_actuator_delay_makes_a_ramp_lag_by_exactly_the_delay(tmp_path, delay):
    v = 3.0
    rt = ideal(tmp_path, POLY, {"c1": v}, [f"actuator.delay={delay!r}"])
    rec = record(rt, RATE)
    cmd, disp = rec["DOF 1 Command"], rec["DOF 1 Displacement"]
    late = slice(40, None)
    assert np.allclose(cmd[late] - disp[late], v * delay, rtol=0, atol=1e-12)


# ----------------------------------------------------------------- refusals and keys
@pytest.mark.parametrize(("override", "key", "words"), [
    ("compensator.delay=-0.01", "compensator.delay", "must not be negative"),
    ("compensator.order=4", "compensator.order", "1, 2 or 3"),
    ('compensator.type="polynomal"', "compensator.type", 'did you mean "polynomial"'),
    ("compensator.alpha=0.5", "compensator.alpha", "at least 1"),
    ("compensator.alpha_max=0.5", "compensator.alpha_max", "at least alpha_min"),
    ("compensator.cutoff=600.0", "compensator.cutoff", "Nyquist"),
    ("compensator.window=0.001", "compensator.window", "ticks"),
    ("actuator.delay=-1.0", "actuator.delay", "must not be negative"),
    ("compensator.dealy=0.01", "compensator.dealy", "did you mean 'delay'"),
])
def test_bad_compensator_and_actuator_values_are_refused_naming_the_key(override, key, words):
    with pytest.raises(StationConfigError) as err:
        load_station(IDEAL, ["compensator.type=polynomial", override])
    text = str(err.value)
    assert key in text and words in text, text


def test_a_compensator_or_actuator_delay_where_nothing_uses_it_is_refused():
    uni = STATIONS / "uniaxial.toml"
    with pytest.raises(StationConfigError) as err:
        load_station(uni, ["actuator.delay=0.01"])
    assert "actuator.delay" in str(err.value) and "no calculation" in str(err.value)
    bench = STATIONS / "rths-benchmark-2020.toml"
    # the benchmark's port delay reads it (docs/margin.md, "Confirmed by rehearsals")
    assert load_station(bench, ["actuator.delay=0.01"]).actuator.delay == 0.01
    assert load_station(bench, ["compensator.type=benchmark"]).compensator.type == "benchmark"


def test_vcontroller_keys_lists_the_compensator_and_actuator_keys_with_units():
    proc = run_cli("keys", str(IDEAL), "--set", "compensator.delay=0.01")
    assert proc.returncode == 0, proc.stderr
    lines = {ln.split("=", 1)[0]: ln for ln in proc.stdout.splitlines()}
    assert re.search(r"\bs\b", lines["compensator.delay"])
    assert "11.24" in lines["compensator.alpha"]  # 1 + delay x rate, as resolved
    assert "mm s/kN" in lines["compensator.gain"]
    assert "actuator.delay" in lines and re.search(r"\bs\b", lines["actuator.delay"])


def test_the_compensation_doc_commands_run_and_end_with_status_0():
    text = (ROOT / "docs" / "compensation.md").read_text()
    blocks = re.findall(r"```sh\n(.*?)```", text, flags=re.S)
    commands = [ln for b in blocks for ln in b.splitlines() if ln.startswith("vcontroller ")]
    assert len(commands) >= 3
    for command in commands:
        proc = run_cli(*shlex.split(command)[1:], timeout=300)
        assert proc.returncode == 0, (command, proc.stderr[-2000:])
        assert "Traceback" not in proc.stderr
