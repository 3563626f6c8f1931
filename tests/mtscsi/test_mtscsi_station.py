"""libMtsCsiCom against the real station: ``vcontroller run stations/ideal.toml --protocol csi``
in its own process, driven by tests/mtscsi/driver.cpp the way OpenFresco's ECMtsCsi drives the
CSI (docs/mtscsi.md).  The ideal station reaches every target and measures force = K·d, so
the feedback is the target and K·d, to the rounding of the unit conversions (1e-12).  A station
that drops its hydraulics, goes away or freezes mid-test is an ICsiException with the reason,
within the reply timeout, never a hang."""

from __future__ import annotations

import json
import math
import re
import signal
import tomllib
from pathlib import Path

import pytest
from hybrid_helpers import IDEAL, REPO, ConsoleLink, Station, mtscs
from mtscsi_helpers import RUN_TIMEOUT, Build, parse_steps, run_driver, start_driver

IN, KIP = 25.4, 4.4482216152605  # mm, kN
CFG_1DOF = REPO / "tests" / "mtscsi" / "ideal_1dof.mtscs"  # DOF 1 in inches and kips
K_FILE = tomllib.loads(IDEAL.read_text())["specimen"]["stiffness"]  # kN/mm
RTOL = 1e-12


def close(a: float, b: float, scale: float) -> bool:
    return abs(a - b) <= RTOL * scale


def ideal_csi(*args: str, sets: tuple[str, ...] = ()) -> Station:
    return Station(IDEAL, "--protocol", "csi", *args, sets=list(sets))


def test_ecmtscsi_sequence_in_inches_and_kips(built: Build) -> None:
    """The station file's K: feedback = target in, force = K·d in kip (converted both ways)."""
    k = K_FILE[0][0]
    with ideal_csi() as st:
        proc = run_driver(built, "run", str(CFG_1DOF), "--steps", "25", "--amplitude", "2.5",
                          "--stop", port=st.ports["csi"])
        assert proc.returncode == 0, proc.stderr
        lines = proc.stdout.splitlines()
        assert lines[0] == f"config 1 2 {CFG_1DOF}"
        assert lines[1] == "initial 0 0"
        steps = parse_steps(proc.stdout)
        assert [s.k for s in steps] == list(range(25))
        for s in steps:
            (d,) = s.targets
            disp, force = s.feedback
            assert close(disp, d, abs(d)), s
            expected = k * d * IN / KIP
            assert close(force, expected, abs(expected)), s
        assert lines[-1] == "done"
        st.wait_log(r"\(csi/tcp\): 127\.0\.0\.1:\d+ closed: ")
        assert st.alive()


def test_two_coupled_dofs_force_is_k_times_d(built: Build, tmp_path: Path) -> None:
    """Two control points in mm and kN against a non-symmetric K: force_i = sum_j K_ij d_j."""
    k = [[3.0, -1.5], [0.5, 2.0]]
    cfg = mtscs(tmp_path / "ideal_2dof.mtscs", 2)
    with ideal_csi(sets=(f"specimen.stiffness={json.dumps(k)}",)) as st:
        proc = run_driver(built, "run", str(cfg), "--steps", "30", "--amplitude", "7.5",
                          port=st.ports["csi"])
        assert proc.returncode == 0, proc.stderr
        assert proc.stdout.splitlines()[0] == f"config 2 4 {cfg}"
        steps = parse_steps(proc.stdout)
        assert len(steps) == 30
        for s in steps:
            d1, d2 = s.targets
            disp1, force1, disp2, force2 = s.feedback
            assert close(disp1, d1, abs(d1)) and close(disp2, d2, abs(d2)), s
            for i, f in ((0, force1), (1, force2)):
                terms = [k[i][0] * d1, k[i][1] * d2]
                assert close(f, math.fsum(terms), sum(abs(t) for t in terms)), (s, i)
        assert st.alive()


