"""The one logging style: a ``Log`` is a callable taking one line of text.

The station, its ports, the CSI service and the recorder each take ``log=`` and call it with
one message per event; ``log_stderr`` (the default everywhere) writes ``vcontroller: MESSAGE``
to stderr, and ``Station(log=...)`` or a test passes its own (``list.append`` collects them).
Python's ``logging`` is not used: one callable is all a station needs, and it needs no set-up
to show up on the console the station was started from.
"""

from __future__ import annotations

import sys
import traceback
from collections.abc import Callable

__all__ = ["Log", "log_exception", "log_stderr"]

Log = Callable[[str], None]


def log_stderr(message: str) -> None:
    """Write one log line to stderr (looked up on each call, so a redirection applies)."""
    sys.stderr.write(f"vcontroller: {message}\n")


def log_exception(log: Log, message: str) -> None:
    """``message`` and the exception being handled, with its traceback (for a bug report)."""
    log(f"{message}\n{traceback.format_exc().rstrip()}")
