"""Run-time support for generated calculation code: C/IEEE semantics where Python differs.

Python raises where C returns inf or NaN (``1.0/0.0``, ``math.sqrt(-1)``, ``math.exp(1000)``);
a calculation must instead let those values propagate, as on the 793, and only fault when a NaN
reaches an output signal.  The generated code inlines the common fast paths and calls these
helpers for the rest.  Everything here is plain Python so the per-tick path stays cheap.
"""

from __future__ import annotations

import math

__all__ = [
    "DEFAULT_BUDGET",
    "INF",
    "INT_MAX",
    "INT_MIN",
    "NAN",
    "CalcFault",
    "CalcRuntimeError",
    "NoiseSource",
    "avg_n",
    "c_ceil",
    "c_cosh",
    "c_exp",
    "c_floor",
    "c_fmod",
    "c_log",
    "c_log10",
    "c_pow",
    "c_quantize",
    "c_sinh",
    "div0",
    "helper_namespace",
    "idiv",
    "imod",
    "raise_fault",
    "sum_n",
    "to_int",
    "wrap32",
]

INF = math.inf
NAN = math.nan
INT_MIN = -(1 << 31)
INT_MAX = (1 << 31) - 1
# operations a calculation's loops may run per tick (station.calc_budget's default)
DEFAULT_BUDGET = 100_000


class CalcFault(Exception):
    """A run-time fault that stops a calculation; args[0] indexes the unit's fault table."""


class CalcRuntimeError(Exception):
    """A fault raised by a helper; the host maps it to the script line via the line map."""


def wrap32(v: int) -> int:
    """Two's-complement wrap to a 32-bit int, as a C int overflows on every real machine."""
    return ((v + 2147483648) & 4294967295) - 2147483648


def raise_fault(site: int) -> float:
    """Raise a fault from inside an expression (an out-of-bounds index)."""
    raise CalcFault(site)


def div0(a: float, b: float) -> float:
    """IEEE division by a zero (of either sign) divisor."""
    a = float(a)
    if a != a or a == 0.0:
        return NAN
    return math.copysign(INF, a) * math.copysign(1.0, float(b))


def idiv(a: int, b: int) -> int:
    """C int division: truncates toward zero; INT_MIN / -1 wraps."""
    if b == 0:
        raise CalcRuntimeError("integer division by zero")
    q = abs(a) // abs(b)
    return wrap32(q if (a < 0) == (b < 0) else -q)


def imod(a: int, b: int) -> int:
    """C int remainder: has the sign of the dividend."""
    if b == 0:
        raise CalcRuntimeError("integer remainder by zero")
    r = abs(a) % abs(b)
    return -r if a < 0 else r


def to_int(x: float) -> int:
    """C (int) conversion: truncate toward zero; NaN/out of range gives INT_MIN as on x86."""
    if -2147483649.0 < x < 2147483648.0:
        return int(x)
    return INT_MIN


def c_exp(x: float) -> float:
    try:
        return math.exp(x)
    except OverflowError:
        return INF


def c_log(x: float) -> float:
    if x > 0.0:
        return math.log(x)
    if x == 0.0:
        return -INF
    return NAN


def c_log10(x: float) -> float:
    if x > 0.0:
        return math.log10(x)
    if x == 0.0:
        return -INF
    return NAN


def c_sinh(x: float) -> float:
    try:
        return math.sinh(x)
    except OverflowError:
        return math.copysign(INF, x)


def c_cosh(x: float) -> float:
    try:
        return math.cosh(x)
    except OverflowError:
        return INF


def _is_odd_integer(y: float) -> bool:
    return math.isfinite(y) and y == math.floor(y) and math.fmod(y, 2.0) != 0.0


def c_pow(x: float, y: float) -> float:
    """C99 pow, including its inf/NaN cases that math.pow turns into exceptions."""
    try:
        return math.pow(x, y)
    except OverflowError:
        return -INF if x < 0 and _is_odd_integer(y) else INF
    except ValueError:
        if x == 0.0 and y < 0:
            return math.copysign(INF, x) if _is_odd_integer(y) else INF
        return NAN


def c_fmod(x: float, y: float) -> float:
    try:
        return math.fmod(x, y)
    except ValueError:
        return NAN


def c_floor(x: float) -> float:
    # the result has x's sign, as in C: floor(-0.0) is -0.0
    return math.copysign(math.floor(x), x) if x - x == 0.0 else x


def c_ceil(x: float) -> float:
    # ceil(-0.5) is -0.0 in C
    return math.copysign(math.ceil(x), x) if x - x == 0.0 else x


def c_quantize(x: float, lsb: float) -> float:
    """Nearest multiple of lsb (ties to even, like C's rint); lsb 0 or non-finite passes x."""
    if lsb == 0.0 or lsb - lsb != 0.0 or x - x != 0.0:
        return x
    q = x / lsb
    if q - q != 0.0:
        return x
    return round(q) * lsb


def avg_n(arr, n: int) -> float:
    if not 1 <= n <= len(arr):
        raise CalcRuntimeError(f"avg(): n = {n} is outside 1..{len(arr)} (array size)")
    return math.fsum(arr[i] for i in range(n)) / n if n > 16 else sum(arr[:n]) / n


def sum_n(arr, n: int) -> float:
    if not 0 <= n <= len(arr):
        raise CalcRuntimeError(f"sum(): n = {n} is outside 0..{len(arr)} (array size)")
    return sum(arr[:n])


class NoiseSource:
    """Gaussian white noise for one call site, drawn in blocks from a seeded PCG64 stream.

    One stream per call site keeps a script's noise unchanged when another site is added.
    """

    BLOCK = 256  # a refill costs ~10 µs: small enough for a 4096 Hz tick (244 µs)

    def __init__(self, seed: int, key: tuple[int, ...]):
        import numpy as np  # lazy: `vcontroller check` must not pay for numpy

        self._gen = np.random.Generator(np.random.PCG64(np.random.SeedSequence([seed, *key])))

    def block(self) -> list[float]:
        return self._gen.standard_normal(self.BLOCK).tolist()


def helper_namespace() -> dict[str, object]:
    """Names the generated code may use, bound as locals of the generated function."""
    return {
        "_sqrt": math.sqrt,
        "_exp": math.exp,
        "_log": math.log,
        "_log10": math.log10,
        "_sin": math.sin,
        "_cos": math.cos,
        "_tan": math.tan,
        "_asin": math.asin,
        "_acos": math.acos,
        "_atan": math.atan,
        "_atan2": math.atan2,
        "_tanh": math.tanh,
        "_floor": math.floor,
        "_ceil": math.ceil,
        "_fabs": math.fabs,
        "_copysign": math.copysign,
        "_round": round,
        "_float": float,
        "_int": int,
        "_inf": INF,
        "_nan": NAN,
        "_div0": div0,
        "_idiv": idiv,
        "_imod": imod,
        "_toint": to_int,
        "_c_exp": c_exp,
        "_c_log": c_log,
        "_c_log10": c_log10,
        "_c_sinh": c_sinh,
        "_c_cosh": c_cosh,
        "_c_pow": c_pow,
        "_c_fmod": c_fmod,
        "_c_floor": c_floor,
        "_c_ceil": c_ceil,
        "_c_quantize": c_quantize,
        "_avg_n": avg_n,
        "_sum_n": sum_n,
        "_Fault": CalcFault,
        "_flt": raise_fault,
        "_RtError": CalcRuntimeError,
    }
