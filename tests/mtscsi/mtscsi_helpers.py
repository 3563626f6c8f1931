"""Helpers for the C++ CSI library's tests: build it as docs/mtscsi.md says, run the driver
(tests/mtscsi/driver.cpp, ECMtsCsi's call sequence) against a station, read its output.

The driver prints ``step k targets... | feedback...`` with 17 significant digits, so the
test reads back the exact doubles the library handed to the program.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

import pytest
from hybrid_helpers import REPO, WATCHDOG

DOC = REPO / "docs" / "mtscsi.md"
DOC_OUT = "build/mtscsi"  # the output folder the page's commands use
BUILD_TIMEOUT = 300.0  # one g++ run of three files; ~30 s on a loaded 2-core machine
RUN_TIMEOUT = 60.0  # a driver run; a hang is a failure, never a stuck test


@dataclass
class Build:
    out: Path
    lib: Path
    header: Path
    driver: Path


def doc_sh_block() -> list[str]:
    """The command lines of docs/mtscsi.md's first shell block."""
    text = DOC.read_text()
    blocks = re.findall(r"^```sh\n(.*?)^```$", text, flags=re.S | re.M)
    assert blocks, "docs/mtscsi.md has no ```sh block"
    return [line.strip() for line in blocks[0].splitlines() if line.strip()]


def require_gxx() -> None:
    if shutil.which("g++") is None:
        pytest.fail(
            "g++ is not installed, so the C++ CSI library cannot be built or tested: "
            "sudo apt-get install g++ (tools/test.sh installs it)"
        )


def build(out: Path) -> Build:
    """Run the page's build and driver-compile lines with ``build/mtscsi`` -> ``out``."""
    require_gxx()
    lines = doc_sh_block()
    assert lines[0].startswith("sh tools/build_mtscsi.sh "), lines[0]
    assert lines[1].startswith("g++ "), lines[1]
    for line in lines[:2]:
        cmd = line.replace(DOC_OUT, str(out))
        proc = subprocess.run(["sh", "-c", cmd], cwd=REPO, capture_output=True, text=True,
                              timeout=BUILD_TIMEOUT)
        assert proc.returncode == 0, f"$ {cmd}\n{proc.stdout}\n{proc.stderr}"
    b = Build(out, out / "lib" / "libMtsCsiCom.so", out / "include" / "MtsCsi.h", out / "driver")
    assert b.lib.is_file() and b.header.is_file() and b.driver.is_file()
    return b


def env_for(port: int | None, **extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("VCONTROLLER_CSI")}
    if port is not None:
        env["VCONTROLLER_CSI"] = f"127.0.0.1:{port}"
    env.update(extra)
    return env


def run_driver(b: Build, *args: str, port: int | None, timeout: float = RUN_TIMEOUT,
               **env: str) -> subprocess.CompletedProcess[str]:
    """The driver to its end (killed, and the test failed, past ``timeout``)."""
    try:
        return subprocess.run([str(b.driver), *args], cwd=REPO, env=env_for(port, **env),
                              capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired as exc:
        pytest.fail(f"driver {' '.join(args)} hung past {timeout} s: {exc.stdout!r} {exc.stderr!r}")


def start_driver(b: Build, *args: str, port: int | None, **env: str) -> subprocess.Popen[str]:
    """The driver in the background with piped stdin/stdout (``--wait-stdin`` steps)."""
    proc = subprocess.Popen([str(b.driver), *args], cwd=REPO, env=env_for(port, **env),
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, bufsize=1)
    WATCHDOG.register(proc)
    return proc


@dataclass
class Step:
    k: int
    targets: list[float]
    feedback: list[float]


def parse_steps(stdout: str) -> list[Step]:
    steps = []
    for line in stdout.splitlines():
        if line.startswith("step "):
            head, _, fb = line.partition(" | ")
            words = head.split()
            steps.append(Step(int(words[1]), [float(w) for w in words[2:]],
                              [float(w) for w in fb.split()]))
    return steps
