"""Reading and cleaning one run (a file) for identification (docs/identification.md, "Data").

A run ends up as input and output on a uniform grid at the data's rate plus a validity mask:
rows after a trip, dropouts (NaN or missing rows) and clipped stretches are masked, never
interpolated over, so the FRF and the held-out check only see measured samples.
"""

from __future__ import annotations

import csv
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = [
    "CLIP_MARGIN",
    "FREEZE_SECONDS",
    "GAP_FACTOR",
    "JITTER_TOLERANCE",
    "RATE_TOLERANCE",
    "IdentError",
    "Run",
    "Table",
    "clipped_mask",
    "detect_rate",
    "load_run",
    "read_h5",
    "read_text",
    "regrid",
    "split_name",
    "trip_end",
]

RATE_TOLERANCE = 0.01  # a --rate off the time column's rate by more than this is refused
JITTER_TOLERANCE = 0.01  # time stamps off the uniform grid by more than this fraction: resample
GAP_FACTOR = 1.5  # a step longer than this many sample periods is a dropout (missing rows)
FREEZE_SECONDS = 0.05  # an output exactly constant this long up to the end while the input moves
CLIP_MARGIN = 2  # samples masked on each side of a clipped stretch


class IdentError(Exception):
    """Bad or unusable input: reported in one line, exit status 1."""


@dataclass
class Run:
    """One file's input and output on a uniform grid; ``valid`` masks what is not usable."""

    source: str
    rate: float
    t0: float
    u: np.ndarray
    y: np.ndarray
    valid: np.ndarray
    input_name: str
    output_name: str
    input_unit: str = ""
    output_unit: str = ""
    notes: list[str] = field(default_factory=list)

    @property
    def duration(self) -> float:
        return len(self.u) / self.rate

    def segments(self, min_len: int = 1) -> list[tuple[int, int]]:
        """Contiguous valid stretches as (start, stop) index pairs."""
        v = np.concatenate(([False], self.valid, [False])).astype(np.int8)
        edges = np.flatnonzero(np.diff(v))
        return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)
                if b - a >= min_len]

    def part(self, start: int, stop: int, tag: str) -> Run:
        """Rows start:stop as a run of its own (the held-out split)."""
        return Run(f"{self.source} [{tag}]", self.rate, self.t0 + start / self.rate,
                   self.u[start:stop], self.y[start:stop], self.valid[start:stop],
                   self.input_name, self.output_name, self.input_unit, self.output_unit, [])


# -- reading ---------------------------------------------------------------------------------

_UNIT_IN_NAME = re.compile(r"^(.*?)\s*[\(\[]\s*([^()\[\]]*?)\s*[\)\]]\s*$")
_TIME_NAMES = {"time", "t", "running time", "elapsed time", "time stamp", "timestamp"}
_TIME_SCALE = {"": 1.0, "s": 1.0, "sec": 1.0, "seconds": 1.0, "ms": 1e-3, "msec": 1e-3,
               "us": 1e-6, "µs": 1e-6, "min": 60.0}


@dataclass
class Table:
    """Columns of one file by name, with units and an optional time column (in s)."""

    source: str
    columns: dict[str, np.ndarray]
    units: dict[str, str]
    time: np.ndarray | None
    rate_attr: float | None = None  # what the file itself says (a recording's sample_rate)


def split_name(text: str) -> tuple[str, str]:
    """``"Ch 1 Displacement (mm)"`` -> ("Ch 1 Displacement", "mm")."""
    m = _UNIT_IN_NAME.match(text.strip())
    if m and m.group(1):
        return m.group(1).strip(), m.group(2).strip()
    return text.strip(), ""


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return text.strip().lower() in ("", "nan")
    return True


def _fast_numbers(text: str, delim: str, ncol: int) -> np.ndarray | None:
    """All rows complete and numeric: numpy's C parser; anything else: None (cell by cell)."""
    import io

    try:
        data = np.loadtxt(io.StringIO(text), delimiter=delim, ndmin=2, dtype=float,
                          comments="#")
    except ValueError:
        return None
    return data if data.shape[1] == ncol else None


def _meaningful(lines: list[str], start: int) -> int:
    """Index of the first line from ``start`` that is neither blank nor a # comment."""
    i = start
    while i < len(lines) and (not lines[i].strip() or lines[i].lstrip().startswith("#")):
        i += 1
    return i


