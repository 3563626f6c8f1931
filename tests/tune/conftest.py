"""Tune tests: the shared tuning of the uniaxial station (helpers in tune_helpers.py)."""

from __future__ import annotations

import pytest
from tune_helpers import STATIONS, run_tune


@pytest.fixture(scope="session")
def uniaxial_tune(tmp_path_factory):
    """The uniaxial station's displacement channel from the first shipped gains (P = 1.5
    alone: the issue's 19 % ramp and 44 % step overshoot), tuned to the default target."""
    out = tmp_path_factory.mktemp("tune")
    mode = 'channels["Ch 1"].modes["Displacement"]'
    proc = run_tune(str(STATIONS / "uniaxial.toml"), "--channel", "Ch 1",
                    "--set", f"{mode}.P=1.5", "--set", f"{mode}.D=0.0",
                    "--json", str(out / "tune.json"), "--write", str(out / "tuned.toml"),
                    "--plot", str(out / "tune.png"))
    return proc, out
