"""examples/rths-benchmark/margins.py, run as README.md and docs/margin.md show it: every
predicted delay margin of the RTHS benchmark's four cases is confirmed by the boundary the
sweep finds on the added delay (within its final bracket and 3 %, the agreement
docs/sweeps.md checks a boundary against the closed form with), and the README's table is
this run's."""

from __future__ import annotations

import importlib.util
import re
import subprocess
import sys

import pytest
from hybrid_helpers import WATCHDOG
from margin_helpers import REPO

SCRIPT = REPO / "examples" / "rths-benchmark" / "margins.py"
PAGES = [REPO / "README.md"]  # docs/margin.md links to it
HEAD = "| structure | controller | predicted margin, ms | boundary by sweep, ms |"
# 8 boundary searches of 2 to 6 free-vibration rehearsals each: a few minutes on two free
# cores, several times that on a loaded one
BUDGET_S = 1800.0
PRINTED_MS = 0.005  # half the last printed digit of every figure in ms
# the seeded station gives the predicted margins to their last digit; another machine's
# rounding moves them by less than the printed step (as docs/margin.md's own table test)
PREDICTED_MS = 0.015
AGREE = 0.03  # the prediction within 3 % of the bracket the sweep ends with (docs/sweeps.md)


def _script_constants():
    """The script as a module (its folder's name is no package name)."""
    name = "rths_benchmark_margins"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, SCRIPT)
        mod = importlib.util.module_from_spec(spec)
        sys.modules[name] = mod  # its dataclass looks its module up there
        spec.loader.exec_module(mod)
    return sys.modules[name]


def rows(text: str) -> dict[tuple[str, str], list[str]]:
    """The table's rows after its head, by (case, controller)."""
    lines = text.splitlines()
    start = next(i for i, ln in enumerate(lines) if ln.startswith(HEAD))
    out = {}
    for ln in lines[start + 2:]:
        if not ln.startswith("| "):
            break
        cells = [c.strip().replace("\u2212", "-") for c in ln.strip().strip("|").split("|")]
        out[(cells[0], cells[1])] = cells
    return out


def bracket(cell: str) -> tuple[float, float]:
    lo, hi = cell.split(" to ")
    return float(lo), float(hi)


@pytest.fixture(scope="module")
def run() -> str:
    WATCHDOG.arm(BUDGET_S, "examples/rths-benchmark/margins.py")
    done = subprocess.run([sys.executable, str(SCRIPT)], cwd=REPO, capture_output=True,
                          text=True, timeout=BUDGET_S - 60)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    return done.stdout


def test_the_sweep_confirms_every_predicted_margin(run: str) -> None:
    got = rows(run)
    assert len(got) == 8 and {c for _, c in got} == {"lead + PI", "PI alone"}
    tol = _script_constants().TOL
    for key, r in got.items():
        predicted = float(r[2])
        if predicted <= 0:  # unstable as it is: no added delay it is stable with
            assert r[3].startswith("none: unstable over [0.00,"), (key, r)
            assert r[5] == "agrees: unstable as it is", (key, r)
            continue
        lo, hi = bracket(r[4])
        value = float(r[3])
        assert lo <= value <= hi, (key, r)
        # the bisection ends when the bracket is narrower than tol times its middle
        assert hi - lo <= tol * value + 2 * PRINTED_MS, (key, r)
        assert lo * (1 - AGREE) <= predicted <= hi * (1 + AGREE), (key, r)
        assert float(r[5].rstrip(" %")) == pytest.approx(
            100 * (value - predicted) / predicted, abs=0.05 + 100 * 2 * PRINTED_MS / predicted)


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_the_pages_table_is_this_runs(run: str, page) -> None:
    got, shown = rows(run), rows(page.read_text())
    assert set(shown) == set(got)
    tol = _script_constants().TOL
    for key, want in shown.items():
        r = got[key]
        assert float(r[2]) == pytest.approx(float(want[2]), abs=PREDICTED_MS), (key, r, want)
        if not re.match(r"^[-\d.]+$", want[3]):  # no boundary: the same side, the same words
            assert r[3:] == want[3:], (key, r, want)
            continue
        # both final brackets hold the boundary and each is at most tol of it wide: they
        # overlap, and their middles differ by at most tol of the boundary
        (a, b), (c, d) = bracket(r[4]), bracket(want[4])
        assert a <= d + 2 * PRINTED_MS and c <= b + 2 * PRINTED_MS, (key, r, want)
        assert float(r[3]) == pytest.approx(float(want[3]),
                                            abs=tol * float(want[3]) + 2 * PRINTED_MS)
