"""docs/hybrid.md, run: its shell blocks print what the page shows, its Python snippet runs, and
each claim about the ports holds against the real station and real openseespy processes:
ticks per Newmark/Linear step, the client waiting through a program hold (console hold and an
error detector), and the Rayleigh damping of zeroLength (only with -doRayleigh 1) against
genericClient (by default)."""

from __future__ import annotations

import itertools
import json
import math
import os
import re
import signal
import socket
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from hybrid_helpers import (
    IDEAL,
    PY,
    REPO,
    UNIAXIAL,
    WATCHDOG,
    ConsoleLink,
    GcClient,
    InProcessStation,
    Station,
    doubles,
    kill,
    recv_exact,
)

DOC = REPO / "docs" / "hybrid.md"
EXAMPLE = REPO / "examples" / "hybrid_sdof.py"
COMMAND_TIMEOUT = 120.0
PEAKS = re.compile(r"^(.*): (\d+) steps, peak displacement (\S+) mm, peak force (\S+) kN$")


def blocks(lang: str) -> list[str]:
    text = DOC.read_text()
    found = re.findall(r"^```(\w+)\n(.*?)^```$", text, flags=re.S | re.M)
    return [body for kind, body in found if kind == lang]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def run_shell_block(block: str, cwd: Path) -> list[str]:
    """Run a page's shell block line by line as a user would: a line ending in ``&`` starts
    the station in the background (the next line runs once it prints ``listening``, which is
    what the page's ``sleep`` waits for), ``kill %1`` stops it (it must end cleanly), every
    other line must exit 0 within its timeout.  Returns the foreground lines' stdout."""
    port = str(free_port())
    env = dict(os.environ, PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}")
    background: subprocess.Popen | None = None
    out: list[str] = []
    try:
        for line in block.splitlines():
            line = line.replace("8090", port).strip()
            if not line or line.startswith("#"):
                continue
            if line.endswith("&"):
                background = subprocess.Popen(
                    ["bash", "-c", f"exec {line[:-1]}"], cwd=cwd, env=env,
                    stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
                WATCHDOG.register(background)
                assert background.stdout is not None
                first = background.stdout.readline()  # blocks; the watchdog bounds it
                assert first.strip() == f"listening genericclient {port}", first
            elif line.startswith("sleep "):
                continue  # the listening line above is the deterministic form of the wait
            elif line == "kill %1":
                assert background is not None
                background.send_signal(signal.SIGTERM)
                assert background.wait(timeout=COMMAND_TIMEOUT) == 0
                background = None
            else:
                proc = subprocess.run(["bash", "-c", line], cwd=cwd, env=env, text=True,
                                      capture_output=True, timeout=COMMAND_TIMEOUT)
                assert proc.returncode == 0, f"{line}\n{proc.stdout}\n{proc.stderr}"
                out += [ln.replace(port, "8090") for ln in proc.stdout.splitlines()]
    finally:
        if background is not None:
            kill(background)
    return out


def workdir(tmp_path: Path) -> Path:
    """The repository's stations, calcs and examples beside the run's outputs."""
    for name in ("stations", "calcs", "examples"):
        (tmp_path / name).symlink_to(REPO / name)
    return tmp_path


def test_every_shell_block_runs_and_prints_what_the_page_shows(tmp_path: Path) -> None:
    shell, shown = blocks("sh"), blocks("text")
    assert len(shell) == 1 and len(shown) == 1
    printed = run_shell_block(shell[0], workdir(tmp_path))
    expected = shown[0].splitlines()
    assert len(printed) == len(expected), printed
    for got, want in zip(printed, expected, strict=True):
        g, w = PEAKS.match(got), PEAKS.match(want)
        assert g and w, (got, want)
        assert g.group(1, 2) == w.group(1, 2)
        for i in (3, 4):  # printed to 3 decimals; another openseespy build may round differently
            assert float(g.group(i)) == pytest.approx(float(w.group(i)), abs=1.5e-3)
    assert (tmp_path / "hybrid.json").exists() and (tmp_path / "reference.json").exists()


def test_the_python_snippet_gives_zerolength_its_rayleigh_damping(tmp_path: Path) -> None:
    """The page's zeroLength line in a free vibration with stiffness-proportional damping:
    with it the motion decays at the damping ratio beta_K omega / 2; without the flag, never."""
    (snippet,) = blocks("python")
    script = textwrap.dedent(f"""\
        import json, math, sys
        import openseespy.opensees as ops
        flag = sys.argv[1] == "1"
        k, m = 1.19, 0.0075
        omega = math.sqrt(k / m)
        ops.wipe()
        ops.model("basic", "-ndm", 1, "-ndf", 1)
        ops.node(1, 0.0); ops.node(2, 0.0); ops.fix(1, 1); ops.mass(2, m)
        ops.uniaxialMaterial("Elastic", 1, k)
        if flag:
        {textwrap.indent(snippet.strip(), "    ")}
        else:
            ops.element("zeroLength", 1, 1, 2, "-mat", 1, "-dir", 1)
        ops.rayleigh(0.0, 2 * 0.05 / omega, 0.0, 0.0)
        ops.setNodeDisp(2, 1, 1.0, "-commit")
        ops.constraints("Plain"); ops.numberer("Plain"); ops.system("BandGeneral")
        ops.algorithm("Linear"); ops.integrator("Newmark", 0.5, 0.25); ops.analysis("Transient")
        period = 2 * math.pi / omega
        peaks = []
        for cycle in range(5):
            peak = 0.0
            for _ in range(200):
                ops.analyze(1, period / 200)
                peak = max(peak, abs(ops.nodeDisp(2, 1)))
            peaks.append(peak)
        print(json.dumps(peaks))
        """)
    path = tmp_path / "free_vibration.py"
    path.write_text(script)
    runs = {}
    for flag in ("1", "0"):
        proc = subprocess.run([PY, str(path), flag], capture_output=True, text=True,
                              timeout=COMMAND_TIMEOUT)
        assert proc.returncode == 0, proc.stderr
        runs[flag] = json.loads(proc.stdout.splitlines()[-1])
    # damped: each cycle's peak is exp(-2 pi zeta) of the last (zeta = 5 %: 0.73)
    damped, undamped = runs["1"], runs["0"]
    for a, b in itertools.pairwise(damped):
        assert b / a == pytest.approx(math.exp(-2 * math.pi * 0.05), rel=0.02)
    assert min(undamped) > 0.99 * max(undamped)  # the trapezoidal rule keeps the amplitude


def sdof(tmp_path: Path, name: str, *args: str) -> dict:
    out = tmp_path / f"{name}.json"
    proc = subprocess.run([PY, str(EXAMPLE), *args, "--out", str(out)], capture_output=True,
                          text=True, timeout=COMMAND_TIMEOUT, cwd=REPO)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return json.loads(out.read_text())


def peak_rel_diff(a: dict, b: dict) -> float:
    scale = max(map(abs, b["disp"]))
    return max(abs(x - y) for x, y in zip(a["disp"], b["disp"], strict=True)) / scale


def test_zerolength_matches_genericclient_only_with_do_rayleigh(tmp_path: Path) -> None:
    """Against the ideal station the genericClient model takes its stiffness-proportional
    Rayleigh damping; the zeroLength reference only with -doRayleigh 1.  The two then differ by
    round-off through the same arithmetic (1e-12 of the peak); without the flag by tens of %.
    Mass-proportional damping acts at the nodes: there the flag changes nothing."""
    common = ("--duration", "10")
    with InProcessStation(IDEAL, sets=["specimen.stiffness=[[1.19]]"]) as st:
        port = str(st.ports["genericclient"])
        hybrid = {kind: sdof(tmp_path, f"gc-{kind}", "--port", port, "--damping-kind", kind,
                             *common) for kind in ("stiffness", "mass")}
    for kind in ("stiffness", "mass"):
        with_flag = sdof(tmp_path, f"ref-{kind}", "--reference", "--damping-kind", kind, *common)
        without = sdof(tmp_path, f"bare-{kind}", "--reference", "--damping-kind", kind,
                       "--no-do-rayleigh", *common)
        assert len(hybrid[kind]["disp"]) == len(with_flag["disp"]) == 500
        assert peak_rel_diff(hybrid[kind], with_flag) <= 1e-12
        if kind == "stiffness":
            assert peak_rel_diff(without, with_flag) > 0.1
        else:
            assert peak_rel_diff(without, with_flag) <= 1e-12


def test_a_newmark_linear_step_takes_two_ramps(tmp_path: Path) -> None:
    """One trial when the element is created, then two per step (predictor and solution),
    each a ramp of round(ramp_time x rate) ticks; plus one start-up tick (hydraulics)."""
    summary = tmp_path / "summary.json"
    steps, ramp_ticks = 20, round(0.01 * 1024)
    with Station(IDEAL, "--summary-json", str(summary),
                 sets=["specimen.stiffness=[[1.19]]", "ports[0].ramp_time=0.01"]) as st:
        port = str(st.ports["genericclient"])
        out = sdof(tmp_path, "gc", "--port", port, "--duration", str(steps * 0.02))
        assert len(out["disp"]) == steps
        st.wait_log(r"ended the session \(DIE\)")
    assert json.loads(summary.read_text())["ticks"] == 1 + ramp_ticks * (1 + 2 * steps)


def test_a_program_hold_makes_the_client_wait_until_run(tmp_path: Path) -> None:
    with InProcessStation(IDEAL, "--console", "tcp:0", sets=["specimen.stiffness=[[2.0]]"],
                          wait_for=("listening", "console tcp")) as st:
        assert st.console_tcp
        con = ConsoleLink.tcp(st.console_tcp)
        client = GcClient(st.ports["genericclient"], 1)
        assert client.force([1.0]) == [2.0]
        con.ok("hold")
        client.trial([3.0])
        st.wait_log(r": trial waits: the program is hold \(reset and run to go on\)$")
        client.sock.sendall(client.msg(10.0))  # getForce
        client.sock.settimeout(1.0)
        with pytest.raises(TimeoutError):
            recv_exact(client.sock, 8 * client.ds)  # the client waits
        assert "program hold" in con.ok("status")[0]
        client.sock.settimeout(30.0)
        con.ok("run")
        assert doubles(recv_exact(client.sock, 8 * client.ds))[0] == 6.0
        # a second hold in the same session is logged as the first was
        con.ok("hold")
        client.trial([4.0])
        st.wait_log(r": trial waits: the program is hold \(reset and run to go on\)$", count=2)
        con.ok("run")
        assert client.query(10.0)[0] == 8.0
        client.die()
        client.close()
        con.close()
        assert st.alive()


def test_an_error_detector_holds_the_program_and_the_log_says_why(tmp_path: Path) -> None:
    """uniaxial.toml: a 60 mm trial in 0.05 s leaves the feedback > 5 mm behind: the error
    detector holds the program mid-ramp and the query waits; raising the limit, reset and run
    let the ramp finish and the reply go out."""
    with InProcessStation(UNIAXIAL, "--console", "tcp:0",
                          wait_for=("listening", "console tcp")) as st:
        assert st.console_tcp
        con = ConsoleLink.tcp(st.console_tcp)
        client = GcClient(st.ports["genericclient"], 1)
        client.trial([60.0])
        client.sock.sendall(client.msg(10.0))
        client.sock.settimeout(2.0)
        with pytest.raises(TimeoutError):
            recv_exact(client.sock, 8 * client.ds)
        st.wait_log(r'^vcontroller: limit limits\[2\]: "Ch 1 Error" crossed its upper limit 5 '
                    r"-> program hold at ")
        assert "program hold" in con.ok("status")[0]
        assert any("TRIPPED" in ln and '"Ch 1 Error"' in ln for ln in con.ok("limits"))
        con.ok('limit "Ch 1 Error" upper 100')
        con.cmd("reset")
        con.ok("run")
        client.sock.settimeout(60.0)
        force = doubles(recv_exact(client.sock, 8 * client.ds))[0]
        # the reply is the force at the tick the ramp ends, not after settling: the valve
        # (about 400 mm/s open) leaves the actuator behind a 0.05 s ramp to 60 mm, and with the
        # fast clock no tick has run since, so the station still reads that force
        assert 0.0 < force < 0.9 * 1.19 * 60.0
        assert con.read("Ch 1 Force") == [force]
        client.die()
        client.close()
        con.close()
        assert st.alive()


def test_the_commands_in_the_sdof_example_docstring_run(tmp_path: Path) -> None:
    """examples/hybrid_sdof.py shows a uniaxial-station run and a reference: both end, all 500
    steps.  The station's lag, swivel friction and noise act between the model's command and
    its force, so the hybrid peak is not the reference's (with the shipped tune the friction
    damps it; with the first, overshooting tune it grew: examples/rehearsal_demo.py)."""
    import ast

    doc = ast.get_docstring(ast.parse(EXAMPLE.read_text()))
    assert doc
    commands = [ln.strip() for ln in doc.splitlines() if ln.startswith("    ")]
    assert len(commands) == 3 and commands[0].endswith("&"), commands
    printed = run_shell_block("\n".join(commands), workdir(tmp_path))
    (station, reference) = (PEAKS.match(ln) for ln in printed)
    assert station and reference, printed
    assert station.group(1) == "station port 8090" and reference.group(1) == "reference"
    assert station.group(2) == reference.group(2) == "500"
    ref_peak, station_peak = float(reference.group(3)), float(station.group(3))
    assert 0.0 < station_peak < 2 * ref_peak
    # the realistic station is not the ideal one: more than its noise (5 um) apart
    assert abs(station_peak - ref_peak) > 0.1