def read_text(path: Path) -> Table:
    """A comma-, semicolon- or tab-separated export: header of names, optional units row."""
    try:
        with open(path, newline="", encoding="utf-8-sig", errors="replace") as fh:
            text = fh.read()
    except OSError as exc:
        raise IdentError(f"{path}: {exc.strerror or exc}") from None
    if "\x00" in text or text.count("\ufffd") > 0.01 * len(text):
        raise IdentError(f"{path}: neither a recording (HDF5) nor a text export")
    lines = text.splitlines()
    h = _meaningful(lines, 0)
    if h >= len(lines):
        raise IdentError(f"{path}: empty (expected a header row of names, then rows)")
    head = lines[h]
    delim = "\t" if "\t" in head else (";" if head.count(";") > head.count(",") else ",")
    header = [c.strip() for c in next(csv.reader([head], delimiter=delim))]
    if any(_is_number(c) and c for c in header):
        raise IdentError(f"{path}: the first row must name the columns (got {head[:60]!r})")
    names, units = (list(v) for v in zip(*(split_name(c) for c in header), strict=True))
    if len(set(names)) != len(names):
        raise IdentError(f"{path}: repeated column names in the header")
    ncol = len(names)
    first = _meaningful(lines, h + 1)
    if first < len(lines):
        row = next(csv.reader([lines[first]], delimiter=delim))
        if not all(_is_number(c) for c in row):  # a units row under the names
            row = row + [""] * (ncol - len(row))
            units = [c.strip().strip("()[]") or units[i] for i, c in enumerate(row[:ncol])]
            first = _meaningful(lines, first + 1)
    if first >= len(lines):
        raise IdentError(f"{path}: no data rows after the header")
    data = _fast_numbers("\n".join(lines[first:]), delim, ncol)
    if data is None:
        data = _slow_numbers(path, lines, first, delim, names)
    cols = {n: data[:, j] for j, n in enumerate(names)}
    unit_map = dict(zip(names, units, strict=True))
    time = None
    for n in names:
        if n.lower() in _TIME_NAMES:
            scale = _TIME_SCALE.get(unit_map[n].lower())
            if scale is None:
                raise IdentError(f"{path}: time column {n!r} in {unit_map[n]!r}: use s or ms")
            time = cols.pop(n) * scale
            break
    return Table(str(path), cols, unit_map, time)


def _slow_numbers(path: Path, lines: list[str], first: int, delim: str,
                  names: list[str]) -> np.ndarray:
    """Cell by cell: empty cells and short rows are NaN (dropouts); text is an error."""
    ncol = len(names)
    rows = []
    for lineno in range(first, len(lines)):
        line = lines[lineno]
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        cells = next(csv.reader([line], delimiter=delim))
        if len(cells) > ncol and any(c.strip() for c in cells[ncol:]):
            raise IdentError(f"{path}:{lineno + 1}: {len(cells)} values for {ncol} columns")
        vals = [math.nan] * ncol
        for j, cell in enumerate(cells[:ncol]):
            cell = cell.strip()
            if cell:
                try:
                    vals[j] = float(cell)
                except ValueError:
                    raise IdentError(f"{path}:{lineno + 1}: {cell!r} ({names[j]}) is not a "
                                     "number") from None
        rows.append(vals)
    return np.array(rows, dtype=float).reshape(-1, ncol)


def read_h5(path: Path, wanted: list[str]) -> Table:
    """A station recording (vcontroller run --record): station time, sample_rate attribute."""
    try:
        from vcontroller.record.reader import RecordingError, read_recording
    except ImportError as exc:  # pragma: no cover - h5py is a dependency
        raise IdentError(f"{path}: cannot read HDF5 ({exc})") from None
    from vcontroller.record.reader import recording_signals

    try:
        available = recording_signals(path)
        names = [n for n in dict.fromkeys(wanted) if n in available]
        names += [n for n in available if _flag_kind(n) and n not in names]
        rec = read_recording(path, names)
    except (RecordingError, OSError, RuntimeError, KeyError, ValueError) as exc:
        # h5py reports a damaged file as OSError or RuntimeError, depending on the damage
        raise IdentError(f"{path}: not a readable recording ({exc})") from None
    cols = {n: np.asarray(rec.signals[n], dtype=float) for n in names}
    cols_all = {n: cols[n] for n in names}
    missing = [n for n in wanted if n not in available]
    if missing:
        listed = ", ".join(repr(n) for n in available)
        raise IdentError(f"{path}: no signal {missing[0]!r}; the recording holds: {listed}")
    _refuse_unexcited(path, available)
    return Table(str(path), cols_all, dict(rec.units), np.asarray(rec.time, dtype=float),
                 rec.sample_rate or None)


