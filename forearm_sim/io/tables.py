"""Reading user files: stimulation and stroke CSVs, OpenSim motion files.

One table reader (:func:`read_table`) serves every CSV; every rule a time column or a
signal obeys lives here, once, and runs before any simulation work. Every problem is an
:class:`InputFileError` naming the file, line and column.

Limits, stated so a run's work and memory are bounded before anything is allocated:

* a time column spans at most ``max_duration`` s (default :data:`MAX_DURATION_S`,
  ``--max-duration`` on the command line): a 3000 s "isometric contraction" is almost
  always a file in milliseconds;
* a file has at most :data:`MAX_ROWS` data rows; the reader streams the file in chunks,
  so its memory is about twice the parsed columns (8 bytes per value), not the text.
"""

from __future__ import annotations

import bisect
import csv
import dataclasses
import itertools
import math
from pathlib import Path

import numpy as np

from forearm_sim.errors import InputFileError
from forearm_sim.muscle import signals

MAX_DURATION_S = 60.0
MAX_ROWS = 20_000_000
# A stimulation trace is interpolated at simulation time, which starts at 0: its time
# must start there too. Within this tolerance (a typical first-sample offset) the trace
# is taken as given (the first sample is held before it); beyond it, refused, never
# silently shifted.
TIME_ORIGIN_TOLERANCE_S = 1e-3
# The EMG low-pass filter assumes uniform sampling: sample intervals may differ from
# their median by at most this fraction.
UNIFORM_SAMPLING_TOLERANCE = 0.01
# A replay covers the time kinematics and EMG share; EMG covering less than this
# fraction of the motion is refused (the replay would be mostly start-up transient).
MIN_EMG_COVERAGE = 0.9

_CHUNK_ROWS = 1 << 16


@dataclasses.dataclass(frozen=True)
class Table:
    """A parsed CSV.

    Attributes:
        path: The file.
        columns: Column name -> float array, shape (n,), for the columns asked for.
        meta: ``# key: value`` comments: key (lower case) -> (value, line).
        header_line: Line of the column names.
    """

    path: Path
    columns: dict[str, np.ndarray]
    meta: dict[str, tuple[str, int]]
    header_line: int
    _segments: tuple[tuple[int, int], ...]  # (first row, its line) of each run of rows

    def line(self, row: int) -> int:
        """The file line of data row ``row`` (0-based)."""
        k = bisect.bisect_right([s[0] for s in self._segments], row) - 1
        first_row, first_line = self._segments[k]
        return first_line + row - first_row

    def error(self, message: str, *, row: int | None = None, column: str | None = None):
        line = self.line(row) if row is not None else None
        return InputFileError(self.path, message, line=line, column=column)


def read_text(path) -> str:
    """A user file's text (a byte-order mark dropped), or an InputFileError naming it."""
    with _open_text(Path(path)) as f:
        try:
            return f.read()
        except UnicodeDecodeError:
            raise InputFileError(path, "not UTF-8 text") from None


def _open_text(path: Path):
    try:
        # utf-8-sig drops a byte-order mark; newline="" keeps CRLF for strip() to remove.
        return open(path, encoding="utf-8-sig", newline="")
    except OSError as exc:
        raise InputFileError(path, f"cannot read: {exc.strerror}") from None


def read_table(
    path,
    *,
    required: tuple[str, ...],
    optional: tuple[str, ...] = (),
    exclusive: tuple[tuple[str, ...], ...] = (),
    max_rows: int = MAX_ROWS,
) -> Table:
    """Reads a numeric CSV with one header row; ``#`` lines are comments, ``# key: value``
    comments are metadata. A byte-order mark and CRLF line ends are accepted.

    Args:
        required: Columns that must be present.
        optional: Columns read when present.
        exclusive: Groups of columns of which at most one may be present.
        max_rows: Refuse files with more data rows.

    Raises:
        InputFileError: naming file, line and column of the first problem.
    """
    path = Path(path)
    with _open_text(path) as f:
        try:
            return _read_table(f, path, required, optional, exclusive, max_rows)
        except UnicodeDecodeError:
            raise InputFileError(path, "not UTF-8 text") from None
        except OSError as exc:
            raise InputFileError(path, f"cannot read: {exc.strerror or exc}") from None


def _meta(path, meta, s, lineno):
    if ":" not in s:
        return
    k, v = s[1:].split(":", 1)
    k, v = k.strip().lower(), v.strip()
    if k in meta and meta[k][0] != v:
        raise InputFileError(
            path, f"'# {k}:' given twice ({meta[k][0]!r} on line {meta[k][1]})", line=lineno
        )
    meta[k] = (v, lineno)


