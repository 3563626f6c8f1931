"""Smoke test of the client material: tools/null_server.py and the openseespy model script
(tests/clients/opensees_models.py) in two separate processes, under a watchdog.

The genericClient run must equal the ``--reference`` run (same model, ordinary elastic
elements) to 1e-12 relative; the §2.6 model must also hit the documented numbers and message
counts.  ``--session`` puts GenericClientSession between the real openseespy client and the
null server, so the session is checked against real client bytes as well.  The real station
replaces the null server in later end-to-end tests.
"""

from __future__ import annotations

import importlib.util
import json
import select
import subprocess
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

import pytest
from port_helpers import CLIENTS, REPO


@pytest.fixture(scope="module", autouse=True)
def openseespy_installed() -> None:
    """The project's test set-up installs openseespy: without it these tests fail, loudly."""
    if importlib.util.find_spec("openseespy") is None:
        pytest.fail("openseespy not found: install it (tools/setup.sh does); the real-client "
                    "tests need it")

PY = sys.executable
MODELS = CLIENTS / "opensees_models.py"
NULL_SERVER = REPO / "tools" / "null_server.py"
WATCHDOG_S = 90.0  # a genericClient whose server died spins forever (§5.8)
K2 = [[100.0, -100.0], [-100.0, 100.0]]
K6 = [  # not symmetric: a row-major/column-major mix-up changes the answer
    [400.0, 20.0, 0.0, 0.0, 5.0, 0.0],
    [-10.0, 300.0, 15.0, 0.0, 0.0, 0.0],
    [0.0, 25.0, 500.0, 0.0, 0.0, 0.0],
    [0.0, 0.0, 0.0, 200.0, 0.0, 3.0],
    [2.0, 0.0, 0.0, 0.0, 250.0, 0.0],
    [0.0, 0.0, 0.0, -4.0, 0.0, 150.0],
]
# The §2.6 numbers come from one openseespy build; another may round differently.  The model's
# Newton test (NormDispIncr 1e-10) accepts a step once its displacement increment is below
# 1e-10, so the state is defined to about that: displacements to 1e-9, forces to k·1e-9.
DISP_ABS = 1e-9
FORCE_ABS = K2[0][0] * DISP_ABS
SECTION_2_6_COUNTS = {"3": 901, "15": 1, "10": 1200, "14": 1500, "13": 600, "5": 300, "99": 1}
EXPLICIT_COUNTS = {"3": 601, "15": 1, "14": 600, "10": 600, "5": 300, "99": 1}


def model_args(ndof: int, analysis: str, steps: int, k: list[list[float]]) -> list[str]:
    return [
        *("--ndof", str(ndof), "--analysis", analysis, "--steps", str(steps)),
        *("--k-json", json.dumps(k)),
    ]


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Callable[..., dict]:
    """``--reference`` runs, each model computed once per module."""
    tmp = tmp_path_factory.mktemp("reference")
    done: dict[tuple[int, str, int, str], dict] = {}

    def get(ndof: int, analysis: str, steps: int, k: list[list[float]]) -> dict:
        key = (ndof, analysis, steps, json.dumps(k))
        if key not in done:
            out = tmp / f"ref-{len(done)}.json"
            cmd = [PY, str(MODELS), "--reference", *model_args(ndof, analysis, steps, k)]
            proc = subprocess.run(
                [*cmd, "--out", str(out)], capture_output=True, text=True, timeout=WATCHDOG_S
            )
            assert proc.returncode == 0, proc.stderr
            done[key] = json.loads(out.read_text())
        return done[key]

    return get


