"""`vcontroller sweep --dask` on a real Dask cluster started here on 127.0.0.1 by the commands
docs/sweeps.md "On a Dask cluster" shows (a scheduler and two single-threaded worker
processes, run from an empty folder: the workers get the station and model files with the
cases): the results are the local run's (a failed and a hanging case among them), a cut
sweep continues with the same command, a worker killed with SIGKILL mid-sweep loses and
repeats no case, the page's sweep prints what it shows, and an address without a scheduler
is exit status 1 with a message."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
from doc_helpers import repo_view, venv_shell
from sweep_helpers import (
    REPO,
    blocks_in,
    free_port,
    kill_group,
    rows,
    run_sweep,
    section,
    start,
    sweep_command,
    without_timing,
)

distributed = pytest.importorskip("distributed")

DOC = REPO / "docs" / "sweeps.md"
# one case errs at once (a bad duration), one hangs (1000 s of model time) until --timeout
ARGS = ["--vary", "model.excitation.duration=1,0.9,-1,1000,0.8,0.7,0.6,0.5",
        "--set", "actuator.delay=0.004", "--timeout", "8"]


def doc_lines() -> list[str]:
    """The Dask section's shell lines: scheduler, worker, sweep."""
    lines = [ln for b in blocks_in(section(DOC, "On a Dask cluster")[1], "sh")
             for ln in b.splitlines() if ln.strip()]
    assert len(lines) == 3 and lines[0].startswith("dask scheduler ") and \
        lines[1].startswith("dask worker ") and lines[2].startswith("vcontroller sweep ")
    return lines


@dataclass
class Cluster:
    address: str
    client: object
    procs: list[subprocess.Popen]
    port: int


def connect(address: str, workers: int, procs: list[subprocess.Popen],
            timeout: float = 90.0) -> object:
    """A client of the scheduler at ``address`` once ``workers`` workers have joined."""
    deadline = time.monotonic() + timeout
    while True:
        assert all(p.poll() is None for p in procs), "a cluster process ended"
        try:
            client = distributed.Client(address, timeout=5, set_as_default=False)
            break
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.5)
    client.wait_for_workers(workers, timeout=max(1.0, deadline - time.monotonic()))
    return client


@pytest.fixture(scope="module")
def cluster(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Cluster]:
    """The page's scheduler and worker commands as written, HOST this machine and 8786 a
    free port, run from an empty folder (no station or model files there): a scheduler and
    two worker processes (each under its nanny)."""
    folder = tmp_path_factory.mktemp("cluster")
    port = free_port()
    scheduler, worker, _ = (ln.replace("HOST", "127.0.0.1").replace("8786", str(port))
                            for ln in doc_lines())
    procs = [start(scheduler, folder, folder / "scheduler.log")]
    client = None
    try:
        procs.append(start(worker, folder, folder / "worker.log"))
        address = f"tcp://127.0.0.1:{port}"
        client = connect(address, 2, procs)
        yield Cluster(address, client, procs, port)
    finally:
        if client is not None:
            client.close()
        for proc in reversed(procs):
            kill_group(proc)


@pytest.fixture(scope="module")
def local(tmp_path_factory: pytest.TempPathFactory) -> str:
    """The local run of ARGS: the results every Dask run must give."""
    out = tmp_path_factory.mktemp("local") / "out"
    done = run_sweep(*ARGS, "--out", str(out), "--jobs", "2")
    assert done.returncode == 0, done.stderr
    assert done.stdout == (f"sweep: 8 cases in {out}/results.csv: 6 ok (0 unstable), "
                           "2 failed; 1 plot(s)\n")
    got = {r["case"]: r["status"] for r in rows(out)}
    assert got["2"].startswith("error: ModelError: ") and got["3"] == "timeout after 8 s"
    return (out / "results.csv").read_text()


def test_a_dask_sweep_gives_the_local_results_and_continues_a_cut_one(
        cluster: Cluster, local: str, tmp_path: Path) -> None:
    out = tmp_path / "dask"
    done = run_sweep(*ARGS, "--out", str(out), "--dask", cluster.address)
    assert done.returncode == 0, done.stderr
    assert done.stdout == (f"sweep: 8 cases in {out}/results.csv: 6 ok (0 unstable), "
                           "2 failed; 1 plot(s)\n")
    assert without_timing((out / "results.csv").read_text()) == without_timing(local)
    assert done.stderr.count("sweep: case") == 8
    # interrupted after four cases and a line cut short: the same command continues it
    cut = (out / "results.csv").read_text().splitlines(keepends=True)
    (out / "results.csv").write_text("".join(cut[:5]) + cut[5][:9])
    again = run_sweep(*ARGS, "--out", str(out), "--dask", cluster.address)
    assert again.returncode == 0, again.stderr
    assert again.stderr.count("sweep: case") == 4  # no finished case run twice
    assert without_timing((out / "results.csv").read_text()) == without_timing(local)
    cluster.client.wait_for_workers(2, timeout=60)  # the hanging case's worker replaced


