"""issue #4 §4: unchanged openseespy genericClient models against the real station.

The ideal station (K set with --set) on the fast clock, the openseespy model
(tests/clients/opensees_models.py) in its own process.  The 2-DOF cases (the §2.6 trace) run
against ``vcontroller run stations/ideal.toml --clock fast``, over TCP and UDP, so the command
line's path stays covered end to end; the others against the same station served in the test
process (``Station.serve``, docs/python-api.md).  The ideal station reaches
every trial exactly and measures force = K·d, so the hybrid run must equal the same model
with an ordinary elastic element (``--reference``) to 1e-12 relative: Newmark/Newton,
explicit Newmark and a static analysis; 1, 2 and 6 basic DOFs (6 with a non-symmetric K);
over TCP and UDP.  A station with K transposed must *not* match (the comparison can fail).
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from hybrid_helpers import (
    IDEAL,
    K1,
    K2,
    K6,
    AnyStation,
    InProcessStation,
    Station,
    max_rel_diff,
    model_args,
    run_model,
)

SECTION_2_6 = {  # wire-protocols.md §2.6: the final state and samples (one openseespy build)
    "final_u": -0.05505825743454179,
    "final_f": -5.505825743454179,
    "u_first": -5.746767514361565e-06,
    "u_100": -0.1028678652601522,
}
K_BY_NDOF = {1: K1, 2: K2, 6: K6}


def stiffness_set(k: list[list[float]]) -> str:
    return f"specimen.stiffness={json.dumps(k)}"


@pytest.fixture(scope="module")
def stations() -> Iterator[Callable[..., AnyStation]]:
    """One station per (K, transport), started on first use, serving client after client:
    ``vcontroller run`` for the 2-DOF K, in process for the others."""
    running: dict[tuple[str, bool], AnyStation] = {}

    def get(k: list[list[float]], udp: bool) -> AnyStation:
        key = (json.dumps(k), udp)
        st = running.get(key)
        if st is None or not st.alive():
            kind = Station if k == K2 else InProcessStation
            st = kind(IDEAL, *(["--udp"] if udp else []), sets=[stiffness_set(k)])
            running[key] = st
        return st

    yield get
    for st in running.values():
        st.stop()


@pytest.fixture(scope="session")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Callable[..., dict]:
    """``--reference`` runs (elastic elements, no server), each computed once."""
    tmp = tmp_path_factory.mktemp("reference")
    done: dict[str, dict] = {}

    def get(ndof: int, analysis: str, steps: int, k: list[list[float]]) -> dict:
        key = json.dumps([ndof, analysis, steps, k])
        if key not in done:
            out = tmp / f"ref-{len(done)}.json"
            done[key] = run_model(None, model_args(ndof, analysis, steps, k), out)
            assert done[key]["mode"] == "reference"
        return done[key]

    return get


def assert_matches(result: dict, ref: dict, steps: int) -> None:
    assert result["mode"] == "genericClient"
    assert result["status"] == 0 and result["steps"] == ref["steps"] == steps
    assert result["time"] == ref["time"]
    assert max_rel_diff(result["disp"], ref["disp"]) <= 1e-12
    assert max_rel_diff(result["force"], ref["force"]) <= 1e-12
    assert max(abs(v) for row in ref["disp"] for v in row) > 1e-4  # something happened


CASES = [(ndof, analysis) for ndof in (1, 2, 6) for analysis in ("newmark", "explicit", "static")]


@pytest.mark.parametrize("transport", ["tcp", "udp"])
@pytest.mark.parametrize(("ndof", "analysis"), CASES, ids=[f"{n}dof-{a}" for n, a in CASES])
def test_model_against_ideal_station_matches_elastic_reference(
    ndof: int,
    analysis: str,
    transport: str,
    stations: Callable[..., AnyStation],
    reference: Callable[..., dict],
    tmp_path: Path,
) -> None:
    udp = transport == "udp"
    k = K_BY_NDOF[ndof]
    steps = 300 if (ndof, analysis) == (2, "newmark") else 150
    st = stations(k, udp)
    args = model_args(ndof, analysis, steps, k, *(["--udp"] if udp else []))
    result = run_model(st.port, args, tmp_path / "gc.json", station=st)
    ref = reference(ndof, analysis, steps, k)
    assert_matches(result, ref, steps)
    if ndof == 6:
        assert ref["element"] == "linearElasticSpring"  # the full, non-symmetric K
    if (ndof, analysis) == (2, "newmark"):
        # The ideal station reproduces the elastic model; another openseespy/BLAS build differs
        # from the §2.6 trace only by round-off through the same arithmetic: 1e-12 of the peak.
        peak_u = max(abs(v) for row in ref["disp"] for v in row)
        peak_f = max(abs(v) for row in ref["force"] for v in row)
        assert result["disp"][-1][0] == pytest.approx(SECTION_2_6["final_u"], abs=1e-12 * peak_u)
        assert result["force"][-1][0] == pytest.approx(SECTION_2_6["final_f"], abs=1e-12 * peak_f)
        assert result["disp"][0][0] == pytest.approx(SECTION_2_6["u_first"], abs=1e-12 * peak_u)
        assert result["disp"][100][0] == pytest.approx(SECTION_2_6["u_100"], abs=1e-12 * peak_u)
    # the station mapped the client's DOFs and saw it end properly
    chans = ", ".join(f'"DOF {i}"' for i in range(1, ndof + 1))
    dofs = f"{ndof} DOF{'s' if ndof > 1 else ''}"
    hits = st.wait_log(rf"(udp|tcp)\): (\S+): {dofs} -> {re.escape(chans)}")
    peer = re.search(rf"\): (\S+): {dofs} ->", hits[-1]).group(1)  # type: ignore[union-attr]
    st.wait_log(rf"{re.escape(peer)} ended the session \(DIE\)")
    assert st.alive()


def test_transposed_stiffness_at_the_station_is_detected(
    stations: Callable[..., AnyStation], reference: Callable[..., dict], tmp_path: Path
) -> None:
    """Negative control: the station with Kᵀ gives a different answer than K's reference."""
    k_t = [list(col) for col in zip(*K6, strict=True)]
    st = stations(k_t, False)
    result = run_model(st.port, model_args(6, "static", 50, K6), tmp_path / "t.json", station=st)
    ref = reference(6, "static", 50, K6)
    assert result["status"] == 0
    assert max_rel_diff(result["disp"], ref["disp"]) > 1e-6
