"""The C forms of the calculation helpers against Python's: math functions at and beyond their
domains, IEEE division by zero, overflow, quantisation ties, C integer division and remainder.

A tiny station (the ideal valve loop of tests/station) feeds its command, ramped through
-12 .. 12, into two calculations that use every helper the compiled tick translates; the two
engines run in lockstep (tests/ctick/ctick_helpers.py) and must agree bit for bit.
"""

from __future__ import annotations

from ctick_helpers import Lockstep
from station_helpers import header, valve_loop, write_station

MATH = """\
// every math helper the compiled tick reproduces
// @input  "In"  -
// @output "A"   -
// @output "B"   -
real x; real a; int n; int m;
x = "In";
n = floor(x * 7.0);
m = n % 3 + n / 2 - n / (n - 4);
a = sqrt(fabs(x)) + exp(x * 0.5) + log(fabs(x) + 0.5) + log10(fabs(x) + 2.0);
a = a + sin(x) * cos(x) + tan(x * 0.3) + atan(x) + tanh(x) + sinh(x * 0.2) + cosh(x * 0.2);
a = a + asin(clamp(x * 0.1, -1.0, 1.0)) + acos(clamp(x * 0.1, -1.0, 1.0)) + fmod(x, 0.7);
a = a + quantize(x, 0.25) + ceil(x * 1.5) + floor(-x) + abs(x - 1.0) + min(x, 0.5);
a = a + max(x, -0.5) + sign(x) + atan2(x, 0.5 - x) + pow(fabs(x), 0.5);
"A" = a + m;
"B" = 1.0 / (x - 0.5) + exp(x * 400.0) + log(x) + sqrt(x - 3.0);
"""

FAULTY = """\
// NaN (a fault) whenever In is below 1
// @input  "In"  -
// @output "C"   -
"C" = sqrt("In" - 1.0) + asin("In" * 0.05);
"""


def station(tmp_path, scripts) -> str:
    (tmp_path / "math.calc").write_text(MATH)
    (tmp_path / "faulty.calc").write_text(FAULTY)
    text = header(rate=1000, startup="high") + valve_loop(scripts, P=1.0) + f"""
[[signals]]
name = "A"

[[signals]]
name = "B"

[[signals]]
name = "C"

[[calculated]]
name = "Math"
script = "{tmp_path / 'math.calc'}"
bind = {{ "In" = "Ch Command" }}

[[calculated]]
name = "Faulty"
script = "{tmp_path / 'faulty.calc'}"
bind = {{ "In" = "Ch Command" }}
"""
    return str(write_station(tmp_path, text))


def test_every_helper_agrees_bit_for_bit(tmp_path, scripts):
    ls = Lockstep(station(tmp_path, scripts))
    ls.both("ramp", {"Ch": -12.0}, 0.05)
    ls.run(60, 1)
    ls.both("ramp", {"Ch": 12.0}, 1.5)
    ls.run(1600, 7)
    ls.both("ramp", {"Ch": 0.0}, 0.3)
    ls.run(400, 50)
    text = "\n".join(ls.messages["py"])
    assert "Faulty" in text  # the NaN fault went through the Python tick, in both
    assert ls.deopts > 0
