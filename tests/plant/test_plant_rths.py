"""rths_benchmark_plant.calc against the benchmark's analytic plant (plant-models.md §1.2, §8 VC2)
and against an independent numpy ode4 with the saturation applied at every stage."""

from __future__ import annotations

import math

import numpy as np
import pytest
from plant_helpers import RATES, run, sine_fit

NAME = "rths_benchmark_plant"
# nominal parameters, typed in from plant-models.md §1.2 (not read from the script)
GAIN, A1B0, A2, A3 = 1.0261, 2.1283e13, 4.2297e6, 3.3
B1, B2, ME, KE, ZE = 425.0, 9.9976e4, 29.13, 1.19e6, 0.0097
CE = 2.0 * ZE * math.sqrt(KE * ME)
FMAX = 8900.0
SCALE = 0.01  # m/V, the script's documented default


def g_cont(s: complex) -> complex:
    """G_p(s) of plant-models.md §1.2 (metres of x per metre of u)."""
    valve = s * s + B1 * s + B2
    return GAIN * A1B0 / (valve * ((s + A3) * (ME * s * s + CE * s + KE) + A2 * s) + A1B0)


def state_space():
    """x' = A x + B u for the states [q, q', F, x, x'] (no saturation)."""
    a = np.zeros((5, 5))
    a[0, 1] = 1.0
    a[1, :] = [-B2, -B1, 0.0, -A1B0, 0.0]
    a[2, :] = [1.0, 0.0, -A3, 0.0, -A2]
    a[3, 4] = 1.0
    a[4, :] = [0.0, 0.0, 1.0 / ME, -KE / ME, -CE / ME]
    b = np.zeros(5)
    b[1] = A1B0 * GAIN
    return a, b


def ode4(u_volts: np.ndarray, rate: int) -> np.ndarray:
    """Reference fixed-step RK4 with ZOH input and the clamp at each stage; rows [F_sat, x, x']
    after each step (SI)."""
    h = 1.0 / rate

    def f(s, u):
        q, qd, force, x, xd = s
        fs = min(max(force, -FMAX), FMAX)
        return np.array(
            [
                qd,
                A1B0 * (GAIN * u - x) - B1 * qd - B2 * q,
                q - A2 * xd - A3 * force,
                xd,
                (fs - CE * xd - KE * x) / ME,
            ]
        )

    s = np.zeros(5)
    out = np.empty((len(u_volts), 3))
    for k, v in enumerate(u_volts):
        u = SCALE * v
        k1 = f(s, u)
        k2 = f(s + 0.5 * h * k1, u)
        k3 = f(s + 0.5 * h * k2, u)
        k4 = f(s + h * k3, u)
        s = s + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        out[k] = (min(max(s[2], -FMAX), FMAX), s[3], s[4])
    return out


def rk4_frf(f: float, rate: int) -> complex:
    """Steady-state phasor ratio X/U of the linear RK4 recursion s_{k+1} = M s_k + N u_k, with
    x_k = Re(X e^{j w k h}) and u_k = Re(U e^{j w k h})."""
    a, b = state_space()
    h = 1.0 / rate
    ha = h * a
    eye = np.eye(5)
    m = eye + ha @ (eye + ha / 2 @ (eye + ha / 3 @ (eye + ha / 4)))
    n = h * (eye + ha / 2 @ (eye + ha / 3 @ (eye + ha / 4))) @ b
    z = np.exp(1j * 2 * np.pi * f / rate)
    return complex(np.linalg.solve(z * eye - m, n)[3])


def dwell(f: float, rate: int, volts: float = 0.2, settle: float = 1.0, span: float = 1.5):
    """Sine dwell: complex ratio of the displacement (mm) to the command (mm = 1000 scale V).

    The displacement after tick k is x(t_{k+1}); it is fitted against t_{k+1}, so the result is
    the ZOH-sampled plant."""
    n = int((settle + span) * rate)
    t = np.arange(n) / rate
    u = volts * np.sin(2 * np.pi * f * t)
    out = run(NAME, rate, n, {"Valve Command": u})
    keep = slice(int(settle * rate), n)
    y = out["Displacement"][keep]
    p_out = sine_fit(y, t[keep] + 1.0 / rate, f)
    p_in = sine_fit(1000.0 * SCALE * u[keep], t[keep], f)
    return p_out / p_in, out


