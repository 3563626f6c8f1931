"""The RTHS benchmark's case 1 rehearsed on stations/rths-benchmark-2020.toml (its first
12 s, which hold El Centro's strong motion): the PI alone is stable with every J and the
FEI reported; the uncompensated "Direct" mode (the command driving the plant open loop)
pins the actuator force at its 8.9 kN capacity, which the verdict reports as unstable."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from rehearse_helpers import BENCH_STATION, REPO

CASE1 = REPO / "examples" / "rths-benchmark" / "case1.toml"
RUN_TIMEOUT = 300.0


def rehearse(tmp: Path, *sets: str) -> tuple[subprocess.CompletedProcess, dict]:
    cmd = [sys.executable, "-m", "vcontroller", "rehearse", str(BENCH_STATION), "--model",
           str(CASE1), "--model-set", "excitation.duration=12.0", "--summary", "s.json", "-q"]
    for s in sets:
        cmd += ["--set", s]
    done = subprocess.run(cmd, cwd=tmp, capture_output=True, text=True, timeout=RUN_TIMEOUT)
    assert done.returncode == 0, done.stderr
    return done, json.loads((tmp / "s.json").read_text())


def test_pi_alone_is_stable_with_its_metrics(tmp_path: Path) -> None:
    done, s = rehearse(tmp_path, 'compensator.type="none"')
    assert s["stable"] is True and s["onset_s"] is None and s["unstable_dofs"] == []
    assert s["steps_done"] == s["steps"] == 12 * 4096
    assert all(isinstance(s[f"J{i}"], float) for i in range(1, 10))
    assert s["J1"] > 0.0  # the PI lags: a delay in ms
    assert set(s["fei"]) >= {"amplitude", "frequency_hz", "delay_ms"}
    assert s["fei"]["delay_ms"] > 0.0
    assert 0.0 < s["peak_force"] < 8.9 and s["limit_trips"] == 0
    assert s["energy_error"]["input_J"] > 0.0
    assert done.stdout.startswith("rehearsal on RTHS benchmark 2020 virtual plant: stable")


def test_direct_mode_pins_the_force_and_is_unstable(tmp_path: Path) -> None:
    done, s = rehearse(tmp_path, 'channels[0].mode="Direct"')
    assert s["stable"] is False
    assert s["instability"].startswith('limit tripped: "Saturated Force"')
    assert s["unstable_dofs"] == ["Actuator"]
    assert 0.0 < s["onset_s"] < 12.0
    assert s["peak_force"] >= 8.89  # pinned at the actuator's capacity (sensor noise aside)
    assert s["steps_done"] == s["steps"]  # an indicate limit: the rehearsal goes on
    assert "UNSTABLE" in done.stdout