def _read_table(f, path, required, optional, exclusive, max_rows) -> Table:
    meta: dict[str, tuple[str, int]] = {}
    names = None
    for lineno, raw in enumerate(f, start=1):
        s = raw.strip()
        if not s:
            continue
        if s.startswith("#"):
            _meta(path, meta, s, lineno)
            continue
        names, header_line = [c.strip() for c in next(csv.reader([s]))], lineno
        break
    if names is None:
        raise InputFileError(path, "no header row")
    for i, name in enumerate(names):
        if name in names[:i]:
            raise InputFileError(
                path,
                f"column name appears twice (columns {names.index(name) + 1} and {i + 1})",
                line=header_line,
                column=name,
            )
    for col in required:
        if col not in names:
            raise InputFileError(
                path,
                f"required column {col!r} is missing (columns: {', '.join(names)})",
                line=header_line,
            )
    for group in exclusive:
        present = [c for c in group if c in names]
        if len(present) > 1:
            raise InputFileError(
                path,
                f"has both {present[0]!r} and {present[1]!r} columns; give only one",
                line=header_line,
            )
    wanted = [c for c in (*required, *optional) if c in names]
    idx = [names.index(c) for c in wanted]
    ncells = len(names)

    blocks, segments, nrows = [], [], 0
    last_line, lineno = None, header_line
    while batch := list(itertools.islice(f, _CHUNK_ROWS)):
        first, lineno = lineno + 1, lineno + len(batch)
        block = _plain_block(batch, idx, ncells)
        if block is not None:  # every line a plain row: one run of lines first..lineno
            runs = [(first, len(batch))]
        else:
            kept, rows = [], []
            for k, raw in enumerate(batch, start=first):
                s = raw.strip()
                if not s:
                    continue
                if s.startswith("#"):
                    _meta(path, meta, s, k)
                    continue
                kept.append(k)
                rows.append(s)
            block = _parse_rows(path, rows, kept, idx, wanted, ncells)
            runs = [(k, 1) for k in kept]
        if nrows + len(block) > max_rows:  # name the first row beyond the limit
            over = max_rows - nrows
            line = first + over if len(runs) == 1 and runs[0][1] > 1 else runs[over][0]
            raise InputFileError(
                path, f"has more than {max_rows} data rows (the limit per file)", line=line
            )
        for start, n in runs:  # a new segment after blank or comment lines
            if last_line is None or start != last_line + 1:
                segments.append((nrows, start))
            last_line, nrows = start + n - 1, nrows + n
        blocks.append(block)
    if nrows == 0:
        raise InputFileError(path, "no data rows", line=header_line)
    data = np.concatenate(blocks) if len(blocks) > 1 else blocks[0]
    blocks.clear()  # free the chunks before the columns are copied out
    columns = {c: np.ascontiguousarray(data[:, j]) for j, c in enumerate(wanted)}
    return Table(path, columns, meta, header_line, tuple(segments))


def _plain_block(lines, idx, ncells) -> np.ndarray | None:
    """The rows of ``lines`` as floats, shape (len(lines), len(idx)), by numpy's C parser,
    or None unless every line is a plain row (no comment, quote or blank line, exactly
    ``ncells`` cells, finite numbers): then the exact path finds what is wrong."""
    text = "".join(lines)
    if "#" in text or '"' in text or text.count(",") != (ncells - 1) * len(lines):
        return None
    if not np.all(np.char.count(np.asarray(lines), ",") == ncells - 1):
        return None
    try:
        block = np.loadtxt(lines, delimiter=",", usecols=idx, ndmin=2, dtype=float)
    except ValueError:
        return None
    if block.shape != (len(lines), len(idx)) or not np.isfinite(block).all():
        return None
    return block


def _parse_rows(path, rows, linenos, idx, wanted, ncells) -> np.ndarray:
    """``rows`` (stripped data lines) parsed one by one, for an exact message."""
    block = np.empty((len(rows), len(idx)))
    for r, (s, lineno) in enumerate(zip(rows, linenos)):
        cells = next(csv.reader([s]))
        if len(cells) != ncells:
            raise InputFileError(path, f"has {len(cells)} cells, expected {ncells}", line=lineno)
        for j, (i, c) in enumerate(zip(idx, wanted)):
            block[r, j] = _number(path, cells[i].strip(), lineno, c)
    return block


