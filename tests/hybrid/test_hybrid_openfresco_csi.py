"""issue #4 §4: the ShadowSite, GenericTCP and CSI paths through the real station.

``vcontroller run stations/ideal.toml --clock fast --protocol shadowsite|generictcp|csi
--port 0`` in its own process, driven by the byte-exact OpenFresco replay clients
(tests/clients/openfresco_clients.py) and by the ``vcontroller.csi`` client (the two-DOF
CSI unit test against the same station served in process, docs/python-api.md).  The ideal
station reaches every target exactly and measures force = K·d, so the values must be exact:
displacement = target, force = K·d (summed as the station does), the echoed trial velocity
and acceleration, and a station time that advances by exactly one port ramp per trial.
"""

from __future__ import annotations

import itertools
import json
import math
import tomllib
from pathlib import Path

import pytest
from hybrid_helpers import IDEAL, InProcessStation, Station, matvec, mtscs, ramp_to
from openfresco_clients import generic_tcp_client, shadow_site_client, sine_steps

from vcontroller.csi import CsiControllerState, CsiException, CsiFactory

K2N = [[3.0, -1.5], [0.5, 2.0]]  # kN/mm, not symmetric
RATE = 1024  # ideal.toml system_rate
RAMP_TICKS = max(1, round(  # ideal.toml's port ramp time in whole ticks (at least one)
    tomllib.loads((Path(__file__).resolve().parents[2] / "stations" / "ideal.toml").read_text())
    ["ports"][0]["ramp_time"] * RATE))
IN, KIP = 25.4, 4.4482216152605  # mm, kN


def ideal(protocol: str, k: list[list[float]] = K2N) -> Station:
    return Station(IDEAL, "--protocol", protocol, sets=[f"specimen.stiffness={json.dumps(k)}"])


def ideal_in_process(protocol: str, k: list[list[float]] = K2N) -> InProcessStation:
    return InProcessStation(IDEAL, "--protocol", protocol,
                            sets=[f"specimen.stiffness={json.dumps(k)}"])


def test_shadow_site_replay_through_the_station() -> None:
    n = 2
    size_trial, size_out = (n, n, n, 0, 1), (n, n, n, n, 1)  # an expElement's sizes
    steps = sine_steps(40, size_trial, amplitude=7.5)
    with ideal("shadowsite") as st:
        site = shadow_site_client(
            "127.0.0.1",
            st.ports["shadowsite"],
            steps,
            site_tag=7,
            size_trial=size_trial,
            size_out=size_out,
            timeout=30.0,
        )
        assert site.version == 2.8 and site.actor_tag == 1.0  # version echoed (§5.17)
        assert site.die_reply == [4.0, 1.0]  # the mandatory DIE reply
        assert len(site.daq) == len(steps)
        times = []
        for step, daq in zip(steps, site.daq, strict=True):
            assert daq[0:2] == list(step.disp)  # displacement = target, exactly
            assert daq[2:4] == list(step.vel)  # trial velocity and acceleration echoed
            assert daq[4:6] == list(step.accel)
            assert daq[6:8] == matvec(K2N, step.disp)  # force = K·d, exactly
            times.append(daq[8])
        steps_dt = [b - a for a, b in itertools.pairwise(times)]
        assert steps_dt == [RAMP_TICKS / RATE] * (len(times) - 1)  # time moves only on demand
        st.wait_log(r"ShadowSite: site 7 connected \(OpenFresco version 2\.8\)")
        st.wait_log(r'2 DOFs -> "DOF 1", "DOF 2" \(dataSize 256\)')
        st.wait_log(r"ended the session \(DIE\)")
        assert st.alive()