def _refuse_unexcited(path: Path, available: list[str]) -> None:
    """A recording in which no channel's command moves holds no excitation: what moves in it
    (valve Output, feedbacks) is the loop answering its own sensor noise, which fits as
    coherently as a plant would (docs/identification.md, "Data")."""
    from vcontroller.record.reader import RecordingError, read_recording

    commands = [n for n in available if n.endswith(" Command")]
    if not commands:
        return  # not a station's channels: nothing to say
    try:
        rec = read_recording(path, commands)
    except (RecordingError, OSError, RuntimeError, KeyError, ValueError) as exc:
        raise IdentError(f"{path}: not a readable recording ({exc})") from None
    for n in commands:
        v = np.asarray(rec.signals[n], dtype=float)
        v = v[np.isfinite(v)]
        if v.size and np.ptp(v) > 1e-12 * max(1.0, float(np.max(np.abs(v)))):
            return
    raise IdentError(f"{path}: no excitation: no channel's command moves in this recording "
                     f"({', '.join(repr(n) for n in commands)} constant), so its signals are "
                     "the loop's answer to its sensor noise; record a test that drives the "
                     "channel (`vcontroller characterize`, docs/characterization.md)")


def _flag_kind(name: str) -> str:
    """'interlock' (valid while 0), 'hsm' (valid while non-zero) or '' for other columns."""
    low = name.lower()
    if low == "interlock":
        return "interlock"
    if low in ("hsm on", "hsm"):
        return "hsm"
    return ""


def _find(table: Table, name: str, what: str) -> str:
    if name in table.columns:
        return name
    bare = split_name(name)[0].lower()
    for n in table.columns:
        if n.lower() == bare:
            return n
    listed = ", ".join(repr(n) for n in table.columns)
    raise IdentError(f"{table.source}: no {what} column {name!r}; it has: {listed}")


# -- cleaning --------------------------------------------------------------------------------


def detect_rate(time: np.ndarray, source: str) -> float:
    """The sample rate the time column says.

    Each step counts one period, or, beyond GAP_FACTOR median steps (missing rows), as many
    as it spans; the period is the least-squares slope of time over that count, so printed
    stamps' rounding and jitter average away and dropouts do not bias it.
    """
    t = time[np.isfinite(time)]
    steps = np.diff(t)
    if len(steps) < 2:
        raise IdentError(f"{source}: too few time stamps to tell the rate")
    if np.any(steps <= 0):
        k = int(np.flatnonzero(steps <= 0)[0])
        raise IdentError(f"{source}: the time column does not increase (row {k + 2}: "
                         f"{t[k]:g} s then {t[k + 1]:g} s)")
    med = float(np.median(steps))
    periods = np.where(steps > GAP_FACTOR * med, np.rint(steps / med), 1.0)
    k = np.concatenate(([0.0], np.cumsum(periods)))
    kc, tc = k - k.mean(), t - t.mean()
    rate = float(kc @ kc) / float(kc @ tc)
    if abs(rate - round(rate)) <= 1e-5 * rate:
        rate = float(round(rate))
    return rate