def _number(path, cell: str, line: int, column: str) -> float:
    try:
        value = float(cell)
    except ValueError:
        raise InputFileError(path, f"not a number: {cell!r}", line=line, column=column) from None
    if not math.isfinite(value):
        raise InputFileError(path, f"not a finite number: {cell!r}", line=line, column=column)
    return value


# --- Rules for time columns -----------------------------------------------------------


def time_problem(
    time, *, max_duration: float = MAX_DURATION_S, from_zero: bool = False, uniform=False
) -> tuple[int, str] | None:
    """The first way ``time`` (s, shape (n,)) breaks the rules, as (index, message).

    Rules: at least 2 samples, strictly increasing, spanning at most ``max_duration``;
    with ``from_zero``, starting within :data:`TIME_ORIGIN_TOLERANCE_S` of 0; with
    ``uniform``, sample intervals within :data:`UNIFORM_SAMPLING_TOLERANCE` of their
    median (a digital filter needs a sampling rate).
    """
    time = np.asarray(time, dtype=float)
    if time.size < 2:
        return 0, f"needs at least 2 samples, got {time.size}"
    steps = np.diff(time)
    bad = np.flatnonzero(~(steps > 0))
    if bad.size:
        return int(bad[0]) + 1, "time must increase strictly"
    if from_zero and abs(time[0]) > TIME_ORIGIN_TOLERANCE_S:
        return 0, (
            f"time must start at 0 s (within {TIME_ORIGIN_TOLERANCE_S:g} s), got "
            f"{time[0]:g} s; shift the times so the trace starts at 0"
        )
    span = float(time[-1] - time[0])
    if not span <= max_duration:
        return time.size - 1, (
            f"time spans {span:g} s, more than the maximum duration {max_duration:g} s "
            "(is time in ms? raise the limit with --max-duration)"
        )
    if uniform:
        median = float(np.median(steps))
        off = np.flatnonzero(np.abs(steps - median) > UNIFORM_SAMPLING_TOLERANCE * median)
        if off.size:
            i = int(off[0])
            return i + 1, (
                f"sampling is not uniform: interval {steps[i]:g} s vs median {median:g} s "
                f"(raw EMG is filtered, which needs a uniform rate)"
            )
    return None


def check_max_duration(value, option="--max-duration") -> float:
    """A duration limit given by a user: finite and > 0 s."""
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise ValueError(f"{option} must be a finite number of seconds > 0, got {value!r}")
    return float(value)


def _check_time(table: Table, column: str, **rules) -> np.ndarray:
    t = table.columns[column]
    problem = time_problem(t, **rules)
    if problem:
        i, message = problem
        raise table.error(message, row=min(i, t.size - 1), column=column)
    return t


def _check_range(table, column, lo, hi, message):
    values = table.columns[column]
    bad = np.flatnonzero(~((values >= lo) & (values <= hi)))
    if bad.size:
        i = int(bad[0])
        raise table.error(
            message.format(value=float(values[i]), lo=lo, hi=hi), row=i, column=column
        )


# --- Stimulation and EMG --------------------------------------------------------------


def _envelope(table: Table, column: str, emg_max, from_zero: bool, max_duration: float):
    """(time, processed signal in [0, 1]) from ``column`` (processed, 0-1) or
    ``emg_raw_V`` (raw EMG processed by the thesis pipeline, see :mod:`signals`)."""
    cols = table.columns
    if column in cols:
        t = _check_time(table, "time_s", from_zero=from_zero, max_duration=max_duration)
        if emg_max is not None:
            raise table.error(
                f"--emg-max/--mvc-emg normalise raw EMG, but the file has {column!r} "
                "(processed) and no 'emg_raw_V' column",
                row=None,
            )
        _check_range(table, column, 0.0, 1.0, f"{column} must be within [0, 1], got {{value!r}}")
        return t, cols[column]
    if "emg_raw_V" in cols:
        t = _check_time(
            table, "time_s", from_zero=from_zero, max_duration=max_duration, uniform=True
        )
        lim = signals.RAW_EMG_LIMIT_V
        _check_range(
            table,
            "emg_raw_V",
            -lim,
            lim,
            "raw EMG {value!r} V is beyond ±{hi:g} V (an amplifier's output range; "
            "is it in mV or µV?)",
        )
        fs = 1.0 / float(np.median(np.diff(t)))
        try:
            return t, signals.stimulation_from_emg(cols["emg_raw_V"], fs=fs, maximum=emg_max)
        except ValueError as exc:
            raise table.error(str(exc), column="emg_raw_V") from None
    raise InputFileError(
        table.path, f"needs a {column!r} or an 'emg_raw_V' column", line=table.header_line
    )