def test_generic_tcp_replay_through_the_station() -> None:
    n = 2
    size_ctrl, size_daq = (n, 0, 0, 0, 0), (n, 0, 0, n, 0)  # -ctrlModes 1 0 0 0 0 ...
    steps = sine_steps(40, size_ctrl, amplitude=12.0)
    lines = ["# OpenFresco GenericTCP init file", "controlMode displacement 2"]
    with ideal("generictcp") as st:
        res = generic_tcp_client(
            "127.0.0.1",
            st.ports["generictcp"],
            steps,
            size_ctrl=size_ctrl,
            size_daq=size_daq,
            init_lines=lines,
            timeout=30.0,
        )
        assert res.initial_daq == [0.0, 0.0, 0.0, 0.0]  # [3, zeros] then [6]
        for step, daq in zip(steps, res.daq, strict=True):
            assert daq == [*step.disp, *matvec(K2N, step.disp)]
        for text in lines:  # init-file lines reach the log (the stale bytes do not)
            st.wait_log(rf"\): 127\.0\.0\.1:\d+: {text}$")
        st.wait_log(r"closed: peer closed the connection after DIE")
        assert st.alive()


def test_csi_client_through_the_station(tmp_path: Path) -> None:
    k = [[250.0]]
    cfg = mtscs(tmp_path / "ideal_dof1.mtscs", 1)
    with ideal("csi", k) as st:
        ctl = CsiFactory.newController(port=st.ports["csi"], timeout=30.0)
        S = CsiControllerState
        try:
            ctl.loadConfiguration(str(cfg))
            assert ctl.getState() == S.CsiCtlrReady
            ctl.startHardware()
            assert ctl.getState() == S.CsiCtlrHardwareReady
            ctl.startTest()
            assert ctl.getState() == S.CsiCtlrTestRunning
            for target in (1.5, -2.25, 40.0, 1e-3, 0.0, -7.125):
                rid = ramp_to(ctl, [target])
                expected = [target, k[0][0] * target]
                assert ctl.acquireFeedback(rid) == expected  # captured at ramp completion
                assert ctl.acquireFeedback(-1) == expected  # the current feedback
                buf = [math.nan, math.nan]
                assert ctl.acquireFeedback(rid, buf) is True and buf == expected
            rid = ramp_to(ctl, [3.0], ramp_time=0.2, wait=False)  # returns at once
            assert ctl.acquireFeedback(rid) == [3.0, 750.0]  # waits for the ramp
            t_fb = ctl.getFeedbackTime()
            assert t_fb > 0.0
            ctl.stopTest()
            assert ctl.getState() == S.CsiCtlrHardwareReady
            with pytest.raises(CsiException, match="runRamp needs state TestRunning"):
                ramp_to(ctl, [9.0])
            ctl.stopHardware()
            assert ctl.getState() == S.CsiCtlrReady
            assert ctl.acquireFeedback(-1) == [3.0, 750.0]  # holds its last command
            ctl.reset()
            assert ctl.getState() == S.CsiCtlrInitial
            with pytest.raises(CsiException, match="needs state"):
                ctl.acquireFeedback(-1)
        finally:
            ctl.close()
        st.wait_log(r"\(csi/tcp\): 127\.0\.0\.1:\d+ connected")
        st.wait_log(r"\(csi/tcp\): 127\.0\.0\.1:\d+ closed: ")
        assert st.alive()


def test_csi_two_dofs_in_inches_and_kips(tmp_path: Path) -> None:
    """Coupled K through two control points, with DimensionUnitSet conversion both ways."""
    cfg = mtscs(tmp_path / "ideal_2dof_in.mtscs", 2, length="in", force="kip")
    with (
        ideal_in_process("csi") as st,
        CsiFactory.newController(port=st.ports["csi"], timeout=30.0) as ctl,
    ):
        ctl.loadConfiguration(cfg)
        ctl.startHardware()
        ctl.startTest()
        for targets in ([0.5, -0.25], [-1.0, 2.0], [0.0, 0.0]):
            fb = ctl.acquireFeedback(ramp_to(ctl, targets))
            f_kip = [f / KIP for f in matvec(K2N, [t * IN for t in targets])]
            expected = [targets[0], f_kip[0], targets[1], f_kip[1]]
            assert fb == pytest.approx(expected, rel=1e-12, abs=1e-12)
        ctl.stopTest()
        ctl.stopHardware()
        ctl.reset()
