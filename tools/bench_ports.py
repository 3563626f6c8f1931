#!/usr/bin/env python3
"""Hybrid-port benchmark: the real station against tools/null_server.py; prints JSON.

1. ``model``: wall time of the wire-protocols.md §2.6 openseespy model (ndof 2, Newmark ½ ¼ /
   Newton, 300 steps, 4503 messages) through genericClient, against
   ``vcontroller run stations/ideal.toml --clock fast`` and against the null server (no
   station, no physics: the baseline).  Rounds are interleaved (station, null, station, …),
   each with a fresh server process; the time is the model's own analysis time (build to
   last step, excluding the Python and openseespy start-up), min and median over the rounds.
   Target: station / null <= 1.3.
2. ``messages``: messages per second sustained on one connection by a Python client sending
   trial + getForce pairs (3 then 10, two writes, like genericClient) and waiting for each
   reply, against the ideal station and the null server; also pipelined (``--window``
   pairs in flight), which shows the server's own throughput without the round trip.
3. ``profile`` (``--profile``): the station under cProfile while the pair client runs; the
   functions with the most own time, in µs per message.

Two more servers split the difference.  ``station_1tick_ramp`` is the same station with
``--set ports[0].ramp_time=0.0`` (each trial ramps in one tick instead of ten: the ideal
station needs no ramp, it reaches every command exactly).  ``ports_stub`` is the real Hub,
HybridPort and GenericClientSession in front of a stub station (ramps done at once, force =
K·d, no ticks), driven by the same loop shape as ``run_fast``.  station − ports_stub is what
the station (ticks, ramps, pending_ticks) costs; ports_stub − null is what the port layer
costs.

Every process is separate (openseespy holds the GIL) and runs under a timeout.  The machine
may be shared: trust the minimum, compare within one run.

    python tools/bench_ports.py [--rounds 5] [--pairs 5000] [--profile]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import socket
import statistics
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PY = sys.executable
MODELS = ROOT / "tests" / "clients" / "opensees_models.py"
NULL_SERVER = ROOT / "tools" / "null_server.py"
IDEAL = ROOT / "stations" / "ideal.toml"
K2 = [[100.0, -100.0], [-100.0, 100.0]]
TARGET_RATIO = 1.3
TIMEOUT = 300.0
TCP_QUICKACK = getattr(socket, "TCP_QUICKACK", None)
KINDS = ("station", "station_1tick_ramp", "ports_stub", "null")


class StubStation:
    """Just enough StationControl for HybridPort: instant ramps, force = K·d, no ticks."""

    name = "stub"
    system_rate = 1024

    def __init__(self, k: list[list[float]]) -> None:
        from types import SimpleNamespace

        n = len(k)
        self.k = k
        self.channels = [f"DOF {i + 1}" for i in range(n)]
        self.cfg = SimpleNamespace(
            specimen=SimpleNamespace(
                stiffness=k, ndof=n, channels=self.channels, damping=None, mass=None
            )
        )
        self.cmd = dict.fromkeys(self.channels, 0.0)
        self.seq = 0

    def program_state(self) -> str:
        return "run"

    def notify(self, message: str) -> None:  # no console listens here
        pass

    def time(self) -> float:
        return 0.0

    def ramp(self, targets: dict[str, float], ramp_time: float) -> int:
        self.cmd.update(targets)
        self.seq += 1
        return self.seq

    def ramp_done(self, ramp_id: int) -> bool:
        return True

    def pending_ticks(self) -> int:
        return 0

    def read(self, names: list[str]) -> list[float]:
        d = [self.cmd[c] for c in self.channels]
        out = []
        for name in names:
            ch, _, kind = name.rpartition(" ")
            i = self.channels.index(ch)
            out.append(
                d[i]
                if kind == "Displacement"
                else sum(kij * dj for kij, dj in zip(self.k[i], d, strict=True))
            )
        return out

    def matrix(self, kind: str, dofs: list[str]) -> list[list[float]]:
        n = len(dofs)
        return self.k if kind in ("k_init", "k_tangent") else [[0.0] * n for _ in range(n)]


def serve_stub() -> int:
    """The ports_stub server (run in its own process by Server("ports_stub"))."""
    sys.path.insert(0, str(ROOT))
    from vcontroller.ports.server import open_ports
    from vcontroller.ports.transport import Hub
    from vcontroller.station.config import DofCfg, PortCfg

    station = StubStation(K2)
    dofs = [DofCfg(c, f"{c} Displacement", f"{c} Force") for c in station.channels]
    hub = Hub(log=lambda m: None)
    (port,) = open_ports(hub, station, [PortCfg("genericclient", 0, dofs=dofs)], hub.log)
    print(f"listening genericclient {port.port}", flush=True)
    deadline = time.monotonic() + 600
    while time.monotonic() < deadline and not (port.connections and not port.clients):
        if station.pending_ticks():  # the run_fast loop shape, with nothing to tick
            hub.service(0.0)
        else:
            hub.service(0.05)
    hub.close()
    return 0


class Server:
    """A station, the ports_stub or a null server in its own process, on a free port."""

    def __init__(self, kind: str, profile: Path | None = None) -> None:
        self.kind = kind
        k = json.dumps(K2)
        if kind.startswith("station"):
            cmd = [PY]
            if profile is not None:
                cmd += ["-m", "cProfile", "-o", str(profile)]
            cmd += [
                "-m",
                "vcontroller",
                "run",
                str(IDEAL),
                "--clock",
                "fast",
                "-q",
                "--port",
                "0",
                "--set",
                f"specimen.stiffness={k}",
            ]
            if kind == "station_1tick_ramp":
                cmd += ["--set", "ports[0].ramp_time=0.0"]
        elif kind == "ports_stub":
            cmd = [PY, str(Path(__file__).resolve()), "--serve-stub"]
        else:
            cmd = [PY, str(NULL_SERVER), "--port", "0", "--k-json", k, "--timeout", "120"]
        self.proc = subprocess.Popen(
            cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        line = self.proc.stdout.readline() if self.proc.stdout else ""
        words = line.split()
        if not words or words[0].lower() not in ("listening",):
            self.stop()
            raise SystemExit(f"{kind} did not start: {line!r} {self.proc.stderr.read()}")
        self.port = int(words[-1])

    def stop(self) -> None:
        if self.proc.poll() is None:
            if self.kind != "null":
                self.proc.terminate()  # SIGTERM: the loop ends cleanly (cProfile writes)
            try:
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


def run_model(port: int, steps: int, out: Path) -> dict:
    cmd = [
        PY,
        str(MODELS),
        "--port",
        str(port),
        "--ndof",
        "2",
        "--analysis",
        "newmark",
        "--steps",
        str(steps),
        "--k-json",
        json.dumps(K2),
        "--out",
        str(out),
    ]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=TIMEOUT)
    total = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"model failed: {proc.stderr[-2000:]}")
    res = json.loads(out.read_text())
    if res["steps"] != steps:
        raise SystemExit(f"model stopped after {res['steps']} steps")
    return {"analysis_s": res["wall_s"], "process_s": total, "final_u": res["disp"][-1][0]}


def stats(values: list[float]) -> dict[str, float]:
    return {
        "min": min(values),
        "median": statistics.median(values),
        "max": max(values),
        "all": [round(v, 5) for v in values],
    }


def bench_model(rounds: int, steps: int, tmp: Path) -> dict:
    times: dict[str, list[float]] = {k: [] for k in KINDS}
    process: dict[str, list[float]] = {k: [] for k in KINDS}
    finals: set[float] = set()
    for _ in range(rounds):
        for kind in KINDS:
            srv = Server(kind)
            try:
                r = run_model(srv.port, steps, tmp / f"{kind}.json")
            finally:
                srv.stop()
            times[kind].append(r["analysis_s"])
            process[kind].append(r["process_s"])
            finals.add(r["final_u"])
    st, nu, stub = stats(times["station"]), stats(times["null"]), stats(times["ports_stub"])
    tick1 = stats(times["station_1tick_ramp"])
    messages = 15 * steps + 3  # §2.6: 4503 for 300 steps
    return {
        "model": f"§2.6 ndof 2 Newmark/Newton, {steps} steps, {messages} messages",
        "station_s": st,
        "null_s": nu,
        "station_1tick_ramp_s": tick1,
        "ports_stub_s": stub,
        "process_wall_s": {k: stats(v) for k, v in process.items()},
        "ratio_min": st["min"] / nu["min"],
        "ratio_median": st["median"] / nu["median"],
        "ratio_min_1tick_ramp": tick1["min"] / nu["min"],
        "ratio_min_ports_stub": stub["min"] / nu["min"],
        "target_ratio": TARGET_RATIO,
        "meets_target": st["min"] / nu["min"] <= TARGET_RATIO,
        "station_us_per_message_over_null": 1e6 * (st["min"] - nu["min"]) / messages,
        "port_layer_us_per_message_over_null": 1e6 * (stub["min"] - nu["min"]) / messages,
        "station_part_us_per_message": 1e6 * (st["min"] - stub["min"]) / messages,
        "ramp_ticks_us_per_message": 1e6 * (st["min"] - tick1["min"]) / messages,
        "same_answer": len(finals) == 1,
    }


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process (Linux /proc; NaN elsewhere)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return float("nan")
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def pair_client(
    port: int, pairs: int, window: int = 1, pid: int | None = None
) -> tuple[float, float]:
    """(pairs per second, server CPU µs per pair): [3, d…] + [10, d…], reply read,
    ``window`` pairs in flight."""
    n, ds = 2, 256
    sock = socket.create_connection(("127.0.0.1", port), timeout=60.0)
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    sock.sendall(struct.pack("<11i", n, n, n, 0, 1, 0, 0, 0, n, 0, ds))
    vec = struct.Struct(f"<{ds}d")
    zeros = [0.0] * (ds - 8)

    def msgs(i: int) -> tuple[bytes, bytes]:
        d = (0.001 * (i % 100), -0.002 * (i % 50))
        rest = (*d, 0.0, 0.0, 0.0, 0.0, 0.01 * i, *zeros)
        return vec.pack(3.0, *rest), vec.pack(10.0, *rest)

    buf = bytearray(8 * ds)
    view = memoryview(buf)

    def recv_reply() -> None:
        got = 0
        while got < len(buf):
            k = sock.recv_into(view[got:])
            if TCP_QUICKACK is not None:
                sock.setsockopt(socket.IPPROTO_TCP, TCP_QUICKACK, 1)
            if k == 0:
                raise SystemExit("server closed the connection")
            got += k

    prepared = [msgs(i) for i in range(200)]
    for i in range(200):  # warm-up
        sock.sendall(prepared[i][0])
        sock.sendall(prepared[i][1])
        recv_reply()
    cpu0 = cpu_seconds(pid) if pid else float("nan")
    t0 = time.perf_counter()
    in_flight = 0
    for i in range(pairs):
        a, b = prepared[i % 200]
        sock.sendall(a)
        sock.sendall(b)
        in_flight += 1
        if in_flight >= window:
            recv_reply()
            in_flight -= 1
    while in_flight:
        recv_reply()
        in_flight -= 1
    rate = pairs / (time.perf_counter() - t0)
    cpu = (cpu_seconds(pid) - cpu0) / pairs * 1e6 if pid else float("nan")
    sock.sendall(vec.pack(99.0, *([0.0] * (ds - 1))))
    sock.close()
    return rate, cpu


def bench_messages(rounds: int, pairs: int, window: int) -> dict:
    out: dict[str, dict] = {}
    for mode, win in (("sync", 1), (f"pipelined_{window}", window)):
        rates: dict[str, list[float]] = {k: [] for k in KINDS}
        cpus: dict[str, list[float]] = {k: [] for k in KINDS}
        for _ in range(rounds):
            for kind in KINDS:
                srv = Server(kind)
                try:
                    rate, cpu = pair_client(srv.port, pairs, win, srv.proc.pid)
                finally:
                    srv.stop()
                rates[kind].append(rate)
                cpus[kind].append(cpu)
        out[mode] = {
            kind: {
                "pairs_per_s_max": max(v),
                "pairs_per_s_median": statistics.median(v),
                "messages_per_s_max": 2 * max(v),
                "us_per_pair_best": 1e6 / max(v),
                "server_cpu_us_per_pair_min": min(cpus[kind]),
            }
            for kind, v in rates.items()
        }
        out[mode]["station_over_null_us_per_pair"] = 1e6 / max(rates["station"]) - 1e6 / max(
            rates["null"]
        )
    out["pairs"] = pairs
    return out


def bench_profile(pairs: int, tmp: Path, top: int) -> dict:
    import pstats

    prof = tmp / "station.prof"
    srv = Server("station", profile=prof)
    try:
        rate, _cpu = pair_client(srv.port, pairs)
    finally:
        srv.stop()
    messages = 2 * (pairs + 200)
    st = pstats.Stats(str(prof))
    rows = []
    for (file, line, func), (_cc, nc, tt, ct, _callers) in st.stats.items():  # type: ignore[attr-defined]
        rows.append((tt, ct, nc, f"{Path(file).name}:{line}({func})"))
    rows.sort(reverse=True)
    return {
        "note": "cProfile inflates Python-level costs; compare entries, not absolutes",
        "messages": messages,
        "pairs_per_s_under_profile": rate,
        "top_own_time_us_per_message": [
            {
                "function": name,
                "own_us": round(1e6 * tt / messages, 3),
                "cum_us": round(1e6 * ct / messages, 3),
                "calls_per_message": round(nc / messages, 3),
            }
            for tt, ct, nc, name in rows[:top]
        ],
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=15)  # min of many: the box is noisy
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--pairs", type=int, default=5000)
    parser.add_argument("--window", type=int, default=8)
    parser.add_argument("--profile", action="store_true", help="also profile the station")
    parser.add_argument("--top", type=int, default=15)
    parser.add_argument("--skip-model", action="store_true")
    parser.add_argument("--skip-messages", action="store_true")
    parser.add_argument("--serve-stub", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.serve_stub:
        return serve_stub()
    result: dict = {
        "benchmark": "bench_ports",
        "python": platform.python_version(),
        "cpus": os.cpu_count(),
        "loadavg_before": [round(x, 2) for x in os.getloadavg()],
    }
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        if not args.skip_model:
            result["model"] = bench_model(args.rounds, args.steps, tmp)
        if not args.skip_messages:
            result["messages"] = bench_messages(
                max(1, args.rounds // 2 + 1), args.pairs, args.window
            )
        if args.profile:
            result["profile"] = bench_profile(args.pairs, tmp, args.top)
    result["loadavg_after"] = [round(x, 2) for x in os.getloadavg()]
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
