"""docs/mtscsi.md, run: its shell block (build the library, compile the driver, start the
ideal station, drive it, stop it) does what the page says, and the build script explains a
missing compiler.  The session's ``built`` fixture is the page's first two lines
(mtscsi_helpers.build), so the library every test in tests/mtscsi uses is the page's."""

from __future__ import annotations

import os
import re
import socket
import subprocess
import sys
from pathlib import Path

from hybrid_helpers import REPO, WATCHDOG
from mtscsi_helpers import DOC, DOC_OUT, RUN_TIMEOUT, Build, doc_sh_block

README = REPO / "README.md"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_the_build_is_the_pages_and_installs_the_header(built: Build) -> None:
    lines = doc_sh_block()
    assert lines[0] == f"sh tools/build_mtscsi.sh {DOC_OUT}"
    assert f"-I {DOC_OUT}/include" in lines[1] and f"-L {DOC_OUT}/lib -lMtsCsiCom" in lines[1]
    assert built.header.read_bytes() == (REPO / "mtscsi" / "include" / "MtsCsi.h").read_bytes()
    assert "sh tools/build_mtscsi.sh OUT" in README.read_text()
    assert "docs/mtscsi.md" in README.read_text()


def test_the_pages_session_runs(built: Build) -> None:
    """The station in the background (8090 -> a free port), the driver, then ``kill %1``."""
    lines = doc_sh_block()[2:]
    assert lines[0].endswith("&") and lines[-1] == "kill %1", lines
    port = str(free_port())
    env = dict(os.environ, PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}")
    env.pop("VCONTROLLER_CSI", None)
    station = subprocess.Popen(
        ["bash", "-c", "exec " + lines[0][:-1].replace("8090", port)], cwd=REPO, env=env,
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    WATCHDOG.register(station)
    try:
        assert station.stdout is not None
        first = station.stdout.readline()  # blocks; the watchdog bounds it
        assert first.strip() == f"listening csi {port}", first
        (drive,) = lines[1:-1]
        cmd = drive.replace("8090", port).replace(DOC_OUT, str(built.out))
        proc = subprocess.run(["sh", "-c", cmd], cwd=REPO, env=env, capture_output=True,
                              text=True, timeout=RUN_TIMEOUT)
        assert proc.returncode == 0, proc.stderr
        out = proc.stdout.splitlines()
        text = DOC.read_text()
        assert out[0] == "config 1 2 tests/mtscsi/ideal_1dof.mtscs" and f"`{out[0]}`" in text
        assert out[1] == "initial 0 0" and f"`{out[1]}`" in text
        assert len(out) == 6 and out[-1] == "done"  # config, initial, 3 steps, done
        for line in out[2:-1]:
            m = re.fullmatch(r"step \d+ (\S+) \| (\S+) (\S+)", line)
            assert m, line
            d, disp, force = map(float, m.groups())
            assert abs(disp - d) <= 1e-12 * abs(d)
            assert abs(force - 250.0 * d * 25.4 / 4.4482216152605) <= 1e-12 * abs(force)
    finally:
        station.terminate()  # kill %1
        station.wait(timeout=30)
    assert station.returncode == 0  # a clean stop


def test_the_build_script_says_how_to_install_gxx(tmp_path: Path) -> None:
    proc = subprocess.run(["sh", "tools/build_mtscsi.sh", str(tmp_path / "out")], cwd=REPO,
                          env=dict(os.environ, CXX="no-such-g++"), capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 1
    assert "sudo apt-get install g++" in proc.stderr
    assert not (tmp_path / "out").exists()
    usage = subprocess.run(["sh", "tools/build_mtscsi.sh"], cwd=REPO, capture_output=True,
                           text=True, timeout=60)
    assert usage.returncode == 2 and "usage: sh tools/build_mtscsi.sh OUT" in usage.stderr


def test_the_benchmark_runs_short(built: Build) -> None:
    """tools/bench_mtscsi.py's command, short and on the session's build (no speed asserted)."""
    import json

    proc = subprocess.run(
        [sys.executable, "tools/bench_mtscsi.py", "--steps", "20", "--rounds", "1",
         "--prebuilt", str(built.out)], cwd=REPO, capture_output=True, text=True,
        timeout=RUN_TIMEOUT * 2)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert out["steps"] == 20 and out["cpp_steps_per_s"] > 0 and out["python_steps_per_s"] > 0
    assert out["ratio_cpp_over_python"] > 0
