"""Force-rate gains per port DOF (docs/compensation.md, ``gains``): on the MAST station, whose
port DOFs are in mm and kN (X, Y, Z) and in rad and kN*mm (RX, RY, RZ), each DOF's correction
is its own gain times its own measured force rate, and a list of the wrong length, or both
``gain`` and ``gains``, is refused naming the key."""

from __future__ import annotations

import numpy as np
import pytest
from mast_helpers import STATION
from station_helpers import Log, record

from vcontroller.station.build import build_station
from vcontroller.station.config import StationConfigError, load_station
from vcontroller.station.runtime import StationRuntime

GAINS = [0.0, 1e-3, 0.0, -3e-11, 0.0, 2e-11]


def test_each_dof_gets_its_own_gain() -> None:
    """The load cells' noise makes every DOF's force rate move; the compensated command is the
    command plus that DOF's gain times its "Force Rate" (bit for bit: the tick computes both
    sides), and exactly the command where the gain is 0."""
    cfg = load_station(STATION, ["compensator.type=force-rate",
                                 f"compensator.gains={GAINS!r}", "friction.level=0"])
    rt = StationRuntime(build_station(cfg), log=Log())
    rec = record(rt, 256)
    for dof, g in zip(("X", "Y", "Z", "RX", "RY", "RZ"), GAINS, strict=True):
        cmd, comp = rec[f"{dof} Command"], rec[f"{dof} Compensated Command"]
        rate = rec[f"{dof} Force Rate"]
        assert np.any(rate != 0.0), dof
        assert np.array_equal(comp, cmd + g * rate) if g else np.array_equal(comp, cmd), dof


@pytest.mark.parametrize(("sets", "words"), [
    (["compensator.gains=[1e-3, 0.0]"], "one gain per port DOF (6"),
    (["compensator.gains=[0.0, 0.0, 0.0, 0.0, 0.0, 0.0]", "compensator.gain=1e-3"],
     "either gain"),
    (['compensator.gains=["a"]'], "array of finite numbers"),
])
def test_bad_gains_are_refused_naming_the_key(sets: list[str], words: str) -> None:
    with pytest.raises(StationConfigError) as err:
        load_station(STATION, ["compensator.type=force-rate", *sets])
    text = str(err.value)
    assert "compensator.gains" in text and words in text, text
