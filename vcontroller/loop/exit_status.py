"""How a run of the station loop ended, as ``vcontroller run``'s exit status (docs/running.md).

A module of its own so that the command line's parser imports it without the station.
"""

from __future__ import annotations

__all__ = ["EXIT_ERROR", "EXIT_OK", "EXIT_RECORDING_LOST", "EXIT_STATION_FAULT"]

EXIT_OK = 0
EXIT_ERROR = 1  # the station file, the ports, the recording (or --require-rt) could not be set up
EXIT_STATION_FAULT = 3  # a calculation fault, an interlock or a stopping limit
EXIT_RECORDING_LOST = 4  # the recording writer died; the file keeps what it wrote before
