"""The benchmark command docs/running.md shows ends by itself and prints its JSON."""

from __future__ import annotations

import json
import os
import re
import shlex
import subprocess
import sys

from ctick_helpers import ROOT


def test_the_documented_benchmark_runs():
    text = (ROOT / "docs" / "running.md").read_text()
    section = text.split("## Compiled tick", 1)[1]
    (command,) = re.findall(r"```sh\n(python tools/bench_ctick\.py[^\n]*)\n```", section)
    argv = shlex.split(command)
    r = subprocess.run([sys.executable, *argv[1:]], capture_output=True, text=True,
                       timeout=300, cwd=ROOT, env={**os.environ, "VCONTROLLER_TICK": ""})
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    ideal = out["stations"]["ideal"]
    for n in ("n1", "n1024"):
        assert set(ideal[n]) == {"python_us", "compiled_us", "ratio", "python_cpu_us",
                                 "compiled_cpu_us", "cpu_ratio"}
    assert ideal["ticks_run"] > 0
