"""The excitation signals of the characterization tests (vcontroller/ident/excitation.py),
and the numpydoc docstrings of the characterization modules."""

from __future__ import annotations

import inspect
import sys
from pathlib import Path

import numpy as np
import pytest

import vcontroller.commands.characterize as command
import vcontroller.ident.characterize as characterize
import vcontroller.ident.excitation as excitation
from vcontroller.ident.excitation import MAX_TICKS, ExcitationError, make_excitation

TESTS_DIR = Path(__file__).resolve().parents[1]
if str(TESTS_DIR) not in sys.path:
    sys.path.insert(0, str(TESTS_DIR))

import docstring_check as dc  # noqa: E402

RATE = 1024
KINDS = [("square", {"frequency": 2.0}), ("sine", {"frequency": 3.0}),
         ("sweep", {"band": (1.0, 20.0)}), ("noise", {"band": (0.0, 30.0)})]


@pytest.mark.parametrize(("test", "kw"), KINDS, ids=[k for k, _ in KINDS])
def test_starts_at_zero_and_stays_within_the_amplitude(test: str, kw: dict) -> None:
    ex = make_excitation(test, RATE, 1.5, 2.0, repeats=2, **kw)
    x = ex.values
    assert x[0] == (1.5 if test == "square" else 0.0)  # a square wave steps at once
    assert ex.peak <= 1.5 and ex.peak > 1.4
    assert len(x) == 2 * ex.repeat_ticks
    if test in ("sweep", "noise"):
        assert abs(x[-1]) < 1e-3 * 1.5  # faded out: no step when the test ends


def test_square_and_sine_run_whole_cycles() -> None:
    ex = make_excitation("sine", RATE, 1.0, 1.3, frequency=2.0)
    assert ex.description["cycles"] == 3 and ex.repeat_ticks == round(1.5 * RATE)
    sq = make_excitation("square", RATE, 1.0, 0.1, frequency=2.0)
    assert sq.description["cycles"] == 1  # at least one
    assert set(sq.values[:RATE // 4]) == {1.0} and set(sq.values[RATE // 4:]) == {-1.0}


def test_noise_seed_and_no_dc() -> None:
    a = make_excitation("noise", RATE, 1.0, 2.0, band=(0.0, 50.0), seed=4, repeats=3)
    b = make_excitation("noise", RATE, 1.0, 2.0, band=(0.0, 50.0), seed=4, repeats=3)
    c = make_excitation("noise", RATE, 1.0, 2.0, band=(0.0, 50.0), seed=5, repeats=3)
    assert np.array_equal(a.values, b.values) and not np.array_equal(a.values, c.values)
    # no DC even with F1 = 0: the noise is about the centre command (the middle repeat is
    # untouched by the fades)
    n = a.repeat_ticks
    assert abs(np.mean(a.values[n:2 * n])) < 1e-12


def test_too_long_a_test_is_refused() -> None:
    with pytest.raises(ExcitationError, match="longer than the longest test"):
        make_excitation("sine", RATE, 1.0, MAX_TICKS / RATE, frequency=1.0, repeats=2)
    with pytest.raises(ExcitationError, match="holds no frequency"):
        make_excitation("noise", RATE, 1.0, 1.0, band=(0.1, 0.5))


def _own_names(mod) -> list[str]:
    """The module's public functions and classes (not what it imports)."""
    return [n for n, o in vars(mod).items() if not n.startswith("_")
            and (inspect.isclass(o) or inspect.isfunction(o))
            and o.__module__ == mod.__name__]


ITEMS = [(f"{mod.__name__.rsplit('.', 1)[-1]}.{name}", obj)
         for mod in (excitation, characterize, command)
         for name, obj in dc.api_items(mod, _own_names(mod))]


@pytest.mark.parametrize(("name", "obj"), ITEMS, ids=[name for name, _ in ITEMS])
def test_docstring(name: str, obj: object) -> None:
    assert dc.problems(name, obj) == []
