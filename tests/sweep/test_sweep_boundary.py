"""`vcontroller sweep --boundary`: the critical delay of the SDOF model on the ideal station
(a pure delay, a linear model) against the closed form of the delay differential equation
m x'' + c x' + k_n x + k_e x(t - tau) = 0 (plant-models.md §5.2), within 3 %, for each
combination of the other --vary key; and the bracket's own rules without a station."""

from __future__ import annotations

import cmath
import csv
import math
from pathlib import Path

import pytest
from sweep_helpers import run_sweep

from vcontroller.hybrid.sweep_boundary import Boundary, Search, parse_boundary
from vcontroller.hybrid.sweep_spec import SpecError

M, K_N, K_E = 1000.0, 1.0e6, 1.0e6  # examples/models/storey-delay.toml, stations/ideal.toml


def critical_delay(m: float, c: float, k_n: float, k_e: float) -> float:
    """§5.2: (k_n - m w^2)^2 + (c w)^2 = k_e^2 for w, then tau = [(-arg z) mod 2 pi] / w with
    z = -(k_n - m w^2 + i c w) / k_e; the smallest positive over the roots."""
    a, b, q = m * m, c * c - 2 * k_n * m, k_n * k_n - k_e * k_e
    taus = []
    for w2 in ((-b + math.sqrt(b * b - 4 * a * q)) / (2 * a),
               (-b - math.sqrt(b * b - 4 * a * q)) / (2 * a)):
        if w2 > 0:
            w = math.sqrt(w2)
            z = -(k_n - m * w2 + 1j * c * w) / k_e
            taus.append(((-cmath.phase(z)) % (2 * math.pi)) / w)
    return min(t for t in taus if t > 0)


def test_the_critical_delay_agrees_with_the_closed_form(tmp_path: Path) -> None:
    out = tmp_path / "boundary"
    done = run_sweep("--set", "model.excitation.duration=3",
                     "--vary", "model.model.damping=6000,10000",
                     "--boundary", "actuator.delay=0.002:0.02", "--tol", "0.01",
                     "--out", str(out), "--jobs", "2")
    assert done.returncode == 0, done.stderr
    with open(out / "boundary.csv", newline="") as f:
        got = list(csv.DictReader(f))
    assert list(got[0]) == ["model.model.damping", "key", "value", "lo", "hi"]
    assert [r["model.model.damping"] for r in got] == ["6000", "10000"]
    lines = done.stdout.splitlines()
    assert len(lines) == 2
    for row in got:
        c = float(row["model.model.damping"])
        tau = critical_delay(M, c, K_N, K_E)
        value, lo, hi = float(row["value"]), float(row["lo"]), float(row["hi"])
        assert row["key"] == "actuator.delay"
        assert value == pytest.approx(tau, rel=0.03)
        assert lo < value < hi and hi - lo <= 0.01 * value  # the final bracket, --tol
        line = next(ln for ln in lines if f"damping={row['model.model.damping']}:" in ln)
        assert line.startswith(f"boundary of actuator.delay at model.model.damping="
                               f"{row['model.model.damping']}: {value:.6g} (stable at ")
    assert critical_delay(M, 1.0e4, K_N, K_E) == pytest.approx(0.010347, rel=1e-4)


def _search(lo: float, hi: float, edge: float, stable_below: bool = True) -> Search:
    """A search against a known edge, no station: each trial's side decided by hand."""
    s = Search(0, (), Boundary("k", lo, hi, 0.01))
    todo = s.next_values()
    while todo:
        x = todo.pop()
        side = (x > edge) == stable_below
        s.note(x, {"status": "ok", "stable": not side, "growth_per_s": None})
        todo = todo or s.next_values()
    return s


def test_bisection_ends_within_the_tolerance_on_either_side() -> None:
    s = _search(1.0, 5.0, 2.345)
    assert s.status == "ok" and s.lo < 2.345 < s.hi and s.hi - s.lo <= 0.01 * s.value
    t = _search(1.0, 5.0, 2.345, stable_below=False)  # unstable below the edge
    assert t.status == "ok" and t.lo_unstable and t.lo < 2.345 < t.hi
    none = _search(1.0, 5.0, 9.0)
    assert none.status == "stable over [1, 5]: no boundary there" and none.value is None


@pytest.mark.parametrize(("text", "message"), [
    ("actuator.delay=0.01", "--boundary actuator.delay=0.01: expected LO:HI"),
    ("actuator.delay=0.02:0.01", "--boundary actuator.delay=0.02:0.01: needs finite LO < HI"),
])
def test_a_bad_boundary_names_its_key(text: str, message: str) -> None:
    with pytest.raises(SpecError, match=message):
        parse_boundary(text)


def test_bad_boundary_input_exits_1(tmp_path: Path) -> None:
    done = run_sweep("--boundary", "actuator.dely=0.002:0.02", "--out", str(tmp_path / "b"),
                     timeout=120)
    assert done.returncode == 1 and "unknown key 'dely'" in done.stderr
    done = run_sweep("--boundary", "actuator.delay=2:1", "--out", str(tmp_path / "b"),
                     timeout=120)
    assert done.returncode == 1 and "--boundary actuator.delay=2:1" in done.stderr
