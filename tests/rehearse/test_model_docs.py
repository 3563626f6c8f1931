"""docs/model-file.md, run: its Python blocks print what the page shows, its TOML block is the
shipped example, every key of the model file is documented, and its numeric claims hold."""

from __future__ import annotations

import itertools
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from vcontroller.hybrid import model as model_module
from vcontroller.hybrid.integrators import amplification, make_integrator
from vcontroller.hybrid.model import load_model
from vcontroller.hybrid.reference import reference_response

REPO = Path(__file__).resolve().parents[2]
DOC = REPO / "docs" / "model-file.md"


def fenced() -> list[tuple[str, str]]:
    return re.findall(r"^```(\w+)\n(.*?)^```$", DOC.read_text(), flags=re.S | re.M)


def python_blocks_with_output() -> list[tuple[str, str]]:
    found = fenced()
    pairs = []
    for (kind, body), (next_kind, next_body) in itertools.pairwise(found):
        if kind == "python":
            assert next_kind == "text", "every Python block is followed by its output"
            pairs.append((body, next_body))
    return pairs


@pytest.mark.parametrize("index", range(len(python_blocks_with_output())))
def test_python_blocks_print_what_the_page_shows(index: int) -> None:
    code, shown = python_blocks_with_output()[index]
    done = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout == shown


def test_the_toml_block_is_the_shipped_example() -> None:
    (block,) = [body for kind, body in fenced() if kind == "toml"]
    text = (REPO / "examples/models/two-storey.toml").read_text()
    assert text[text.index("[model]"):] == block


def test_every_key_is_documented() -> None:
    doc = DOC.read_text()
    for table, keys in model_module._KEYS.items():
        if table in ("", "model.units", "model.damping", "model.damping.rayleigh"):
            continue  # tables themselves and the inline forms, shown in their rows
        heading = f"### `[{table}]`" if table != "experimental" else "### `[[experimental]]`"
        assert heading in doc, heading
        section = doc[doc.index(heading):]
        section = section[: section.index("\n### ", 5) if "\n### " in section[5:] else None]
        for key in keys:
            assert f"| `{key}` |" in section, (table, key)
    for name in model_module.INTEGRATOR_NAMES:
        assert f"| `{name}` |" in doc


def test_newmark_underestimated_stiffness_claim() -> None:
    """The page: K_e = k/2, one pass, radius 5.8 at high Om (3 + 2 sqrt 2 = 5.83 seen)."""
    radius = max(np.max(np.abs(np.linalg.eigvals(amplification("newmark", om, estimate=0.5))))
                 for om in np.geomspace(1.0, 1e4, 30))
    assert radius == pytest.approx(5.83, abs=0.01)


def test_the_example_error_is_second_order() -> None:
    """The page: the two-storey run's 0.004 mm is 100 times smaller at dt = 0.0001 s."""
    errors = []
    for dt in ("0.001", "0.0001"):
        m = load_model(REPO / "examples/models/two-storey.toml", [f"integrator.dt={dt}"])
        k_e = np.zeros((2, 2))
        k_e[0, 0] = 1.0e6
        integ = make_integrator(m, k_e)

        def spring(d: np.ndarray, k_e: np.ndarray = k_e) -> np.ndarray:
            return k_e @ d

        integ.start(spring)
        out = [integ.d.copy()]
        for _ in range(m.nsteps):
            integ.step(spring)
            out.append(integ.d.copy())
        ref = reference_response(m)
        assert ref is not None
        errors.append(float(np.max(np.abs(np.array(out) - ref["displacement"]))))
    assert errors[0] / errors[1] == pytest.approx(100, rel=0.05)
