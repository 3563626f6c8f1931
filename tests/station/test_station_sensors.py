"""Sensors and conditioners, calculated-signal clipping, and the calculation order.

* a conditioner clips its input to its range and the signal reads "saturated" there;
* ADC quantisation: bits over the range (LSB = span / 2^bits) or an explicit lsb;
* noise sigma: mean, standard deviation and whiteness of the reading of a constant input;
* auto offset (M793 pp.206-207): zeroes the reading, limited to +-1/2 of the full scale
  (a quarter of the span), and shifts the usable range (+-2 range, offset at +1 -> -3..+1);
* a calculated signal is clipped to its fullscale min/max and reads "saturated" there;
* calculations and sensors run in dependency order; in a cycle the first in file order, and a
  script reading its own output, see last tick's value.
"""

from __future__ import annotations

import numpy as np
import pytest
from station_helpers import header, runtime_from_text, trace

from vcontroller.station.build import StationBuildError
from vcontroller.station.control import StationError


def sensor_station(tmp_path, sensor: str, value: float = 0.0, rate: int = 1000, seed: int = 3,
                   sets=None):
    text = header(rate, seed=seed) + f"""
[[signals]]
name = "X"
value = {value!r}

[[channels]]
name = "Ch"
  [[channels.modes]]
  name = "M"
  feedback = "A"

[[sensors]]
signal = "A"
input = "X"
range = [-2.0, 2.0]
{sensor}
"""
    return runtime_from_text(tmp_path, text, sets)


def set_input(rt, value: float) -> None:
    """Drive the conditioner's input: X is a constant signal no one produces."""
    rt.set(rt.program.signals["X"].ident, float(value))


def test_range_saturation_and_status(tmp_path):
    rt = sensor_station(tmp_path, "gain = 1.0")
    for x, reading, status in ((0.5, 0.5, "ok"), (1.999, 1.999, "ok"), (3.0, 2.0, "saturated"),
                               (-7.0, -2.0, "saturated"), (-1.0, -1.0, "ok")):
        set_input(rt, x)
        rt.run(1)
        assert rt.value("A") == reading
        assert rt.signal_status("A") == status


def test_gain_scales_before_the_range(tmp_path):
    rt = sensor_station(tmp_path, "gain = 4.0", value=0.25)
    rt.run(1)
    assert rt.value("A") == 1.0
    set_input(rt, 1.0)
    rt.run(1)
    assert rt.value("A") == 2.0 and rt.signal_status("A") == "saturated"


@pytest.mark.parametrize("bits", [4, 8, 12])
def test_adc_bits_quantise_to_span_over_2_to_the_bits(tmp_path, bits):
    lsb = 4.0 / 2**bits
    rt = sensor_station(tmp_path, f"bits = {bits}")
    xs = np.linspace(-1.9, 1.9, 97)
    for x in xs:
        set_input(rt, x)
        rt.run(1)
        v = rt.value("A")
        assert abs(v - x) <= lsb / 2 + 1e-12
        assert abs(v / lsb - round(v / lsb)) < 1e-9  # a whole number of LSBs


def test_explicit_lsb(tmp_path):
    rt = sensor_station(tmp_path, "lsb = 0.1")
    for x, q in ((0.34, 0.3), (0.36, 0.4), (-1.26, -1.3), (1.04, 1.0)):
        set_input(rt, x)
        rt.run(1)
        assert rt.value("A") == pytest.approx(q, abs=1e-12)


def test_noise_sigma_is_white_gaussian_around_the_input(tmp_path):
    sigma, x, n = 0.01, 0.3, 20000
    rt = sensor_station(tmp_path, f"noise = {sigma}", value=x)
    v = trace(rt, n, ["A"])[:, 0]
    assert abs(v.mean() - x) < 4 * sigma / np.sqrt(n)
    assert v.std() == pytest.approx(sigma, rel=0.03)
    d = v - v.mean()
    r1 = np.dot(d[1:], d[:-1]) / np.dot(d, d)
    assert abs(r1) < 4 / np.sqrt(n)  # uncorrelated from tick to tick
    # Gaussian: about 68.3 % within 1 sigma, 95.4 % within 2
    assert np.mean(np.abs(d) < sigma) == pytest.approx(0.683, abs=0.015)
    assert np.mean(np.abs(d) < 2 * sigma) == pytest.approx(0.954, abs=0.01)


def test_noise_depends_on_the_seed_only(tmp_path):
    a = trace(sensor_station(tmp_path, "noise = 0.01", seed=11), 500, ["A"])[:, 0]
    b = trace(sensor_station(tmp_path, "noise = 0.01", seed=11), 500, ["A"])[:, 0]
    c = trace(sensor_station(tmp_path, "noise = 0.01", seed=12), 500, ["A"])[:, 0]
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
    assert abs(np.corrcoef(a, c)[0, 1]) < 0.2


