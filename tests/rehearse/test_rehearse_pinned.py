"""A rehearsal's history is pinned to the bit (docs/rehearsal.md, "In process, over TCP").

The in-process coupling's fast paths (the element's framing, the port session's decoding,
the trial's ramp, the integrator's step, the history rows) must not change a single bit of
what a rehearsal computes: each case below is hashed (SHA-256 of every history array's
bytes, with the step count and the verdict) and compared with the hash the code gave before
those paths were made faster.  Both sides are computed by the project itself on float64
arithmetic in a fixed order (the integrator's matrix-vector product is the same numpy call),
so bit-exact is the right tolerance.  A deliberate change of the numbers (a new integrator
formula, a different station model) updates these hashes in the same commit, saying why.

The cases cover each integrator, one and two experimental DOFs, DOFs out of the model's
order, unit and non-unit port factors, and a rehearsal the verdict stops (diverged).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
from rehearse_helpers import BENCH_STATION, IDEAL, REPO, TWO_DOF_SETS, two_dof_model

from vcontroller import Station
from vcontroller.hybrid.model import load_model
from vcontroller.hybrid.rehearsal import Rehearsal, rehearse

CASE1 = REPO / "examples" / "rths-benchmark" / "case1.toml"
SDOF_DELAY = REPO / "examples" / "models" / "sdof-delay.toml"

THREE_DOF = """\
[model]
mass = [[1.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 1.5]]
stiffness = [[300.0, -100.0, 0.0], [-100.0, 250.0, -150.0], [0.0, -150.0, 150.0]]
damping = {{ rayleigh = {{ zeta = 0.03, modes = [1, 2] }} }}

[integrator]
type = "{integrator}"
dt = 0.005

[excitation]
initial_displacement = [1.0, -2.0, 3.0]
initial_velocity = [0.0, 10.0, 0.0]
duration = 1.0

[[experimental]]
dof = 2
port_dof = 0

[[experimental]]
dof = 0
port_dof = 1
"""


def fingerprint(r: Rehearsal) -> str:
    """SHA-256 of the history (every array's shape, dtype and bytes) and the verdict."""
    h = hashlib.sha256()
    for key in sorted(r.history):
        a = np.ascontiguousarray(r.history[key])
        h.update(f"{key}:{a.shape}:{a.dtype.str}".encode())
        h.update(a.tobytes())
    s = r.summary
    h.update(json.dumps([s["steps_done"], s["stable"], s["onset_s"], s["unstable_dofs"],
                         s["limit_trips"]]).encode())
    return h.hexdigest()


def run_case(name: str, tmp: Path) -> Rehearsal:
    quiet = {"log": lambda line: None}
    if name.startswith("benchmark-case1"):  # CR, 3 DOFs, one experimental, factors 1000, 0.001
        duration = 2.1 if name.endswith("long") else 0.25  # long: 8602 rows, past 8192
        model = load_model(CASE1, [f"excitation.duration={duration}"])
        return rehearse(Station.from_file(BENCH_STATION, **quiet), model)
    if name == "sdof-delay-diverges":  # central difference; the verdict stops it
        model = load_model(SDOF_DELAY, ["excitation.duration=3.0"])
        station = Station.from_file(IDEAL, ["actuator.delay=0.05"], **quiet)
        return rehearse(station, model)
    kind, _, integrator = name.partition(":")
    if kind == "two-dof":  # unit factors, two experimental DOFs in order
        path = two_dof_model(tmp, integrator)
        return rehearse(Station.from_file(IDEAL, TWO_DOF_SETS, **quiet), load_model(path))
    path = tmp / "three-dof.toml"  # experimental DOFs 2 and 0: out of the model's order
    path.write_text(THREE_DOF.format(integrator=integrator))
    station = Station.from_file(IDEAL, ["specimen.stiffness=[[50.0, 0.0], [0.0, 80.0]]"],
                                **quiet)
    return rehearse(station, load_model(path, ["integrator.iterations=3"]
                                         if integrator == "newmark" else []))


# computed with the code before the in-process fast paths (commit b704625); the long case
# crosses the 8192 rows the rehearsal keeps as lists before it parks them as arrays
PINNED = {
    "benchmark-case1": "b10dee4776ac2cbc24bb5d800d94c8a4bd202ffcc8c64f99a871c718ac554cad",
    "benchmark-case1-long": "2379409742f5a04519553074d3791b773a0efc9320f5d1ca2c6ef9b5a119ea0d",
    # the same history as pinned first (bc8094...); its onset is now seen at 0.470 s, not
    # 2.543 s: the growth watch sizes the ideal rig's ±1e15 mm span as 10 m (loop/watch.py)
    "sdof-delay-diverges": "3e0cd738a0bd6de6b135ff3437a1c7307eaf4fd7fcfe0b51f60761ab947d5682",
    "two-dof:central-difference":
        "34cc36388cb362beb3e8c4b2787a02a9de44658c7b643a9a4fafa2422ab7b9d6",
    "two-dof:chen-ricles": "0044fc8eb5188e7f9663eae5abb574f82c074cefa954ae8f508e59098225a912",
    "two-dof:alpha-os": "8cb768ef91ce3621009b9c134c3d862b2d3e6faab9a423717e26c1b99b757b1f",
    "two-dof:kr-alpha": "b36c79ed9961e52bbceb3dd684b5b6baa729f3658b21a7b78856683587f4acbb",
    "two-dof:newmark": "839bd1b92d70c6dd42ae3a8e96aa4eaf3ee65f9a0ae7bcb20370f03e98957975",
    "three-dof:central-difference":
        "86ecc6f4f1b89aa38675c12a65dd527a86a0ad544eda356c5d2a3511d6f55df8",
    "three-dof:chen-ricles": "8d31a61153b5ff41e852d319eb8568812636217b3546ea7a107bad8ac17abee8",
    "three-dof:alpha-os": "b84e49923337bd632cc201c0b8123fd262fbc9b9e4452a521087119a5427980d",
    "three-dof:kr-alpha": "7e135c0615a7b02ebb2d11b0396df5833886a3fccc777b59121bca3140d1dedd",
    "three-dof:newmark": "13c80eaabefc1ad75efde8d6af4cec508a230f004046263bdafb6c7a55db9c5f",
}


@pytest.mark.parametrize("name", sorted(PINNED))
def test_history_is_bit_identical_to_the_pinned_one(name: str, tmp_path: Path) -> None:
    r = run_case(name, tmp_path)
    assert r.summary["steps_done"] > 10
    assert fingerprint(r) == PINNED[name]


def test_the_pinned_cases_cover_a_stop_and_every_integrator(tmp_path: Path) -> None:
    r = run_case("sdof-delay-diverges", tmp_path)
    assert not r.summary["stable"] and r.summary["onset_s"] is not None
    assert r.summary["stopped_by"] == "diverged"
    kinds = {name.partition(":")[2] for name in PINNED if ":" in name}
    assert kinds == {"central-difference", "chen-ricles", "alpha-os", "kr-alpha", "newmark"}