def _steps_then(proc, n: int) -> list[str]:
    """Let the --wait-stdin driver run ``n`` steps; their output lines."""
    out = []
    assert proc.stdout.readline().startswith("config ")
    assert proc.stdout.readline().startswith("initial ")
    for _ in range(n):
        proc.stdin.write("\n")
        proc.stdin.flush()
        out.append(proc.stdout.readline())
    return out


def _finish(proc, timeout: float = RUN_TIMEOUT) -> tuple[int, str]:
    proc.stdin.write("\n")
    proc.stdin.flush()
    try:
        _, err = proc.communicate(timeout=timeout)
    except Exception:
        proc.kill()
        raise
    return proc.returncode, err


def test_hydraulics_lost_mid_test_is_the_stations_message(built: Build) -> None:
    with ideal_csi("--console", "tcp:0", sets=("specimen.stiffness=[[250.0]]",),
                   ) as st:
        proc = start_driver(built, "run", str(CFG_1DOF), "--steps", "10", "--wait-stdin",
                            port=st.ports["csi"])
        lines = _steps_then(proc, 3)
        assert all(line.startswith("step ") for line in lines), lines
        console = ConsoleLink.tcp(st.console_tcp)
        try:
            console.ok("hsm off")
        finally:
            console.close()
        rc, err = _finish(proc)
        assert rc == 3, err
        assert err.strip() == "ICsiException: runRamp needs state TestRunning (state is Ready)"
        assert st.alive()


def test_station_gone_mid_test_raises_not_hangs(built: Build) -> None:
    with ideal_csi() as st:
        proc = start_driver(built, "run", str(CFG_1DOF), "--steps", "10", "--wait-stdin",
                            port=st.ports["csi"])
        _steps_then(proc, 3)
        st.stop()
        rc, err = _finish(proc)
        assert rc == 3, err
        port = st.ports["csi"]
        assert re.fullmatch(
            rf"ICsiException: (the station at 127\.0\.0\.1:{port} closed the CSI connection"
            rf"|cannot send to 127\.0\.0\.1:{port}: .*"
            rf"|connection to 127\.0\.0\.1:{port} failed: .*)",
            err.strip()), err


def test_station_frozen_mid_test_times_out(built: Build) -> None:
    with ideal_csi() as st:
        proc = start_driver(built, "run", str(CFG_1DOF), "--steps", "10", "--wait-stdin",
                            port=st.ports["csi"], VCONTROLLER_CSI_TIMEOUT="1.5")
        _steps_then(proc, 2)
        st.proc.send_signal(signal.SIGSTOP)
        try:
            rc, err = _finish(proc, timeout=30.0)
        finally:
            st.proc.send_signal(signal.SIGCONT)
        assert rc == 3, err
        port = st.ports["csi"]
        assert err.strip() == (
            f"ICsiException: runRamp: no reply from 127.0.0.1:{port} within 1.51 s")
        assert st.alive()


def test_unknown_channel_is_refused_with_the_stations_message(built: Build, tmp_path: Path) -> None:
    cfg = tmp_path / "ch9.mtscs"
    cfg.write_text(CFG_1DOF.read_text().replace("mts793ControlChannel='DOF 1'",
                                                "mts793ControlChannel='Ch 9'"))
    with ideal_csi() as st:
        proc = run_driver(built, "run", str(cfg), "--steps", "1", port=st.ports["csi"])
        assert proc.returncode == 3
        assert proc.stderr.startswith("ICsiException: ") and "'Ch 9'" in proc.stderr, proc.stderr
        assert proc.stdout == ""
        assert st.alive()


def test_address_from_the_configuration_file(built: Build, tmp_path: Path) -> None:
    with ideal_csi() as st:
        cfg = tmp_path / "addressed.mtscs"
        cfg.write_text(CFG_1DOF.read_text().replace(
            "<Configuration name=''",
            f"<Configuration vcontrollerAddress='127.0.0.1:{st.ports['csi']}' name=''"))
        proc = run_driver(built, "run", str(cfg), "--steps", "2", port=None)
        assert proc.returncode == 0, proc.stderr
        assert len(parse_steps(proc.stdout)) == 2


