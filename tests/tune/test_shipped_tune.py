"""The shipped stations carry a tune a lab would accept before a hybrid test: a 1 mm ramp over
0.05 s, friction and noise as shipped, overshoots by at most 5 % (docs/tuning.md).

The response is read as a lab reads it on the tuning display, averaged over repeated ramps:
the benchmark station's LVDT noise (0.016 mm, 1.6 % of the ramp, per tick) alone would put a
single trace's maximum 5 % above its mean."""

from __future__ import annotations

import numpy as np
import pytest
from tune_helpers import STATIONS

from vcontroller import Station
from vcontroller.tune import loop as lp
from vcontroller.tune import measure

REPEATS = 16
SHIPPED = sorted(STATIONS.glob("*.toml"))


def closed_loop_channels(path) -> list[str]:
    st = Station.from_file(path)
    return [c.name for c in st.channels() if st.control_mode(c.name) == "Displacement"]


@pytest.mark.parametrize("path", SHIPPED, ids=[p.stem for p in SHIPPED])
def test_a_1mm_ramp_overshoots_at_most_5_percent(path):
    channels = closed_loop_channels(path)
    assert channels, f"{path.name} has no channel in displacement control"
    for channel in channels:
        ev: list[str] = []
        st = Station.from_file(path, log=ev.append)
        sigs = measure.prepare(st, channel, ev)
        rate = st.system_rate
        ramp = lp.step_input(rate, 1.0, 0.05, 0.4)
        traces = []
        for _ in range(REPEATS):
            cap = measure.play(st, sigs, ramp, ev, post=round(0.2 * rate))
            assert cap.completed, cap.message
            traces.append(cap.feedback - cap.center)
        mean = np.mean(traces, axis=0)
        fig = lp.step_metrics(cap.command - cap.center, mean, rate, 1.0)
        # 16 ramps: the noise of the mean is a quarter of one trace's (0.4 % on the benchmark
        # station, less elsewhere); the bound is the lab's
        assert fig.overshoot_pct <= 5.0, (path.name, channel, fig)
        assert np.isfinite(fig.rise_s), (path.name, channel, fig)
