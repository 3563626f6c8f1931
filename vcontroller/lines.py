"""The one line buffer: a byte stream split at LF, with a limit on a line's length.

The console (ports/console.py) and the CSI wire format (csi/protocol.py) both read lines
from a stream that may arrive in any split.  This module imports nothing of the project, so
either room may use it (csi must not import ports or station).  What a line *means* (a CR
before the LF, blank lines, the text encoding) is the caller's: ``feed`` gives the raw lines.
"""

from __future__ import annotations

__all__ = ["LineBuffer", "LineTooLong"]


class LineTooLong(ValueError):
    """A line outgrew the buffer's limit; the stream cannot be read as lines any more."""


class LineBuffer:
    """Splits a byte stream into lines; ``LineTooLong`` once a line outgrows ``max_line``.

    Parameters
    ----------
    max_line : int
        The longest line accepted, in bytes, LF included.  A partial line is refused as soon
        as it holds ``max_line`` bytes (its LF could not fit any more), whatever the split.
    """

    def __init__(self, max_line: int) -> None:
        self.max_line = max_line
        self._buf = bytearray()
        self._scanned = 0  # bytes of _buf already known to hold no LF: never scanned twice

    def feed(self, data: bytes) -> list[bytes]:
        """Append ``data`` and take the lines it completes.

        Parameters
        ----------
        data : bytes
            What arrived (any split of the stream).

        Returns
        -------
        list of bytes
            The complete lines without their LF (a CR before it is kept); a partial line is
            kept for the next call.

        Raises
        ------
        LineTooLong
            A line of more than ``max_line`` bytes, complete or not.
        """
        self._buf += data
        lines: list[bytes] = []
        start = 0
        while True:
            nl = self._buf.find(b"\n", max(start, self._scanned))
            if nl < 0:
                break
            if nl + 1 - start > self.max_line:
                raise LineTooLong(f"line of {nl + 1 - start} bytes exceeds {self.max_line}")
            lines.append(bytes(self._buf[start:nl]))
            start = nl + 1
        del self._buf[:start]
        self._scanned = len(self._buf)
        if len(self._buf) >= self.max_line:
            raise LineTooLong(f"line longer than {self.max_line} bytes without LF")
        return lines

    def clear(self) -> None:
        """Forget a partial line (after ``LineTooLong``, to read on from the next data)."""
        self._buf.clear()
        self._scanned = 0

    @property
    def buffered(self) -> int:
        """Bytes of an incomplete line held."""
        return len(self._buf)