def trip_end(table: Table, u: np.ndarray, y: np.ndarray, rate: float) -> tuple[int, int, str]:
    """(first, end, why): the rows before a trip, after hydraulics came on.

    The rule (docs/identification.md): a column "Interlock" becoming non-zero or "HSM On"
    becoming 0 ends the valid data, leading rows with HSM off are skipped; NaN from some row
    to the end in input or output, or an output that stays exactly constant for the last
    FREEZE_SECONDS or more while the input still moves, end it where that starts.
    """
    n = len(u)
    first, end, why = 0, n, ""
    ok = np.ones(n, dtype=bool)
    for name, col in table.columns.items():
        kind = _flag_kind(name)
        if kind == "interlock":
            ok &= col == 0
        elif kind == "hsm":
            ok &= col != 0
    if not ok.all():
        if not ok.any():
            raise IdentError(f"{table.source}: no row with hydraulics on and no interlock "
                             "(HSM On / Interlock columns)")
        first = int(np.argmax(ok))
        bad = np.flatnonzero(~ok[first:])
        if len(bad):
            end = first + int(bad[0])
            why = "interlock / HSM off"
    for sig, label in ((u, "input"), (y, "output")):
        fin = np.isfinite(sig[first:end])
        if len(fin) and not fin[-1]:
            last = np.flatnonzero(fin)
            cut = first + (int(last[-1]) + 1 if len(last) else 0)
            if cut < end:
                end, why = cut, f"{label} NaN to the end"
    seg_y, seg_u = y[first:end], u[first:end]
    m = max(int(FREEZE_SECONDS * rate), 3)
    if len(seg_y) > 2 * m:
        dy = np.diff(seg_y)
        moving = np.flatnonzero(dy != 0)
        last_move = int(moving[-1]) + 1 if len(moving) else 0
        frozen = len(seg_y) - 1 - last_move
        if frozen >= m and np.ptp(seg_u[last_move:]) > 0:
            end, why = first + last_move + 1, "output frozen"
    return first, end, why


def clipped_mask(x: np.ndarray) -> np.ndarray:
    """Samples on a flat top at the signal's extreme (saturation), with a small margin.

    A stretch of at least 3 samples exactly at the maximum (or minimum) is clipping when the
    signal arrives at it fast: entry slope × length / 4 above 0.1 % of the span and above two
    quantisation steps.  A slow, quantised peak (an LVDT's last bit) dwells on its top level,
    but arrives at most a step or two at a time.  And the top must be hit twice or more, or
    once for 8 samples or more: a noisy signal's one highest peak may sit on its top level for
    a few samples by chance, a limit flattens every peak that reaches it.
    """
    n = len(x)
    mask = np.zeros(n, dtype=bool)
    fin = np.isfinite(x)
    if fin.sum() < 8:
        return mask
    lo, hi = float(np.min(x[fin])), float(np.max(x[fin]))
    span = hi - lo
    if span <= 0:
        return mask
    tol = 1e-9 * span
    steps = np.abs(np.diff(x[fin]))
    steps = steps[steps > tol]
    lsb = float(steps.min()) if len(steps) else 0.0
    threshold = max(1e-3 * span, 2.0 * lsb)
    for level in (hi, lo):
        at = np.abs(np.where(fin, x, np.inf) - level) <= tol
        v = np.concatenate(([0], at.astype(np.int8), [0]))
        edges = np.flatnonzero(np.diff(v))
        runs: list[tuple[int, int]] = []
        for a, b in zip(edges[::2], edges[1::2], strict=True):
            if b - a < 3:
                continue
            slopes = []
            if a >= 3 and np.all(fin[a - 3:a]):
                slopes.append(abs(x[a - 1] - x[a - 3]) / 2)
            if b + 3 <= n and np.all(fin[b:b + 3]):
                slopes.append(abs(x[b + 2] - x[b]) / 2)
            if slopes and max(slopes) * (b - a) / 4 > threshold:
                runs.append((a, b))
        if len(runs) >= 2 or (runs and runs[0][1] - runs[0][0] >= 8):
            for a, b in runs:
                mask[max(0, a - CLIP_MARGIN):min(n, b + CLIP_MARGIN)] = True
    return mask


