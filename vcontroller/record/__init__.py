"""Station recordings: HDF5 files written by a separate process, read back for plots and fits.

``Recorder`` is what the loop uses (numpy only, never imports h5py); ``read_recording`` and
``plot_recording`` import h5py and matplotlib only when called.
"""

from vcontroller.record.provenance import Provenance
from vcontroller.record.reader import (
    Recording,
    RecordingError,
    UnknownSignalError,
    read_provenance,
    read_recording,
    repair_recording,
)
from vcontroller.record.recorder import Recorder, RecorderError, block_rows_for

__all__ = [
    "Provenance",
    "Recorder",
    "RecorderError",
    "Recording",
    "RecordingError",
    "UnknownSignalError",
    "block_rows_for",
    "read_provenance",
    "read_recording",
    "repair_recording",
]