def _read_envelope(path, column, emg_max, *, from_zero, max_duration):
    table = read_table(
        path,
        required=("time_s",),
        optional=(column, "emg_raw_V"),
        exclusive=((column, "emg_raw_V"),),
    )
    return _envelope(table, column, emg_max, from_zero, max_duration)


def read_stimulation(path, *, emg_max: float | None = None, max_duration=MAX_DURATION_S):
    """A stimulation trace: CSV with ``time_s`` (from 0) and ``stimulation`` (processed,
    0-1) or ``emg_raw_V`` (raw EMG, V, uniformly sampled; processed here).

    Returns:
        (time s, stimulation), arrays of shape (n,).
    """
    return _read_envelope(path, "stimulation", emg_max, from_zero=True, max_duration=max_duration)


def read_emg(path, *, emg_max: float | None = None, max_duration=MAX_DURATION_S):
    """EMG of a stroke: CSV with ``time_s`` and ``emg`` (processed, 0-1) or ``emg_raw_V``.

    Returns:
        (time s, processed EMG in [0, 1]).
    """
    return _read_envelope(path, "emg", emg_max, from_zero=False, max_duration=max_duration)


def mvc_from_file(path) -> float:
    """Envelope peak (V) of a maximal contraction's raw EMG (CSV: time_s, emg_raw_V),
    processed by the thesis pipeline; use it to normalise other EMG."""
    table = read_table(path, required=("time_s", "emg_raw_V"))
    t = _check_time(table, "time_s", uniform=True, max_duration=math.inf)
    try:
        env = signals.linear_envelope(table.columns["emg_raw_V"], fs=1.0 / np.median(np.diff(t)))
        return signals.check_envelope_peak(float(env.max()))
    except ValueError as exc:
        raise table.error(str(exc), column="emg_raw_V") from None


# --- Strokes and motion files ---------------------------------------------------------

_DEG_RANGE = "{value!r} deg is outside the model's range {lo:g}..{hi:g} deg"


def read_stroke_csv(
    path, *, emg_max=None, angle_range=None, with_emg=True, max_duration=MAX_DURATION_S
):
    """A stroke CSV: ``time_s``, ``emg`` or ``emg_raw_V`` (unless ``with_emg`` is False),
    ``flexion_deg`` (flexion +), ``deviation_deg`` (ulnar +); impact from a
    ``# impact_s: T`` comment or an ``impact`` column (1 at the impact sample).

    Args:
        angle_range: Optional {"flexion_deg": (lo, hi), "deviation_deg": (lo, hi)} in deg.

    Returns:
        dict(kin_time, flexion, deviation (rad), emg_time, emg, impact).
    """
    table = read_table(
        path,
        required=("time_s", "flexion_deg", "deviation_deg"),
        optional=("impact", "emg", "emg_raw_V"),
        exclusive=(("emg", "emg_raw_V"),),
    )
    cols = table.columns
    t = _check_time(table, "time_s", max_duration=max_duration)
    for c in ("flexion_deg", "deviation_deg"):
        if angle_range:
            _check_range(table, c, *angle_range[c], _DEG_RANGE)
    out = dict(
        kin_time=t,
        flexion=np.radians(cols["flexion_deg"]),
        deviation=np.radians(cols["deviation_deg"]),
    )
    if with_emg:
        out["emg_time"], out["emg"] = _envelope(table, "emg", emg_max, False, max_duration)
    if "impact_s" in table.meta and "impact" in cols:
        raise table.error("gives the impact twice ('# impact_s:' and an 'impact' column)")
    impact = None
    if "impact_s" in table.meta:
        text, line = table.meta["impact_s"]
        try:
            impact = float(text)
        except ValueError:
            impact = math.nan
        if not (t[0] <= impact <= t[-1]):
            raise InputFileError(
                table.path,
                f"impact_s must be a time within the stroke ({t[0]:g}..{t[-1]:g} s), got {text!r}",
                line=line,
            )
    elif "impact" in cols and np.any(cols["impact"] > 0):
        impact = float(t[int(np.flatnonzero(cols["impact"] > 0)[0])])
    out["impact"] = impact
    return out


