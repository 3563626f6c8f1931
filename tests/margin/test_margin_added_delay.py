"""stations/rths-benchmark-2020.toml's ``actuator.delay``: a pure delay on what the hybrid
port reads, outside the PI loop, so that the margin it takes off is the predicted margin
(docs/margin.md): 0 leaves the port's readings the rig's own, bit for bit; any other value
delays them by exactly that (a fractional delay between ticks) and nothing else; and
``vcontroller margin`` predicts a margin smaller by the delay, the critical delay unchanged."""

from __future__ import annotations

import math
import re
import shlex
import subprocess
import sys

import numpy as np
import pytest
from margin_helpers import BENCH_STATION, CASE, REPO

from vcontroller import Station
from vcontroller.hybrid.margin import predict_margin
from vcontroller.hybrid.model import load_model

RATE = 4096
RIG = ["Actuator Displacement", "Actuator Force"]
PORT = ["Port Displacement", "Port Force"]
SIGNALS = [*RIG, *PORT, "Actuator Error"]
# the seeded sensor noise moves the measured present delay by this much from one test to
# another (docs/margin.md's table: 10.11 to 10.14 ms over the four cases, PI alone)
NOISE_S = 3e-5


def trace(sets: list[str], ticks: int = 600) -> dict[str, np.ndarray]:
    """The station's signals tick by tick over a 1 mm ramp of 0.05 s and what follows."""
    st = Station.from_file(BENCH_STATION, sets, log=lambda line: None)
    st.run(ticks=1)
    st.ramp({"Actuator": 1.0}, ramp_time=0.05)
    rows = []
    for _ in range(ticks):
        st.run(ticks=1)
        rows.append(st.read(SIGNALS))
    a = np.array(rows)
    return {name: a[:, i] for i, name in enumerate(SIGNALS)}


def test_without_a_delay_the_port_reads_the_rig_bit_for_bit() -> None:
    d = trace([])
    assert np.max(np.abs(d["Actuator Displacement"])) > 0.5  # the ramp was followed
    for rig, port in zip(RIG, PORT, strict=True):
        assert np.array_equal(d[port], d[rig]), port


@pytest.mark.parametrize("delay", [3.0 / RATE, 0.0033])
def test_the_port_reads_the_rig_delay_late_and_the_loop_is_untouched(delay: float) -> None:
    plain, late = trace([]), trace([f"actuator.delay={delay!r}"])
    # the PI loop closes on the undelayed feedback: the rig runs as without the delay
    for name in (*RIG, "Actuator Error"):
        assert np.array_equal(late[name], plain[name]), name
    n, f = math.floor(delay * RATE), delay * RATE - math.floor(delay * RATE)
    for rig, port in zip(RIG, PORT, strict=True):
        x = late[rig]
        k = np.arange(n + 1, len(x))
        # ideal_actuator.calc's interpolation, computed here from the same float64 values;
        # the tolerance is far below the A/D's 0.0038 mm and the force noise's 2.18 N
        want = (1.0 - f) * x[k - n] + f * x[k - n - 1]
        assert late[port][k] == pytest.approx(want, abs=1e-12), port


@pytest.mark.parametrize("sets", [[], ["compensator.type=benchmark"]], ids=["PI", "lead+PI"])
def test_the_predicted_margin_falls_by_the_added_delay(sets: list[str]) -> None:
    model = load_model(CASE[0])
    delay = 0.0033  # 13.5 ticks: not a whole number of them

    def margin(extra: list[str]):
        st = Station.from_file(BENCH_STATION, [*sets, *extra], log=lambda line: None)
        return predict_margin(st, model).critical

    a, b = margin([]), margin([f"actuator.delay={delay}"])
    assert b.critical_delay_s == pytest.approx(a.critical_delay_s, abs=NOISE_S)
    assert b.frequency_hz == pytest.approx(a.frequency_hz, abs=0.01)
    assert b.present_delay_s == pytest.approx(a.present_delay_s + delay, abs=NOISE_S)
    assert b.delay_margin_s == pytest.approx(a.delay_margin_s - delay, abs=NOISE_S)


def test_the_station_files_margin_command_says_what_its_comment_says() -> None:
    text = BENCH_STATION.read_text()
    (line,) = re.findall(r"(?m)^#   (vcontroller margin .*actuator\.delay=.*)$", text)
    at_zero = float(re.search(r"\(([\d.]+) ms at 0 here\)", text)[1])
    delay = float(re.search(r"actuator\.delay=([\d.]+)", line)[1])
    args = shlex.split(line)[1:]
    done = subprocess.run([sys.executable, "-m", "vcontroller", *args], cwd=REPO,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    got = float(re.search(r"margin ([-\d.]+) ms", done.stdout)[1])
    # the comment's figure and the printed margin are both rounded to 0.01 ms, and the
    # prediction moves by NOISE_S with the delay
    assert got == pytest.approx(at_zero - delay * 1e3, abs=0.005 + 0.005 + NOISE_S * 1e3)