def regrid(time: np.ndarray, cols: list[np.ndarray], rate: float,
           ) -> tuple[float, list[np.ndarray], np.ndarray, str]:
    """Put samples on the uniform grid t0 + k/rate: (t0, columns, valid, note).

    Stamps on the grid (within JITTER_TOLERANCE of a period) are placed as they are; uneven
    stamps are linearly interpolated.  Grid points inside a step longer than GAP_FACTOR
    periods (missing rows) are invalid.
    """
    fin = np.isfinite(time)
    t = time[fin]
    cols = [c[fin] for c in cols]
    dt = 1.0 / rate
    t0 = float(t[0])
    k = np.rint((t - t0) / dt).astype(np.int64)
    off = np.abs((t - t0) / dt - k)
    n = int(k[-1]) + 1
    valid = np.zeros(n, dtype=bool)
    note = ""
    if off.max() <= JITTER_TOLERANCE and np.all(np.diff(k) > 0):
        out = []
        for c in cols:
            g = np.full(n, np.nan)
            g[k] = c
            out.append(g)
        valid[k] = True
    else:
        note = (f"uneven time stamps (up to {off.max() * 100:.0f} % of a period off the "
                f"{rate:g} Hz grid): resampled by linear interpolation")
        grid = t0 + np.arange(n) * dt
        out = [np.interp(grid, t, c) for c in cols]
        idx = np.clip(np.searchsorted(t, grid), 1, len(t) - 1)
        step = t[idx] - t[idx - 1]
        valid = step <= GAP_FACTOR * dt
    return t0, out, valid, note


def load_run(path: str | Path, input_name: str, output_name: str,
             rate: float | None = None) -> Run:
    """Read, trim at a trip, put on the grid and mask dropouts and clipping; notes say what."""
    path = Path(path)
    if not path.is_file():
        raise IdentError(f"{path}: no such file")
    with open(path, "rb") as fh:
        magic = fh.read(8)
    if magic == b"\x89HDF\r\n\x1a\n":
        table = read_h5(path, [input_name, output_name])
    else:
        table = read_text(path)
    iname = _find(table, input_name, "input")
    oname = _find(table, output_name, "output")
    if iname == oname:
        raise IdentError("--input and --output name the same signal")
    u_raw, y_raw = table.columns[iname], table.columns[oname]
    notes: list[str] = []
    src = table.source
    if table.time is not None:
        found = detect_rate(table.time, src)
        if rate is not None and abs(rate / found - 1) > RATE_TOLERANCE:
            raise IdentError(f"{src}: --rate {rate:g} Hz disagrees with the time column "
                             f"({found:.6g} Hz from its median step); drop --rate or fix it")
        if table.rate_attr and abs(table.rate_attr / found - 1) <= RATE_TOLERANCE:
            found = float(table.rate_attr)  # the recording's exact rate
        use_rate = found
    elif rate is None:
        raise IdentError(f"{src}: no time column (named Time); give the sample rate with --rate")
    else:
        use_rate = float(rate)
    if not math.isfinite(use_rate) or use_rate <= 0:
        raise IdentError(f"{src}: the sample rate must be positive")
    first, end, why = trip_end(table, u_raw, y_raw, use_rate)
    if why:
        t_trip = (table.time[end] if table.time is not None and end < len(table.time)
                  else end / use_rate)
        notes.append(f"station tripped ({why}) at t = {t_trip:.4g} s: identified up to it")
    sl = slice(first, end)
    u_raw, y_raw = u_raw[sl], y_raw[sl]
    if table.time is not None:
        t0, (u, y), valid, note = regrid(table.time[sl], [u_raw, y_raw], use_rate)
        if note:
            notes.append(note)
    else:
        t0, u, y, valid = first / use_rate, u_raw.copy(), y_raw.copy(), np.ones(len(u_raw), bool)
    lost = int((~valid).sum())
    nan = ~(np.isfinite(u) & np.isfinite(y))
    nan_only = int((nan & valid).sum())
    valid &= ~nan
    if lost or nan_only:
        gaps = np.count_nonzero(np.diff(np.concatenate(([1], valid.astype(np.int8)))) == -1)
        notes.append(f"{gaps} dropout(s), {lost + nan_only} sample(s) missing or NaN: excluded")
    clip_u, clip_y = clipped_mask(np.where(valid, u, np.nan)), clipped_mask(
        np.where(valid, y, np.nan))
    for m, label in ((clip_u, "input"), (clip_y, "output")):
        if m.any():
            notes.append(f"{label} clipped (flat top at its extreme): {int(m.sum())} "
                         "sample(s) excluded")
    valid &= ~(clip_u | clip_y)
    if valid.sum() < 64:
        raise IdentError(f"{src}: fewer than 64 usable samples after cleaning")
    return Run(src, use_rate, t0, u, y, valid, iname, oname, table.units.get(iname, ""),
               table.units.get(oname, ""), notes)
