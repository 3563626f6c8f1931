"""``vcontroller run --until-done``: the station ends by itself once its clients are done.

A port probe (connect, close, no message) is not a client; a genericClient that sends DIE or
closes its connection is, and the run then ends with exit status 0 and ``stopped_by``
"clients done".  The README's first try relies on this (tests/test_readme.py).
"""

from __future__ import annotations

import json
import socket
import subprocess
import time
from pathlib import Path

from hybrid_helpers import IDEAL, PY, REPO, GcClient, Station


def test_a_probe_is_not_a_client_and_die_ends_the_run(tmp_path: Path) -> None:
    summary = tmp_path / "summary.json"
    st = Station(IDEAL, "--until-done", "--summary-json", str(summary),
                 sets=["specimen.stiffness=[[2.0]]"])
    try:
        socket.create_connection(("127.0.0.1", st.port), timeout=10).close()  # a probe
        st.wait_log(r"connected")
        time.sleep(0.5)
        assert st.alive()  # still serving: nobody has spoken yet
        first, second = GcClient(st.port, 1), GcClient(st.port, 1)
        assert first.force([1.5]) == [3.0]
        assert second.force([0.5]) == [1.0]
        first.die()  # one client leaving is not the end while another is connected
        first.close()
        st.wait_log(r"ended the session \(DIE\)")
        assert second.force([0.25]) == [0.5]
        assert st.alive()
        second.close()  # a closed connection is done too: the last client has left
        assert st.proc.wait(timeout=60) == 0
    finally:
        st.stop()
    data = json.loads(summary.read_text())
    assert data["stopped_by"] == "clients done"
    assert data["exit_status"] == 0


def test_until_done_without_ports_is_refused() -> None:
    proc = subprocess.run([PY, "-m", "vcontroller", "run", str(IDEAL), "--clock", "fast",
                           "--no-ports", "--until-done", "-q"], cwd=REPO, capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 1
    assert "--until-done waits for hybrid clients" in proc.stderr