def read_motion(
    path,
    *,
    flexion_column: str,
    deviation_column: str,
    angle_range=None,
    max_duration=MAX_DURATION_S,
):
    """OpenSim motion/storage file (.mot/.sto): header ending in ``endheader`` (with
    ``inDegrees=yes|no``), then tab- or space-separated column labels with ``time``.

    Returns:
        dict(kin_time, flexion, deviation (rad), impact=None).
    """
    path = Path(path)
    with _open_text(path) as f:
        try:
            lines = list(itertools.islice(f, MAX_ROWS + 1000))
        except UnicodeDecodeError:
            raise InputFileError(path, "not UTF-8 text") from None
    in_degrees = None
    end = None
    for i, line in enumerate(lines):
        s = line.strip()
        if s.lower() == "endheader":
            end = i
            break
        key, eq, value = s.partition("=")
        if key.strip().lower() == "indegrees":
            value = value.strip().lower()
            if not eq or value not in ("yes", "no"):
                raise InputFileError(path, f"inDegrees must be yes or no, got {s!r}", line=i + 1)
            in_degrees = value == "yes"
    if end is None:
        raise InputFileError(path, "no 'endheader' line (not an OpenSim motion file)")
    if in_degrees is None:
        raise InputFileError(path, "header lacks inDegrees=yes|no", line=end + 1)
    if end + 1 >= len(lines) or not lines[end + 1].strip():
        raise InputFileError(path, "no column labels after 'endheader'", line=end + 2)
    labels = lines[end + 1].split()
    for i, name in enumerate(labels):
        if name in labels[:i]:
            raise InputFileError(path, "column label appears twice", line=end + 2, column=name)
    names = ("time", flexion_column, deviation_column)
    for c in names:
        if c not in labels:
            raise InputFileError(
                path, f"column {c!r} not found (columns: {', '.join(labels)})", line=end + 2
            )
    idx = [labels.index(c) for c in names]
    rows, numbers = [], []
    for k, line in enumerate(lines[end + 2 :], start=end + 3):
        if not line.strip():
            continue
        if len(rows) >= MAX_ROWS:
            raise InputFileError(path, f"has more than {MAX_ROWS} data rows", line=k)
        cells = line.split()
        if len(cells) != len(labels):
            raise InputFileError(path, f"has {len(cells)} cells, expected {len(labels)}", line=k)
        numbers.append([_number(path, cells[j], k, name) for j, name in zip(idx, names)])
        rows.append(k)
    if not numbers:
        raise InputFileError(path, "no data rows", line=end + 2)
    data = np.array(numbers)
    table = Table(
        path, dict(zip(names, data.T)), {}, end + 2, tuple((r, ln) for r, ln in enumerate(rows))
    )
    t = _check_time(table, "time", max_duration=max_duration)
    scale = 1.0 if in_degrees else math.degrees(1.0)
    if angle_range:
        # The message gives the file's own value when the file holds radians.
        unit = "" if in_degrees else " (the file holds radians, inDegrees=no: {raw:.6g} rad)"
        for c, key in ((flexion_column, "flexion_deg"), (deviation_column, "deviation_deg")):
            lo, hi = angle_range[key]
            deg = table.columns[c] * scale
            bad = np.flatnonzero(~((deg >= lo) & (deg <= hi)))
            if bad.size:
                i = int(bad[0])
                raw = float(table.columns[c][i])
                raise table.error(
                    _DEG_RANGE.format(value=float(deg[i]), lo=lo, hi=hi) + unit.format(raw=raw),
                    row=i,
                    column=c,
                )
    fe = np.radians(table.columns[flexion_column] * scale)
    dev = np.radians(table.columns[deviation_column] * scale)
    return dict(kin_time=t, flexion=fe, deviation=dev, impact=None)


def check_emg_covers_motion(emg_path, emg_time, kin_time) -> None:
    """Refuses EMG that covers less than :data:`MIN_EMG_COVERAGE` of the motion."""
    shared = min(emg_time[-1], kin_time[-1]) - max(emg_time[0], kin_time[0])
    span = kin_time[-1] - kin_time[0]
    if not shared >= MIN_EMG_COVERAGE * span:
        raise InputFileError(
            emg_path,
            f"EMG covers {emg_time[0]:g}..{emg_time[-1]:g} s, which shares "
            f"{max(shared, 0.0):g} s of the motion's {kin_time[0]:g}..{kin_time[-1]:g} s "
            f"(at least {MIN_EMG_COVERAGE:.0%} needed)",
        )