@pytest.mark.parametrize(("env", "message"), [
    ("nonsense", "ICsiException: VCONTROLLER_CSI='nonsense' is not host:port"),
    ("127.0.0.1:99999", "ICsiException: VCONTROLLER_CSI='127.0.0.1:99999' is not host:port"),
])
def test_bad_address_is_an_icsiexception(built: Build, env: str, message: str) -> None:
    proc = run_driver(built, "run", str(CFG_1DOF), port=None, VCONTROLLER_CSI=env)
    assert proc.returncode == 3
    assert proc.stderr.strip() == message


def test_profile_file_and_run(built: Build, tmp_path: Path) -> None:
    """ICsiProfile reads and writes CSV as vcontroller.csi's Profile does; a waited
    runProfile on the station ends at its last point with force = K·d."""
    from vcontroller.csi import CsiFactory
    from vcontroller.csi.profiles import CsiProfileDataType

    csv = tmp_path / "points.csv"
    csv.write_text("# time, DOF 1 (in)\n0.02,0.5\n0.04,-1.25\n\n0.06,2.0\n")
    saved = tmp_path / "saved.csv"
    with ideal_csi(sets=("specimen.stiffness=[[250.0]]",)) as st:
        proc = run_driver(built, "profile", str(CFG_1DOF), "--csv", str(csv), "--with-time",
                          "--save", str(saved), port=st.ports["csi"])
        assert proc.returncode == 0, proc.stderr
    py = CsiFactory.newProfile()
    py.load(CsiProfileDataType.CsiProfileData_CSVwithTime, csv)
    lines = proc.stdout.splitlines()
    assert lines[0] == f"profile 3 1 {py.getDeltaT()!r}"
    for kind, path in ((CsiProfileDataType.CsiProfileData_CSV, saved),
                       (CsiProfileDataType.CsiProfileData_CSVwithTime, Path(f"{saved}.t"))):
        py.save(kind, tmp_path / "python.csv")
        assert path.read_bytes() == (tmp_path / "python.csv").read_bytes(), kind
    m = re.fullmatch(r"ran (\d+) \| (\S+) (\S+)", lines[1])
    assert m, lines
    assert float(m[2]) == pytest.approx(2.0, rel=RTOL)
    assert float(m[3]) == pytest.approx(250.0 * 2.0 * IN / KIP, rel=RTOL)


def test_profile_file_errors_are_pythons(built: Build, tmp_path: Path) -> None:
    from vcontroller.csi import CsiException, CsiFactory
    from vcontroller.csi.profiles import CsiProfileDataType

    cases = ["0.5,1\n0.25\n", "1,x\n", "0.01,1\n0.03,2\n0.04,3\n", "1,nan\n", "1,2,\n"]
    for text in cases:
        csv = tmp_path / "bad.csv"
        csv.write_text(text)
        with pytest.raises(CsiException) as exc:
            CsiFactory.newProfile().load(CsiProfileDataType.CsiProfileData_CSVwithTime
                                         if text.startswith("0.01") else
                                         CsiProfileDataType.CsiProfileData_CSV, csv)
        args = ["--with-time"] if text.startswith("0.01") else []
        proc = run_driver(built, "profile", str(CFG_1DOF), "--csv", str(csv), *args, port=None)
        assert proc.returncode == 3, text
        assert proc.stderr.strip() == f"ICsiException: {exc.value}", text


def test_a_port_of_another_protocol_is_named_in_the_error(built: Build) -> None:
    """The station's genericClient port refuses a CSI hello: the error says what to run."""
    with Station(IDEAL) as st:
        port = st.ports["genericclient"]
        proc = run_driver(built, "run", str(CFG_1DOF), port=port, VCONTROLLER_CSI_TIMEOUT="2")
        assert proc.returncode == 3
        assert proc.stderr.strip().endswith(
            f"(is 127.0.0.1:{port} the station's CSI port? vcontroller run STATION "
            "--protocol csi)"), proc.stderr
        closed = f"ICsiException: the station at 127.0.0.1:{port} closed the CSI connection"
        assert proc.stderr.startswith(closed), proc.stderr  # the hello is garbage to genericClient