def test_auto_offset_zeroes_and_shrinks_the_usable_range(tmp_path):
    """+-2 range, reading 1 -> offset: the reading is 0 and the range is -3 .. +1."""
    rt = sensor_station(tmp_path, "gain = 1.0", value=1.0)
    rt.run(1)
    assert rt.value("A") == 1.0
    off = rt.auto_offset("A")
    assert abs(off) == 1.0
    rt.run(1)
    assert rt.value("A") == 0.0 and rt.signal_status("A") == "ok"
    for x, reading, status in ((0.5, -0.5, "ok"), (5.0, 1.0, "saturated"),
                               (-5.0, -3.0, "saturated"), (-0.5, -1.5, "ok")):
        set_input(rt, x)
        rt.run(1)
        assert rt.value("A") == reading
        assert rt.signal_status("A") == status


def test_auto_offset_is_limited_to_half_the_full_scale(tmp_path):
    rt = sensor_station(tmp_path, "gain = 1.0", value=1.5)  # full scale 2: limit 1
    rt.run(1)
    with pytest.raises(StationError, match="half"):
        rt.auto_offset("A")
    assert rt.value("A") == 1.5  # nothing changed
    set_input(rt, -0.99)
    rt.run(1)
    assert abs(rt.auto_offset("A")) == pytest.approx(0.99)
    with pytest.raises(StationError):
        rt.auto_offset("X")  # not a conditioner
    with pytest.raises(StationError):
        rt.set_offset("A", 1.01)
    rt.set_offset("A", -1.0)
    rt.run(1)
    assert rt.value("A") == pytest.approx(-0.99 + 1.0)


def test_an_offset_beyond_half_the_full_scale_in_the_file_is_refused(tmp_path):
    with pytest.raises(StationBuildError) as exc:
        sensor_station(tmp_path, "offset = 1.5")
    assert any("sensors[0].offset" in p for p in exc.value.problems)
    rt = sensor_station(tmp_path, "offset = 0.5", value=0.2)
    rt.run(1)
    assert rt.value("A") == pytest.approx(0.2 - 0.5)


def test_fullscale_clipping_of_a_calculated_signal(tmp_path, scripts):
    text = header(1000) + f"""
[[signals]]
name = "S"
min = -5.0
max = 3.0

[[channels]]
name = "Ch"
  [[channels.modes]]
  name = "M"
  feedback = "S"

[[calculated]]
name = "Big"
script = "{scripts['linear']}"
params = {{ k = 1.0, c = -8.0 }}
bind = {{ "In" = "System Tick Count", "Out" = "S" }}
"""
    rt = runtime_from_text(tmp_path, text)
    s = []
    for _ in range(16):
        rt.run(1)
        s.append((rt.value("S"), rt.signal_status("S")))
    vals = np.array([v for v, _ in s])
    np.testing.assert_array_equal(vals, np.clip(np.arange(16) - 8.0, -5.0, 3.0))
    for (_, status), raw in zip(s, np.arange(16) - 8.0, strict=True):
        assert status == ("saturated" if raw <= -5.0 or raw >= 3.0 else "ok"), (raw, status)


def test_calculations_run_in_dependency_order(tmp_path, scripts):
    """A reads B (listed after it): the station runs B first, so A sees this tick's B.  C1 and
    C2 read each other: the first in the file, C1, runs first and sees last tick's C2.  Count
    reads itself: last tick's value.  The sensor reads a calculation listed after it."""
    text = header(1000) + f"""
[[channels]]
name = "Ch"
  [[channels.modes]]
  name = "M"
  feedback = "A"

[[sensors]]
signal = "Sensed"
input = "B"

[[calculated]]
name = "A"
script = "{scripts['linear']}"
bind = {{ "In" = "B", "Out" = "A" }}

[[calculated]]
name = "B"
script = "{scripts['linear']}"
bind = {{ "In" = "System Tick Count", "Out" = "B" }}

[[calculated]]
name = "C1"
script = "{scripts['linear']}"
bind = {{ "In" = "C2", "Out" = "C1" }}

[[calculated]]
name = "C2"
script = "{scripts['sum']}"
bind = {{ "In" = "C1", "Add" = "System Tick Count", "Out" = "C2" }}

[[calculated]]
name = "Counter"
script = "{scripts['count']}"
"""
    rt = runtime_from_text(tmp_path, text)
    n = 12
    tr = trace(rt, n, ["System Tick Count", "A", "B", "Sensed", "C1", "C2", "Count"])
    k = np.arange(n, dtype=float)
    np.testing.assert_array_equal(tr[:, 0], k)
    np.testing.assert_array_equal(tr[:, 2], k)  # B = tick
    np.testing.assert_array_equal(tr[:, 1], k)  # A = B of the same tick
    np.testing.assert_array_equal(tr[:, 3], k)  # the sensor too
    # C2_k = C1_k + k with C1_k = C2_{k-1}: C2_k = k(k+1)/2, C1_k = (k-1)k/2
    np.testing.assert_array_equal(tr[:, 5], k * (k + 1) / 2)
    np.testing.assert_array_equal(tr[:, 4], (k - 1) * k / 2)
    np.testing.assert_array_equal(tr[:, 6], k + 1)  # Count_k = Count_{k-1} + 1 from 0
