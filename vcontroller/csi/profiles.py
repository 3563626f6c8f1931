"""Ramps and profiles: ``ICsiRamp`` and ``ICsiProfile``, the commands a CSI client runs.

Both are plain value objects (no station needed): targets in the configuration's
DimensionUnitSet units, times in seconds.  ``CsiController.runRamp`` / ``runProfile`` send them.
"""

from __future__ import annotations

import enum
import math
import os
from collections.abc import Iterable, Sequence
from pathlib import Path

from vcontroller.csi.checks import count, finite
from vcontroller.csi.errors import CsiException, CsiIndexError

__all__ = ["CsiProfileDataType", "Profile", "Ramp"]


class CsiProfileDataType(enum.IntEnum):
    """Profile file formats: CSV rows of channel values, optionally led by a time column."""

    CsiProfileData_CSV = 0
    CsiProfileData_CSVwithTime = 1


class Ramp:
    """``ICsiRamp``: one target per DOF (DimensionUnitSet units), reached in rampTime s.

    Parameters
    ----------
    channelCount : int
        Number of targets (one per DOF of the configuration), all 0 at first.
    rampTime : float
        Seconds to reach the targets (>= 0).
    wait : bool
        Whether ``runRamp`` returns only once the ramp is done.
    """

    def __init__(self, channelCount: int = 0, rampTime: float = 0.0, wait: bool = False) -> None:
        self._values: list[float] = []
        self._ramp_time = 0.0
        self._wait = False
        self.setChannelCount(channelCount)
        self.setRampTime(rampTime)
        self.setWaitUntilCompletion(wait)

    def getRampTime(self) -> float:
        """The ramp duration in seconds."""
        return self._ramp_time

    def setRampTime(self, rampTime: float) -> None:
        """Set the ramp duration.

        Parameters
        ----------
        rampTime : float
            Seconds (finite, >= 0).
        """
        t = finite(rampTime, "rampTime")
        if t < 0.0:
            raise CsiException(f"rampTime must not be negative (got {t!r})")
        self._ramp_time = t

    def getChannelCount(self) -> int:
        """The number of targets."""
        return len(self._values)

    def setChannelCount(self, channelCount: int) -> None:
        """Resize; existing targets are kept, new ones are 0.

        Parameters
        ----------
        channelCount : int
            The new number of targets (>= 0).
        """
        n = count(channelCount, "channelCount")
        self._values = (self._values + [0.0] * n)[:n]

    def getWaitUntilCompletion(self) -> bool:
        """Whether ``runRamp`` waits for the ramp to finish."""
        return self._wait

    def setWaitUntilCompletion(self, wait: bool) -> None:
        """Choose whether ``runRamp`` waits.

        Parameters
        ----------
        wait : bool
            True: runRamp returns only once the ramp is done.
        """
        self._wait = bool(wait)

    def values(self) -> list[float]:
        """A copy of the targets."""
        return list(self._values)

    def setValues(self, values: Iterable[float]) -> None:
        """Set all targets at once (also sets the channel count).

        Parameters
        ----------
        values : iterable of float
            One finite target per DOF, in the DimensionUnitSet's units.
        """
        self._values = [finite(v, f"ramp value {i}") for i, v in enumerate(values)]

    def _index(self, i: int) -> int:
        if isinstance(i, bool) or not isinstance(i, int):
            raise CsiException(f"ramp index must be an int, not {type(i).__name__}")
        if not 0 <= i < len(self._values):
            raise CsiIndexError(
                f"ramp channel {i} out of range (channel count {len(self._values)})"
            )
        return i

    def __getitem__(self, i: int) -> float:
        return self._values[self._index(i)]

    def __setitem__(self, i: int, value: float) -> None:
        self._values[self._index(i)] = finite(value, f"ramp value {i}")

    def __len__(self) -> int:
        return len(self._values)

    def __repr__(self) -> str:
        return f"Ramp(values={self._values!r}, rampTime={self._ramp_time!r}, wait={self._wait})"