@pytest.mark.parametrize("rate", RATES)
@pytest.mark.parametrize(
    ("f", "mag", "phase_deg"), [(3.61, 0.9155, -30.84), (10.0, 0.6329, -68.44)]
)
def test_frf_matches_vc2(rate, f, mag, phase_deg):
    g, out = dwell(f, rate)
    # §8 VC2: +-2 % in magnitude, +-1 ms in delay
    assert abs(abs(g) / mag - 1.0) < 0.02
    delay = -np.angle(g) / (2 * np.pi * f)
    assert abs(delay - (-phase_deg / 360.0 / f)) < 1e-3
    # tighter: the continuous analytic G (the ZOH costs half a tick of delay)
    gc = g_cont(2j * np.pi * f) * np.exp(-1j * np.pi * f / rate)
    assert abs(g / gc - 1.0) < 2e-3
    # exact: the RK4 recursion's own frequency response
    assert abs(g / rk4_frf(f, rate) - 1.0) < 1e-7
    # never near the limit at this amplitude
    assert np.max(np.abs(out["Actuator Force"])) < 0.5 * FMAX / 1000.0


def test_vc2_analytic_values():
    """The typed-in model reproduces §8's numbers (guards the test's own constants)."""
    assert abs(g_cont(0.0) - 1.00751) < 1e-5
    for f, mag, ph in [(3.61, 0.9155, -30.84), (10.0, 0.6329, -68.44)]:
        g = g_cont(2j * np.pi * f)
        assert abs(abs(g) - mag) < 1e-4
        assert abs(math.degrees(np.angle(g)) - ph) < 1e-2


@pytest.mark.parametrize("rate", RATES)
def test_dc_gain(rate):
    volts = 0.2  # 4 s: the oil-column mode (-8.0 +- 421.8j) decays to 1e-14
    out = run(NAME, rate, 4 * rate, {"Valve Command": volts})
    x = out["Displacement"][-1]
    assert abs(x / (1000.0 * SCALE * volts) - 1.0075) < 1e-4
    assert abs(x / (1000.0 * SCALE * volts) - g_cont(0.0).real) < 1e-9
    assert abs(out["Velocity"][-1]) < 1e-9
    # static equilibrium of the specimen: Fs = ke x
    assert abs(out["Actuator Force"][-1] - KE * x * 1e-3 * 1e-3) < 1e-9


@pytest.mark.parametrize("rate", RATES)
def test_matches_reference_ode4_through_saturation(rate):
    n = rate  # one second: small, saturating, reversing and small again
    t = np.arange(n) / rate
    u = 0.3 * np.sin(2 * np.pi * 2.0 * t) + np.where((t > 0.3) & (t < 0.6), 3.0, 0.0)
    u += np.where(t > 0.8, -4.0 * np.sin(2 * np.pi * 7.0 * t), 0.0)
    out = run(NAME, rate, n, {"Valve Command": u})
    ref = ode4(u, rate)
    assert np.max(np.abs(ref[:, 0])) == FMAX  # the reference does saturate
    assert np.allclose(out["Actuator Force"], ref[:, 0] * 1e-3, rtol=0, atol=1e-9 * 8.9)
    assert np.allclose(out["Displacement"], ref[:, 1] * 1e3, rtol=0, atol=1e-9 * 10.0)
    assert np.allclose(out["Velocity"], ref[:, 2] * 1e3, rtol=0, atol=1e-9 * 500.0)


@pytest.mark.parametrize("rate", RATES)
def test_force_saturation_engages(rate):
    volts = 5.0  # a 50 mm command needs ke * 50 mm = 59.5 kN >> 8.9 kN
    out = run(NAME, rate, 2 * rate, {"Valve Command": volts})
    f = out["Actuator Force"]
    assert np.max(np.abs(f)) == pytest.approx(8.9, abs=1e-15)
    assert np.all(np.abs(f) <= 8.9)
    assert np.count_nonzero(f == 8.9) > rate // 2
    # held at the limit, the specimen (zeta_e ~ 1 %) rings about ke x = 8900 N
    x = out["Displacement"][rate:]
    assert np.mean(x) == pytest.approx(FMAX / KE * 1e3, rel=5e-3)
    assert np.min(x) < FMAX / KE * 1e3 < np.max(x)
    assert np.array_equal(out["Specimen Force"], f)


def test_specimen_force_is_the_specimen_equation():
    """me x'' + ce x' + ke x from the outputs (central differences) equals the output force."""
    rate = 4096
    n = 2 * rate
    t = np.arange(n) / rate
    u = 0.2 * np.sin(2 * np.pi * 3.61 * t)
    out = run(NAME, rate, n, {"Valve Command": u})
    x, v = out["Displacement"] * 1e-3, out["Velocity"] * 1e-3
    acc = (v[2:] - v[:-2]) * (rate / 2.0)
    f = (ME * acc + CE * v[1:-1] + KE * x[1:-1]) * 1e-3
    assert np.max(np.abs(f - out["Specimen Force"][1:-1])) < 2e-3 * np.max(np.abs(f))
