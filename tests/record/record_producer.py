"""A stand-in station loop for the kill -9 tests, run as a script.

``python record_producer.py PATH RATE BLOCK_ROWS SECONDS``: records the ``record_helpers``
signals through a real ``Recorder``, paced at real time (each block is handed over when its
last tick's time has come), and reports on stdout so the test knows what was produced:
``writer PID``, ``start MONOTONIC``, then after every block ``handed TICKS OK ROWS_WRITTEN``.
"""

from __future__ import annotations

import sys
import time

from record_helpers import SIGNALS, fill

from vcontroller.record.recorder import Recorder


def main() -> int:
    path, rate, block_rows, seconds = (
        sys.argv[1],
        int(sys.argv[2]),
        int(sys.argv[3]),
        float(sys.argv[4]),
    )
    rec = Recorder(
        path,
        SIGNALS,
        rate,
        attrs={"station": "producer"},
        block_rows=block_rows,
    )
    rec.start()
    print(f"writer {rec.writer_pid}", flush=True)
    block = rec.new_block()
    start = time.monotonic()
    print(f"start {start!r}", flush=True)
    ticks = 0
    while ticks < seconds * rate:
        fill(block, ticks, block_rows, rate)
        ticks += block_rows
        delay = start + ticks / rate - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        ok = rec.write(block)
        print(f"handed {ticks} {int(ok)} {rec.rows_written}", flush=True)
    rec.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