def test_the_pages_dask_sweep_prints_what_it_shows(cluster: Cluster, tmp_path: Path) -> None:
    line = doc_lines()[2].replace("HOST", "127.0.0.1").replace("8786", str(cluster.port))
    done = venv_shell(line, repo_view(tmp_path), 300.0, start_new_session=True)
    assert done.returncode == 0, done.stderr[-3000:]
    shown = blocks_in(section(DOC, "On a Dask cluster")[1], "text")
    assert done.stdout == shown[0]
    grid = rows(tmp_path / "delay-study")
    growing = {(r["actuator.delay"], r["model.model.damping"]) for r in grid
               if float(r["growth_per_s"]) > 0}
    assert growing == {("0.008", "6000"), ("0.012", "6000"), ("0.012", "10000")}


def test_a_worker_killed_mid_sweep_loses_and_repeats_no_case(cluster: Cluster, local: str,
                                                             tmp_path: Path) -> None:
    client = cluster.client
    client.wait_for_workers(2, timeout=60)
    out = tmp_path / "killed"
    proc = subprocess.Popen(sweep_command(*ARGS, "--out", str(out), "--dask",
                                          cluster.address),
                            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    killed = None
    try:
        deadline = time.monotonic() + 120
        while killed is None and time.monotonic() < deadline:
            assert proc.poll() is None, "the sweep ended before a worker was killed"
            done = (out / "results.csv").read_text().count("\n") - 1 \
                if (out / "results.csv").exists() else 0
            busy = [w for w, keys in client.processing().items()
                    if any(str(k).startswith("vcontroller-sweep-") for k in keys)]
            if done >= 2 and busy:  # a case is on it now: it dies with the worker
                pid = client.run(os.getpid, workers=[busy[0]])[busy[0]]
                os.kill(pid, signal.SIGKILL)
                killed = busy[0]
            time.sleep(0.05)
        assert killed is not None, "no case was running on a worker"
        stdout, stderr = proc.communicate(timeout=180)
    finally:
        kill_group(proc)
    assert proc.returncode == 0, stderr
    assert "8 cases" in stdout
    assert stderr.count("sweep: case") == 8
    assert [r["case"] for r in rows(out)] == [str(i) for i in range(8)]  # each once
    assert without_timing((out / "results.csv").read_text()) == without_timing(local)
    assert killed not in client.scheduler_info()["workers"]
    client.wait_for_workers(2, timeout=60)  # its nanny started another


def test_an_address_without_a_scheduler_is_exit_1_with_a_message(tmp_path: Path) -> None:
    import socket

    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = tmp_path / "none"
    done = run_sweep("--vary", "actuator.delay=0,0.002", "--out", str(out), "--dask",
                     f"tcp://127.0.0.1:{port}", timeout=90)
    assert done.returncode == 1
    assert done.stderr.startswith(f"vcontroller sweep: --dask tcp://127.0.0.1:{port}: no "
                                  "Dask scheduler answered there within 10 s")
    assert not out.exists()  # nothing written
    bad = run_sweep("--vary", "actuator.delay=0", "--out", str(out), "--dask", "nonsense",
                    timeout=90)
    assert bad.returncode == 1
    assert bad.stderr == ("vcontroller sweep: --dask nonsense: not a scheduler's address "
                          "(missing port number in address 'nonsense'); e.g. "
                          "tcp://HOST:8786\n")


def test_a_boundary_search_runs_on_the_cluster(cluster: Cluster, tmp_path: Path) -> None:
    from test_sweep_boundary import K_E, K_N, M, critical_delay

    out = tmp_path / "boundary"
    done = run_sweep("--set", "model.excitation.duration=3", "--boundary",
                     "actuator.delay=0.008:0.013", "--tol", "0.2", "--out", str(out),
                     "--dask", cluster.address)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("boundary of actuator.delay: ")
    row = rows_of(out / "boundary.csv")[0]
    lo, value, hi = float(row["lo"]), float(row["value"]), float(row["hi"])
    assert lo < value < hi and hi - lo <= 0.2 * value  # four trials
    assert lo <= critical_delay(M, 1.0e4, K_N, K_E) * 1.03 and \
        hi >= critical_delay(M, 1.0e4, K_N, K_E) * 0.97


def rows_of(path: Path) -> list[dict[str, str]]:
    import csv

    with open(path, newline="") as f:
        return list(csv.DictReader(f))
