"""`vcontroller sweep --dask` on a real Dask cluster started here on 127.0.0.1 (a scheduler and
two single-threaded workers, each a process of its own, run from an empty folder: the workers
get the station and model files with the cases): the results are the local run's (a failed
and a hanging case among them), a worker killed with SIGKILL mid-sweep loses and repeats no
case, and an address without a scheduler is exit status 1 with a message."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
from sweep_helpers import (
    REPO,
    kill_group,
    rows,
    run_sweep,
    start,
    sweep_command,
    without_timing,
)

distributed = pytest.importorskip("distributed")

DASK = str(Path(sys.executable).parent / "dask")
# one case errs at once (a bad duration), one hangs (1000 s of model time) until --timeout
ARGS = ["--vary", "model.excitation.duration=1,0.9,-1,1000,0.8,0.7,0.6,0.5",
        "--set", "actuator.delay=0.004", "--timeout", "8"]


@dataclass
class Cluster:
    address: str
    client: object
    procs: list[subprocess.Popen]


def connect(address: str, workers: int, timeout: float = 60.0) -> object:
    """A client of the scheduler at ``address`` once ``workers`` workers have joined."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            client = distributed.Client(address, timeout=5, set_as_default=False)
            break
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.5)
    client.wait_for_workers(workers, timeout=max(1.0, deadline - time.monotonic()))
    return client


@contextlib.contextmanager
def cluster_at(folder: Path, scheduler: list[str] | str, workers: list[list[str] | str],
               address: str | None, nworkers: int) -> Iterator[Cluster]:
    """A scheduler and the worker commands (each a list or a shell line, ADDRESS the
    scheduler's), ended on exit; ``address`` None: read from --scheduler-file."""
    procs = [start(scheduler, folder, folder / "scheduler.log")]
    client = None
    try:
        if address is None:  # --scheduler-file: the address once the scheduler wrote it
            file = folder / "scheduler.json"
            deadline = time.monotonic() + 60
            while not file.exists() or not file.read_text().strip().endswith("}"):
                assert procs[0].poll() is None, (folder / "scheduler.log").read_text()
                assert time.monotonic() < deadline, "the scheduler did not start"
                time.sleep(0.2)
            address = json.loads(file.read_text())["address"]
        for i, line in enumerate(workers):
            cmd = line.replace("ADDRESS", address) if isinstance(line, str) else \
                [a.replace("ADDRESS", address) for a in line]
            procs.append(start(cmd, folder, folder / f"worker{i}.log"))
        client = connect(address, nworkers)
        yield Cluster(address, client, procs)
    finally:
        if client is not None:
            client.close()
        for proc in reversed(procs):
            kill_group(proc)


@pytest.fixture(scope="module")
def cluster(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Cluster]:
    folder = tmp_path_factory.mktemp("cluster")  # empty: no station or model files here
    worker = [DASK, "worker", "ADDRESS", "--nworkers", "1", "--nthreads", "1",
              "--no-dashboard"]
    with cluster_at(folder, [DASK, "scheduler", "--host", "127.0.0.1", "--port", "0",
                             "--scheduler-file", str(folder / "scheduler.json"),
                             "--no-dashboard"],
                    [worker, worker], None, 2) as c:
        yield c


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


def test_a_dask_sweep_gives_the_local_results(cluster: Cluster, local: str,
                                              tmp_path: Path) -> None:
    out = tmp_path / "dask"
    done = run_sweep(*ARGS, "--out", str(out), "--dask", cluster.address)
    assert done.returncode == 0, done.stderr
    assert done.stdout == (f"sweep: 8 cases in {out}/results.csv: 6 ok (0 unstable), "
                           "2 failed; 1 plot(s)\n")
    assert without_timing((out / "results.csv").read_text()) == without_timing(local)
    assert done.stderr.count("sweep: case") == 8
    # the same command again: every case is there, nothing runs
    again = run_sweep(*ARGS, "--out", str(out), "--dask", cluster.address)
    assert again.returncode == 0 and "sweep: case" not in again.stderr
    # the hanging case's worker was restarted by its nanny: two workers again
    cluster.client.wait_for_workers(2, timeout=60)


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
