"""load_cell.calc: the load cell reads the specimen's force plus the swivel friction."""

import numpy as np
from plant_helpers import run


def test_load_cell_adds_swivel_friction_to_the_specimen_force():
    spec = np.linspace(-20.0, 20.0, 50)
    fric = 2.5 * np.sign(np.sin(np.linspace(0.0, 6.0, 50)))
    out = run("load_cell", 1024, 50, {"Specimen Force": spec, "Friction Force": fric})
    np.testing.assert_array_equal(out["Load"], spec + fric)
