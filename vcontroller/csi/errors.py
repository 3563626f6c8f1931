"""The one exception type of the CSI client, as in MTS's ``ICsiException``."""

from __future__ import annotations

__all__ = ["CsiException", "CsiIndexError"]


class CsiException(Exception):
    """Anything the CSI refuses or cannot do; ``what()`` gives the message, as in C++."""

    def what(self) -> str:
        """The message (the C++ ``ICsiException::what()``)."""
        return str(self)


class CsiIndexError(CsiException, IndexError):
    """An index outside a CSI list, ramp or profile (also an IndexError, so loops stop)."""
