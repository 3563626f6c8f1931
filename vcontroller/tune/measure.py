"""Play a test through a channel's table command source and keep its signals in memory.

The tuning panel's square wave, sweep and verification ramp run as a characterization does
(vcontroller/ident/characterize.py: the command is taken over, the hydraulics come up, the
points go through the table source one per tick); the rows are kept in numpy arrays instead of
an HDF5 file, so a tune of a channel takes seconds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vcontroller.api import Station
from vcontroller.ident import characterize as chz
from vcontroller.station.runtime import RecordingBuffer

__all__ = ["BLOCK_ROWS", "Capture", "play", "prepare"]

BLOCK_ROWS = 4096


@dataclass
class Capture:
    """Command, valve Output and active feedback of one test, one row per tick."""

    command: np.ndarray
    output: np.ndarray
    feedback: np.ndarray
    completed: bool
    message: str
    center: float


def prepare(station: Station, channel: str, events: list[str]) -> chz.ChannelSignals:
    """Take the channel's command over and bring the hydraulics up (CharacterizeError if not)."""
    sigs = chz.channel_signals(station, channel)
    station.runtime.take_command(channel)
    chz.hydraulics_up(station, events)
    return sigs


def play(station: Station, sigs: chz.ChannelSignals, offsets: np.ndarray, events: list[str],
         pre: int = 64, post: int = 0) -> Capture:
    """Run ``offsets`` about the held command (pre ticks of hold first, post after)."""
    rt = station.runtime
    names = rt.program.recorded
    cols = 1 + len(names)
    want = [1 + names.index(s) for s in (sigs.command, sigs.output, sigs.feedbacks[0])]
    blocks: list[np.ndarray] = []

    def sink(view: memoryview, n: int) -> None:
        blocks.append(np.frombuffer(view, dtype="<f8").reshape(n, cols)[:, want].copy())

    setpoint, program = rt.command_parts(sigs.channel)
    center = setpoint + program
    chz.check_amplitude(station, sigs.channel, center, float(np.max(np.abs(offsets))))
    seen = len(events)
    every = rt.every
    rt.every = 1
    rt.attach_recording(RecordingBuffer(cols, BLOCK_ROWS, sink))
    why = ""
    try:
        station.run(ticks=pre)
        chz._load_table(station, sigs.channel, [*(program + offsets), program])
        n = len(offsets) + 1 + post
        chunk = 256
        while n > 0 and not why:
            k = min(chunk, n)
            station.run(ticks=k)
            n -= k
            why = chz._tripped(station, events[seen:])
    finally:
        if rt.recording is not None:
            rt.recording.flush()
        rt.recording = None
        rt.set(chz.L.RECORDING, False)
        rt.every = every
    rows = np.concatenate(blocks) if blocks else np.zeros((0, 3))
    rows = rows[pre:]
    return Capture(rows[:, 0], rows[:, 1], rows[:, 2], not why, why, center)