class Profile:
    """``ICsiProfile``: points at a fixed ``deltaT``, each reached by a ramp of deltaT s.

    ``point(ch, pt)`` reads a value; since Python has no ``double&`` use
    ``setPoint(ch, pt, v)`` or ``profile[ch, pt] = v`` to write one.

    Parameters
    ----------
    channelCount : int
        Values per point (one per DOF).
    pointCount : int
        Number of points, all 0 at first.
    deltaT : float
        Seconds between points (> 0).
    """

    def __init__(self, channelCount: int = 0, pointCount: int = 0, deltaT: float = 0.01) -> None:
        self._channels = 0
        self._points: list[list[float]] = []
        self._delta_t = 0.01
        self.WaitUntilCompletion = False
        self.setChannelCount(channelCount)
        self.setPointCount(pointCount)
        self.setDeltaT(deltaT)

    def getDeltaT(self) -> float:
        """Seconds between points."""
        return self._delta_t

    def setDeltaT(self, deltaT: float) -> None:
        """Set the time between points.

        Parameters
        ----------
        deltaT : float
            Seconds (finite, > 0).
        """
        t = finite(deltaT, "deltaT")
        if t <= 0.0:
            raise CsiException(f"deltaT must be positive (got {t!r})")
        self._delta_t = t

    def getChannelCount(self) -> int:
        """Values per point."""
        return self._channels

    def setChannelCount(self, channelCount: int) -> None:
        """Resize every point; existing values are kept, new ones are 0.

        Parameters
        ----------
        channelCount : int
            The new number of values per point (>= 0).
        """
        n = count(channelCount, "channelCount")
        self._points = [(row + [0.0] * n)[:n] for row in self._points]
        self._channels = n

    def getPointCount(self) -> int:
        """The number of points."""
        return len(self._points)

    def setPointCount(self, pointCount: int) -> None:
        """Add zero points at the end or drop points from it.

        Parameters
        ----------
        pointCount : int
            The new number of points (>= 0).
        """
        n = count(pointCount, "pointCount")
        self._points = (self._points + [[0.0] * self._channels for _ in range(n)])[:n]

    def getWaitUntilCompletion(self) -> bool:
        """Whether ``runProfile`` waits for the last point."""
        return self.WaitUntilCompletion

    def setWaitUntilCompletion(self, wait: bool) -> None:
        """Choose whether ``runProfile`` waits.

        Parameters
        ----------
        wait : bool
            True: runProfile returns only once the last point is reached.
        """
        self.WaitUntilCompletion = bool(wait)

    def _at(self, ch: int, pt: int) -> tuple[int, int]:
        for v, n, what in ((ch, self._channels, "channel"), (pt, len(self._points), "point")):
            if isinstance(v, bool) or not isinstance(v, int):
                raise CsiException(f"profile {what} index must be an int")
            if not 0 <= v < n:
                raise CsiIndexError(f"profile {what} {v} out of range ({what} count {n})")
        return ch, pt

    def point(self, ch: int, pt: int) -> float:
        """One value of the profile.

        Parameters
        ----------
        ch : int
            The channel (DOF) index.
        pt : int
            The point index.

        Returns
        -------
        float
            The value (CsiIndexError when an index is out of range).
        """
        c, p = self._at(ch, pt)
        return self._points[p][c]

    def setPoint(self, ch: int, pt: int, value: float) -> None:
        """Set one value of the profile.

        Parameters
        ----------
        ch : int
            The channel (DOF) index.
        pt : int
            The point index.
        value : float
            The finite target, in the DimensionUnitSet's units.
        """
        c, p = self._at(ch, pt)
        self._points[p][c] = finite(value, f"profile point ({ch}, {pt})")

    def __getitem__(self, key: tuple[int, int]) -> float:
        return self.point(*key)

    def __setitem__(self, key: tuple[int, int], value: float) -> None:
        self.setPoint(key[0], key[1], value)

    def points(self) -> list[list[float]]:
        """A copy of all points, ``[point][channel]``."""
        return [list(row) for row in self._points]

    def setPoints(self, points: Iterable[Sequence[float]]) -> None:
        """Replace all points (sets point and channel counts).

        Parameters
        ----------
        points : iterable of sequence of float
            ``[point][channel]`` values, every row of the same length.
        """
        rows = [
            [finite(v, f"profile point ({c}, {p})") for c, v in enumerate(row)]
            for p, row in enumerate(points)
        ]
        widths = {len(r) for r in rows}
        if len(widths) > 1:
            raise CsiException(f"profile rows have different lengths {sorted(widths)}")
        self._points = rows
        self._channels = widths.pop() if widths else self._channels

    def clear(self) -> None:
        """Drop all points (channel count and deltaT stay)."""
        self._points = []

    def load(self, dataType: CsiProfileDataType, fileName: str | os.PathLike[str]) -> None:
        """Read CSV (rows = points); with time, deltaT comes from the time column.

        Parameters
        ----------
        dataType : CsiProfileDataType
            ``CsiProfileData_CSV`` or ``CsiProfileData_CSVwithTime`` (evenly spaced times).
        fileName : str or os.PathLike
            The CSV file; ``#`` lines and blank lines are skipped.
        """
        path = os.fspath(fileName)
        try:
            text = Path(path).read_text(encoding="utf-8")
        except OSError as exc:
            raise CsiException(f"cannot read profile {path!r}: {exc.strerror}") from None
        with_time = CsiProfileDataType(dataType) is CsiProfileDataType.CsiProfileData_CSVwithTime
        rows: list[list[float]] = []
        times: list[float] = []
        for lineno, line in enumerate(text.splitlines(), 1):
            line = line.strip()
            if not line or line.startswith("#"):
                continue
            try:
                nums = [float(f) for f in line.split(",")]
            except ValueError:
                raise CsiException(f"{path}:{lineno}: not a row of numbers: {line!r}") from None
            if not all(math.isfinite(v) for v in nums):
                raise CsiException(f"{path}:{lineno}: non-finite value")
            if with_time:
                if len(nums) < 2:
                    raise CsiException(f"{path}:{lineno}: expected time and at least one channel")
                times.append(nums[0])
                nums = nums[1:]
            if rows and len(nums) != len(rows[0]):
                raise CsiException(
                    f"{path}:{lineno}: {len(nums)} channels, earlier rows have {len(rows[0])}"
                )
            rows.append(nums)
        delta_t = self._delta_t
        if with_time and len(times) >= 2:
            delta_t = times[1] - times[0]
            for i in range(1, len(times)):
                step = times[i] - times[i - 1]
                if delta_t <= 0.0 or abs(step - delta_t) > 1e-6 * delta_t:
                    raise CsiException(f"{path}: time column is not evenly spaced at row {i + 1}")
        self.setPoints(rows)
        self.setDeltaT(delta_t)

    def save(self, dataType: CsiProfileDataType, fileName: str | os.PathLike[str]) -> None:
        """Write CSV with exact (repr) floats; the time column gives when each point is reached.

        Parameters
        ----------
        dataType : CsiProfileDataType
            ``CsiProfileData_CSV`` or ``CsiProfileData_CSVwithTime``.
        fileName : str or os.PathLike
            The CSV file to write.
        """
        with_time = CsiProfileDataType(dataType) is CsiProfileDataType.CsiProfileData_CSVwithTime
        lines = []
        for i, row in enumerate(self._points):
            cells = [repr(v) for v in row]
            if with_time:
                cells.insert(0, repr((i + 1) * self._delta_t))
            lines.append(",".join(cells))
        path = os.fspath(fileName)
        try:
            Path(path).write_text("\n".join(lines) + ("\n" if lines else ""), encoding="utf-8")
        except OSError as exc:
            raise CsiException(f"cannot write profile {path!r}: {exc.strerror}") from None