def run_pair(
    tmp: Path, server_k: list[list[float]], client: list[str], server: Sequence[str] = ()
) -> tuple[dict, dict]:
    """Start the null server, wait for LISTENING, run the client; kill both on a hang."""
    cmd = [PY, str(NULL_SERVER), "--port", "0", "--k-json", json.dumps(server_k)]
    srv = subprocess.Popen(
        [*cmd, "--timeout", str(WATCHDOG_S), *server],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    cli = None
    try:
        ready, _, _ = select.select([srv.stdout], [], [], 15.0)
        assert ready, "null server did not start"
        line = srv.stdout.readline()  # type: ignore[union-attr]
        assert line.startswith("LISTENING "), line + srv.stderr.read()  # type: ignore[union-attr]
        port = line.split()[1]
        out = tmp / "client.json"
        cli = subprocess.Popen(
            [PY, str(MODELS), "--port", port, *client, "--out", str(out)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            _, cli_err = cli.communicate(timeout=WATCHDOG_S)
        except subprocess.TimeoutExpired:
            pytest.fail("openseespy client hung (watchdog)")
        srv_out, srv_err = srv.communicate(timeout=15.0)
        assert cli.returncode == 0, cli_err[-2000:]
        assert srv.returncode == 0, srv_err[-2000:]
        return json.loads(out.read_text()), json.loads(srv_out.strip().splitlines()[-1])
    finally:
        for proc in (cli, srv):
            if proc is not None and proc.poll() is None:
                proc.kill()
                proc.wait()


def max_rel_diff(a: list[list[float]], b: list[list[float]]) -> float:
    """max |a - b| over all samples, relative to max |b|."""
    scale = max(abs(v) for row in b for v in row) or 1.0
    assert len(a) == len(b) and all(len(x) == len(y) for x, y in zip(a, b, strict=True))
    pairs = (pair for ra, rb in zip(a, b, strict=True) for pair in zip(ra, rb, strict=True))
    return max(abs(x - y) for x, y in pairs) / scale


def assert_matches(result: dict, ref: dict, steps: int) -> None:
    assert result["mode"] == "genericClient" and ref["mode"] == "reference"
    assert result["status"] == 0 and result["steps"] == ref["steps"] == steps
    assert result["time"] == ref["time"]
    assert max_rel_diff(result["disp"], ref["disp"]) <= 1e-12
    assert max_rel_diff(result["force"], ref["force"]) <= 1e-12
    assert max(abs(v) for row in ref["disp"] for v in row) > 1e-4  # something happened


@pytest.mark.parametrize("server", [[], ["--session"], ["--udp"]], ids=["plain", "session", "udp"])
def test_section_2_6_model(server: list[str], tmp_path: Path, reference: Callable) -> None:
    client = model_args(2, "newmark", 300, K2) + (["--udp"] if "--udp" in server else [])
    result, stats = run_pair(tmp_path, K2, client, server)
    ref = reference(2, "newmark", 300, K2)
    assert_matches(result, ref, 300)
    assert ref["element"] == "truss"
    # §2.6 final state, t = 3.0, and two samples on the way
    assert result["disp"][-1][0] == pytest.approx(-0.05505825743454179, rel=0, abs=DISP_ABS)
    assert result["force"][-1][0] == pytest.approx(-5.505825743454179, rel=0, abs=FORCE_ABS)
    assert result["disp"][0][0] == pytest.approx(-5.746767514361565e-06, rel=0, abs=DISP_ABS)
    assert result["disp"][100][0] == pytest.approx(-0.1028678652601522, rel=0, abs=DISP_ABS)
    assert stats["counts"] == SECTION_2_6_COUNTS


def test_explicit_and_small_data_size(tmp_path: Path, reference: Callable) -> None:
    client = [*model_args(2, "explicit", 300, K2), "--data-size", "16"]
    result, stats = run_pair(tmp_path, K2, client, ["--session"])
    assert_matches(result, reference(2, "explicit", 300, K2), 300)
    assert stats["counts"] == EXPLICIT_COUNTS


@pytest.mark.parametrize(
    ("ndof", "analysis", "k", "server"),
    [
        (1, "newmark", [[100.0]], []),
        (1, "static", [[100.0]], ["--session"]),
        (2, "static", K2, []),
        (6, "newmark", K6, ["--session"]),
        (6, "explicit", K6, []),
        (6, "static", K6, ["--session", "--udp"]),
    ],
)
def test_models_match_their_elastic_reference(
    ndof: int,
    analysis: str,
    k: list[list[float]],
    server: list[str],
    tmp_path: Path,
    reference: Callable,
) -> None:
    client = model_args(ndof, analysis, 150, k) + (["--udp"] if "--udp" in server else [])
    result, stats = run_pair(tmp_path, k, client, server)
    ref = reference(ndof, analysis, 150, k)
    assert_matches(result, ref, 150)
    assert stats["counts"]["99"] == 1 and stats["counts"]["5"] == 150
    if ndof == 6:
        assert ref["element"] == "linearElasticSpring"


def test_a_transposed_stiffness_is_detected(tmp_path: Path, reference: Callable) -> None:
    """Negative control: a server that sends K row-major (K transposed) must not match."""
    k_t = [list(col) for col in zip(*K6, strict=True)]
    result, _ = run_pair(tmp_path, k_t, model_args(6, "static", 50, K6))
    ref = reference(6, "static", 50, K6)
    assert max_rel_diff(result["disp"], ref["disp"]) > 1e-6
