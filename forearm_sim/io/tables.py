"""Reading user files: one table reader, and the stimulation, EMG, stroke and motion
files built on it.

One table reader (:func:`read_table`) parses every numeric file the package reads — CSVs
(stimulation, strokes, EMG, centroids) and OpenSim ``.mot``/``.sto`` (motion, EMG) —
and every rule a time column or a signal obeys lives here, once, and runs before any
simulation work. Every problem is an :class:`InputFileError` naming the file, line and
column.

Limits, stated so a run's work and memory are bounded before anything is allocated:

* a time column spans at most ``max_duration`` s (default :data:`MAX_DURATION_S`,
  ``--max-duration`` on the command line): a 3000 s "isometric contraction" is almost
  always a file in milliseconds;
* a file has at most :data:`MAX_ROWS` data rows; the reader streams the file in chunks
  (at most ``_CHUNK_ROWS`` lines and about ``_CHUNK_CHARS`` characters), so its memory is
  about twice the parsed columns (8 bytes per value), not the text;
* a line has at most :data:`MAX_LINE_CHARS` characters, refused as soon as the reader
  gets past them (an endless line is never read whole);
* a file is a regular file of at most :data:`forearm_sim.io.files.MAX_TABLE_BYTES`
  bytes (a FIFO, a device or a folder is refused before it is opened).
"""

from __future__ import annotations

import bisect
import csv
import dataclasses
import enum
import itertools
import math
from pathlib import Path

import numpy as np

from forearm_sim import thesis
from forearm_sim.errors import InputFileError
from forearm_sim.io import files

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
# A measured signal's samples (raw EMG, a motion) may be at most this far apart (median):
# the Nyquist interval of the processed EMG's 3 Hz low-pass. A trace written in ms but
# labelled s is 1000 times coarser than it should be and usually lands far beyond it.
MAX_SAMPLE_INTERVAL_S = 1.0 / (2 * thesis.EMG_LOWPASS_HZ)
# A replay covers the time kinematics and EMG share; EMG covering less than this
# fraction of the motion is refused (the replay would be mostly start-up transient).
MIN_EMG_COVERAGE = 0.9

MAX_LINE_CHARS = 1 << 16  # a row of a few hundred numbers, with room to spare
_CHUNK_ROWS = 1 << 16
_CHUNK_CHARS = 1 << 24  # 16 M characters (about 64 MB as Python text at worst)


class TableFormat(enum.Enum):
    """How a table file is laid out, chosen by its suffix."""

    CSV = "csv"  # one header row of comma-separated names; ``# key: value`` comments
    OPENSIM = "opensim"  # .mot/.sto: ``key=value`` header to ``endheader``, tab/space labels

    @classmethod
    def of(cls, path) -> TableFormat:
        return cls.OPENSIM if Path(path).suffix.lower() in OPENSIM_SUFFIXES else cls.CSV

    @property
    def time_column(self) -> str:
        """The time column's name (seconds): ``time_s`` in a CSV, OpenSim's ``time``."""
        return "time" if self is TableFormat.OPENSIM else "time_s"


OPENSIM_SUFFIXES = (".mot", ".sto")


def time_column(path) -> str:
    """The time column a table file of this name must have (see :class:`TableFormat`)."""
    return TableFormat.of(path).time_column


@dataclasses.dataclass(frozen=True)
class Table:
    """A parsed table file.

    Attributes:
        path: The file.
        format: CSV or OpenSim.
        columns: Column name -> float array, shape (n,), for the columns asked for; NaN
            for an empty cell of a ``blank`` column.
        meta: Key (lower case) -> (value, line): ``# key: value`` comments, and an OpenSim
            header's ``key=value`` lines.
        header_line: Line of the column names.
        names: Every column name of the header, in file order.
    """

    path: Path
    format: TableFormat
    columns: dict[str, np.ndarray]
    meta: dict[str, tuple[str, int]]
    header_line: int
    names: tuple[str, ...]
    _segments: tuple[tuple[int, int], ...]  # (first row, its line) of each run of rows

    def line(self, row: int) -> int:
        """The file line of data row ``row`` (0-based)."""
        k = bisect.bisect_right([s[0] for s in self._segments], row) - 1
        first_row, first_line = self._segments[k]
        return first_line + row - first_row

    def error(self, message: str, *, row: int | None = None, column: str | None = None):
        line = self.line(row) if row is not None else None
        return InputFileError(self.path, message, line=line, column=column)


def _open_text(path: Path):
    # A regular file only, read within MAX_TABLE_BYTES (forearm_sim.io.files).
    return files.open_text(path, limit=files.MAX_TABLE_BYTES, what="a table")


def read_table(
    path,
    *,
    required: tuple[str, ...] = (),
    optional: tuple[str, ...] = (),
    exclusive: tuple[tuple[str, ...], ...] = (),
    one_of: tuple[tuple[str, ...], ...] = (),
    allowed: frozenset[str] | None = None,
    blank: tuple[str, ...] = (),
    required_meta: tuple[str, ...] = (),
    repeatable: tuple[str, ...] = (),
    meta_keys: tuple[str, ...] = (),
    max_rows: int = MAX_ROWS,
) -> Table:
    """Reads a numeric table: a CSV, or an OpenSim ``.mot``/``.sto`` (by the suffix).

    CSV: one header row of names; ``#`` lines are comments, ``# key: value`` comments
    are metadata. OpenSim (version-1 storage or the older motion header): lines up to
    ``endheader``, whose ``key=value`` lines are metadata (``inDegrees`` must be yes or
    no), then the column labels (tab-separated, or space-separated in older files) and
    rows of numbers. Either: a byte-order mark and CRLF line ends are accepted, blank
    lines are skipped, the file is read in chunks (memory about twice the columns kept).

    Args:
        required: Columns that must be present.
        optional: Columns read when present.
        exclusive: Groups of columns of which at most one may be present.
        one_of: Groups of columns of which exactly one must be present (and is read).
        allowed: If given, every column must be one of these.
        blank: Columns whose empty cells are missing values (NaN), not errors.
        required_meta: Metadata keys the header (before the column names) must give.
        repeatable: Metadata keys that may be given more than once (free text, joined by
            newlines).
        meta_keys: Other metadata keys the caller reads. These and ``required_meta``,
            given twice with different values, are refused; any other ``# key: value``
            line is an ordinary comment (``# see: http://...`` twice is fine).
        max_rows: Refuse files with more data rows.

    A line longer than :data:`MAX_LINE_CHARS` is refused before it is read whole.

    Raises:
        InputFileError: naming file, line and column of the first problem.
    """
    path = Path(path)
    with _open_text(path) as f:
        try:
            return _read_table(
                _bounded_lines(f, path),
                path,
                TableFormat.of(path),
                _Columns(required, optional, exclusive, one_of, allowed, frozenset(blank)),
                required_meta,
                (repeatable, frozenset((*required_meta, *meta_keys))),
                max_rows,
            )
        except UnicodeDecodeError:
            raise InputFileError(path, "not UTF-8 text") from None
        except OSError as exc:
            raise InputFileError(path, f"cannot read: {exc.strerror or exc}") from None


@dataclasses.dataclass(frozen=True)
class _Columns:
    """What a caller asks of a table's columns (see :func:`read_table`)."""

    required: tuple[str, ...]
    optional: tuple[str, ...]
    exclusive: tuple[tuple[str, ...], ...]
    one_of: tuple[tuple[str, ...], ...]
    allowed: frozenset[str] | None
    blank: frozenset[str]

    def check(self, path, names: list[str], line: int) -> list[str]:
        """The columns to read, in file order of the request, or an InputFileError."""
        for i, name in enumerate(names):
            if name in names[:i]:
                raise InputFileError(
                    path,
                    f"column name appears twice (columns {names.index(name) + 1} and {i + 1})",
                    line=line,
                    column=name,
                )
        for group in self.one_of:
            if sum(c in names for c in group) != 1:
                raise InputFileError(
                    path,
                    f"needs exactly one of the columns {' or '.join(map(repr, group))}",
                    line=line,
                )
        if self.allowed is not None:
            unknown = [n for n in names if n not in self.allowed]
            if unknown:
                raise InputFileError(
                    path,
                    f"unknown column; expected {', '.join(sorted(self.allowed))}",
                    line=line,
                    column=unknown[0],
                )
        for col in self.required:
            if col not in names:
                raise InputFileError(
                    path,
                    f"required column {col!r} is missing (columns: {', '.join(names)})",
                    line=line,
                )
        for group in self.exclusive:
            present = [c for c in group if c in names]
            if len(present) > 1:
                raise InputFileError(
                    path,
                    f"has both {present[0]!r} and {present[1]!r} columns; give only one",
                    line=line,
                )
        chosen = [c for group in self.one_of for c in group]
        wanted = (*self.required, *self.optional, *chosen)
        return [c for c in dict.fromkeys(wanted) if c in names]


def _bounded_lines(f, path):
    """``f``'s lines, each refused once it runs past :data:`MAX_LINE_CHARS` (so an endless
    line, e.g. ``/dev/zero``, is never read whole)."""
    for lineno in itertools.count(1):
        line = f.readline(MAX_LINE_CHARS + 1)
        if not line:
            return
        if len(line) > MAX_LINE_CHARS and not line.endswith("\n"):  # its end included
            raise InputFileError(
                path, f"line longer than {MAX_LINE_CHARS} characters (the limit)", line=lineno
            )
        yield line


def _chunks(lines):
    """Lists of at most ``_CHUNK_ROWS`` lines and about ``_CHUNK_CHARS`` characters."""
    while True:
        chunk, size = [], 0
        for line in lines:
            chunk.append(line)
            size += len(line)
            if len(chunk) >= _CHUNK_ROWS or size >= _CHUNK_CHARS:
                break
        if not chunk:
            return
        yield chunk


class _Meta(dict):
    """Metadata key (lower case) -> (value, line), refusing conflicting repeats of the
    keys a reader uses (the rest are comments, the first kept)."""

    def __init__(self, path, keys):
        super().__init__()
        self.path = path
        self.repeatable, self.checked = keys

    def add(self, key: str, value: str, line: int, *, comment: bool = False) -> None:
        key, value = key.strip().lower(), value.strip()
        if key in self and key in self.repeatable:
            self[key] = (f"{self[key][0]}\n{value}", self[key][1])
        elif key in self and comment and key not in self.checked:
            pass  # an ordinary comment that happens to contain a colon
        elif key in self and self[key][0] != value:
            first, at = self[key]
            raise InputFileError(
                self.path, f"{key!r} given twice ({first!r} on line {at})", line=line
            )
        else:
            self[key] = (value, line)

    def comment(self, s: str, line: int) -> None:
        """A ``#`` line: ``# key: value`` is metadata, anything else a comment."""
        if ":" in s:
            self.add(*s[1:].split(":", 1), line, comment=True)


def _csv_header(f, path, meta):
    for lineno, raw in enumerate(f, start=1):
        s = raw.strip()
        if not s:
            continue
        if s.startswith("#"):
            meta.comment(s, lineno)
            continue
        return [c.strip() for c in next(csv.reader([s]))], lineno, ","
    return None, None, ","


def _opensim_header(f, path, meta):
    """Reads to the column labels; returns (labels, their line, cell separator)."""
    for lineno, raw in enumerate(f, start=1):
        s = raw.strip()
        if s.lower() == "endheader":
            break
        key, eq, value = s.partition("=")
        if key.strip().lower() == "indegrees":
            if not eq or value.strip().lower() not in ("yes", "no"):
                raise InputFileError(path, f"inDegrees must be yes or no, got {s!r}", line=lineno)
            value = value.lower()
        if eq:
            meta.add(key, value, lineno)
    else:
        raise InputFileError(path, "no 'endheader' line (not an OpenSim motion file)")
    raw = next(f, "")
    if not raw.strip():
        raise InputFileError(path, "no column labels after 'endheader'", line=lineno + 1)
    # OpenSim separates labels by tabs; older motion files by spaces.
    sep = "\t" if "\t" in raw.strip() else None
    return [c.strip() for c in raw.strip().split(sep)], lineno + 1, sep


def _read_table(f, path, fmt, request, required_meta, meta_keys, max_rows) -> Table:
    meta = _Meta(path, meta_keys)
    header = _opensim_header if fmt is TableFormat.OPENSIM else _csv_header
    names, header_line, sep = header(f, path, meta)
    for key in required_meta:  # the header block describes the file: check it first
        if key not in meta:
            form = f"{key}=..." if fmt is TableFormat.OPENSIM else f"# {key}: ..."
            raise InputFileError(path, f"header entry '{form}' is missing")
    if names is None:
        raise InputFileError(path, "no header row")
    wanted = request.check(path, names, header_line)
    idx = [names.index(c) for c in wanted]
    blank = [c in request.blank for c in wanted]
    ncells = len(names)

    blocks, segments, nrows = [], [], 0
    last_line, lineno = None, header_line
    for batch in _chunks(f):
        first, lineno = lineno + 1, lineno + len(batch)
        block = None if any(blank) else _plain_block(batch, idx, ncells, sep)
        if block is not None:  # every line a plain row: one run of lines first..lineno
            runs = [(first, len(batch))]
        else:
            kept, rows = [], []
            for k, raw in enumerate(batch, start=first):
                s = raw.strip()
                if not s:
                    continue
                if s.startswith("#"):
                    meta.comment(s, k)
                    continue
                kept.append(k)
                rows.append(s)
            block = _parse_rows(path, rows, kept, idx, wanted, blank, ncells, sep)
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
    table = Table(path, fmt, columns, dict(meta), header_line, tuple(names), tuple(segments))
    _check_opensim_counts(table, nrows)
    return table


def _check_opensim_counts(table: Table, nrows: int) -> None:
    """An OpenSim header's ``nRows``/``nColumns``, if given, must be the file's."""
    for key, actual in (("nrows", nrows), ("ncolumns", len(table.names))):
        if key in table.meta:
            text, line = table.meta[key]
            if text != str(actual):
                name = {"nrows": "nRows", "ncolumns": "nColumns"}[key]
                raise InputFileError(
                    table.path, f"header says {name}={text}, the file has {actual}", line=line
                )


def _plain_block(lines, idx, ncells, sep) -> np.ndarray | None:
    """The rows of ``lines`` as floats, shape (len(lines), len(idx)), by numpy's C parser,
    or None unless every line is a plain row (no comment, quote or blank line, exactly
    ``ncells`` cells, finite numbers): then the exact path finds what is wrong."""
    text = "".join(lines)
    if "#" in text or '"' in text:
        return None
    if sep is None:  # runs of spaces: count cells line by line
        if any(len(s.split()) != ncells for s in lines):
            return None
    else:
        if text.count(sep) != (ncells - 1) * len(lines):
            return None
        # Line by line: an array of the lines would pad each to the longest.
        if any(s.count(sep) != ncells - 1 for s in lines):
            return None
    try:
        block = np.loadtxt(lines, delimiter=sep, usecols=idx, ndmin=2, dtype=float)
    except ValueError:
        return None
    if block.shape != (len(lines), len(idx)) or not np.isfinite(block).all():
        return None
    return block


def _cells(s: str, sep) -> list[str]:
    return next(csv.reader([s])) if sep == "," else s.split(sep)


def _parse_rows(path, rows, linenos, idx, wanted, blank, ncells, sep) -> np.ndarray:
    """``rows`` (stripped data lines) parsed one by one, for an exact message."""
    block = np.empty((len(rows), len(idx)))
    for r, (s, lineno) in enumerate(zip(rows, linenos)):
        cells = _cells(s, sep)
        if len(cells) != ncells:
            raise InputFileError(path, f"has {len(cells)} cells, expected {ncells}", line=lineno)
        for j, (i, c, empty_ok) in enumerate(zip(idx, wanted, blank)):
            cell = cells[i].strip()
            block[r, j] = math.nan if empty_ok and not cell else cell_number(path, cell, lineno, c)
    return block


def cell_number(path, cell: str, line: int, column: str) -> float:
    """A table cell as a finite float, or an InputFileError naming file, line and column."""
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
                "(filters and derivatives of the samples need a uniform rate)"
            )
    return None


def check_max_duration(value, option="--max-duration") -> float:
    """A duration limit given by a user: finite and > 0 s."""
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise ValueError(f"{option} must be a finite number of seconds > 0, got {value!r}")
    return float(value)


def check_time(table: Table, column: str, *, measured: bool = False, **rules) -> np.ndarray:
    """The table's time column, checked by :func:`time_problem`'s ``rules``; the samples
    of a ``measured`` signal (a motion; raw EMG, which is ``uniform``) at most
    :data:`MAX_SAMPLE_INTERVAL_S` apart (a processed stimulation may be breakpoints, of
    any number: a 6 s raised cosine in 25 points 0.25 s apart is one).

    Raises:
        InputFileError: naming the file, the line and the column of the first problem.
    """
    t = table.columns[column]
    problem = time_problem(t, **rules)
    if problem:
        i, message = problem
        raise table.error(message, row=min(i, t.size - 1), column=column)
    interval = float(np.median(np.diff(t)))
    if (measured or rules.get("uniform")) and interval > MAX_SAMPLE_INTERVAL_S:
        raise table.error(
            f"samples are {interval:g} s apart (the median): too coarse for a processed EMG "
            f"or a motion (at most {MAX_SAMPLE_INTERVAL_S:.3g} s, the Nyquist interval of the "
            f"EMG's {thesis.EMG_LOWPASS_HZ:g} Hz low-pass); is the time in ms?",
            row=1,
            column=column,
        )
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

RAW_EMG_COLUMN = "emg_raw_V"
# A column named by the user holds raw EMG (V) when its name says so, as ours do (units
# in the names); any other a processed envelope in [0, 1].
RAW_SUFFIX = "_raw_V"


@dataclasses.dataclass(frozen=True)
class _Signal:
    """Which column of a table holds a signal: ``column`` if named, else ``default``
    (processed, 0-1) or ``emg_raw_V`` (raw EMG, V), at most one of them."""

    default: str
    column: str | None = None

    def request(self) -> dict:
        if self.column is not None:
            return dict(required=(self.column,))
        pair = (self.default, RAW_EMG_COLUMN)
        return dict(optional=pair, exclusive=(pair,))

    def processed_and_raw(self, table: Table) -> tuple[str | None, str | None]:
        if self.column is not None:
            raw = self.column.endswith(RAW_SUFFIX)
            return (None, self.column) if raw else (self.column, None)
        if self.default in table.columns:
            return self.default, None
        if RAW_EMG_COLUMN in table.columns:
            return None, RAW_EMG_COLUMN
        raise InputFileError(
            table.path,
            f"needs a {self.default!r} or an {RAW_EMG_COLUMN!r} column",
            line=table.header_line,
        )


def _envelope(table: Table, signal: _Signal, emg_max, from_zero: bool, max_duration: float):
    """(time, processed signal in [0, 1]) from a processed column (0-1) or from raw EMG
    (V), processed by the thesis pipeline (see :mod:`signals`)."""
    time = table.format.time_column
    processed, raw = signal.processed_and_raw(table)
    if processed is not None:
        t = check_time(table, time, from_zero=from_zero, max_duration=max_duration)
        if emg_max is not None:
            why = (
                f"and no {RAW_EMG_COLUMN!r} column"
                if signal.column is None
                else f"(a raw EMG column's name ends in {RAW_SUFFIX!r})"
            )
            raise table.error(
                f"--emg-max/--mvc-emg normalise raw EMG, but the file has {processed!r} "
                f"(processed) {why}",
                row=None,
            )
        message = f"{processed} must be within [0, 1], got {{value!r}}"
        _check_range(table, processed, 0.0, 1.0, message)
        return t, table.columns[processed]
    from forearm_sim.muscle import signals  # scipy.signal: only where raw EMG is read

    t = check_time(table, time, from_zero=from_zero, max_duration=max_duration, uniform=True)
    lim = signals.RAW_EMG_LIMIT_V
    _check_range(
        table,
        raw,
        -lim,
        lim,
        "raw EMG {value!r} V is beyond ±{hi:g} V (an amplifier's output range; is it in mV or µV?)",
    )
    fs = 1.0 / float(np.median(np.diff(t)))
    try:
        return t, signals.stimulation_from_emg(table.columns[raw], fs=fs, maximum=emg_max)
    except ValueError as exc:
        raise table.error(str(exc), column=raw) from None


def _read_envelope(path, signal: _Signal, emg_max, *, from_zero, max_duration):
    request = signal.request()
    request["required"] = (time_column(path), *request.get("required", ()))
    table = read_table(path, **request)
    return _envelope(table, signal, emg_max, from_zero, max_duration)


def read_stimulation(
    path, *, column=None, emg_max: float | None = None, max_duration=MAX_DURATION_S
):
    """A stimulation trace: a CSV with ``time_s`` (from 0), or an OpenSim .sto/.mot with
    ``time``, and ``stimulation`` (processed, 0-1) or ``emg_raw_V`` (raw EMG, V,
    uniformly sampled; processed here), or the named ``column`` (raw EMG if its name
    ends in ``_raw_V``).

    Returns:
        (time s, stimulation), arrays of shape (n,).
    """
    return _read_envelope(
        path,
        _Signal("stimulation", column),
        emg_max,
        from_zero=True,
        max_duration=max_duration,
    )


def read_emg(path, *, column=None, emg_max: float | None = None, max_duration=MAX_DURATION_S):
    """EMG of a stroke: a CSV with ``time_s``, or an OpenSim .sto/.mot with ``time``, and
    ``emg`` (processed, 0-1) or ``emg_raw_V`` (raw, V), or the named ``column`` (raw EMG
    if its name ends in ``_raw_V``, else processed).

    Returns:
        (time s, processed EMG in [0, 1]).
    """
    signal = _Signal("emg", column)
    return _read_envelope(path, signal, emg_max, from_zero=False, max_duration=max_duration)


def mvc_from_file(path) -> float:
    """Envelope peak (V) of a maximal contraction's raw EMG (CSV: time_s, emg_raw_V; or
    an OpenSim file with time, emg_raw_V), processed by the thesis pipeline; use it to
    normalise other EMG."""
    from forearm_sim.muscle import signals  # scipy.signal: only where raw EMG is read

    time = time_column(path)
    table = read_table(path, required=(time, RAW_EMG_COLUMN))
    t = check_time(table, time, uniform=True, max_duration=math.inf)
    try:
        env = signals.linear_envelope(table.columns[RAW_EMG_COLUMN], fs=1.0 / np.median(np.diff(t)))
        return signals.check_envelope_peak(float(env.max()))
    except ValueError as exc:
        raise table.error(str(exc), column=RAW_EMG_COLUMN) from None


# --- Strokes: kinematics, EMG, impact -------------------------------------------------

_DEG_RANGE = "{value!r} deg is outside the model's range {lo:g}..{hi:g} deg"
ANGLE_KEYS = ("flexion_deg", "deviation_deg")  # a stroke CSV's columns; angle_range's keys


def read_stroke(
    path,
    *,
    emg=None,
    emg_column: str | None = None,
    flexion_column: str = "flexion",
    deviation_column: str = "deviation",
    emg_max=None,
    angle_range=None,
    max_duration=MAX_DURATION_S,
    muscles: tuple[str, ...] = (),
) -> dict:
    """A stroke: wrist angles, EMG and impact time.

    The angles come from a CSV (``time_s``, ``flexion_deg`` (flexion +),
    ``deviation_deg`` (ulnar +)) or an OpenSim .mot/.sto (``time`` and the columns
    ``flexion_column``, ``deviation_column``, in degrees or radians as its ``inDegrees``
    says). The EMG from the file ``emg`` if given, else from ``path`` (see
    :func:`read_emg`; a motion file holds it only in a named ``emg_column``). The impact
    from a ``# impact_s: T`` comment (``impact_s=T`` in an OpenSim header) or an
    ``impact`` column (1 at the impact sample).

    A CSV stroke may also hold one processed EMG column per muscle, ``emg_<muscle>`` (0-1)
    for each name in ``muscles``, beside or instead of the unnamed ``emg``/``emg_raw_V``
    (CSV strokes only: a motion file's EMG comes from ``emg``/``emg_column``).

    Args:
        angle_range: Optional {"flexion_deg": (lo, hi), "deviation_deg": (lo, hi)} in deg.
        muscles: Muscle names whose ``emg_<muscle>`` columns are read.

    Returns:
        dict(kin_time, flexion, deviation (rad), emg_time, emg (the unnamed trace, or None
        when the file has only per-muscle columns), muscle_emg (muscle -> trace, on
        emg_time), impact (s or None)).
    """
    fmt = TableFormat.of(path)
    opensim = fmt is TableFormat.OPENSIM
    if opensim and emg is None and emg_column is None:
        raise InputFileError(
            path,
            "a motion file needs the EMG in a second file (--emg), or its EMG column "
            "named (--emg-column)",
        )
    angles = (flexion_column, deviation_column) if opensim else ANGLE_KEYS
    signal = _Signal("emg", emg_column)
    inside = signal.request() if emg is None else {}
    per_muscle = tuple(f"emg_{m}" for m in muscles) if emg is None and not opensim else ()
    table = read_table(
        path,
        required=(fmt.time_column, *angles, *inside.get("required", ())),
        optional=("impact", *inside.get("optional", ()), *per_muscle),
        exclusive=inside.get("exclusive", ()),
        meta_keys=("impact_s", "indegrees"),
    )
    if emg is None and not opensim:  # an EMG column of no muscle would be ignored
        known = {*per_muscle, *inside.get("required", ()), *inside.get("optional", ())}
        stray = [n for n in table.names if n.startswith("emg") and n not in known]
        if stray:
            raise InputFileError(
                path,
                "EMG column of no wrist muscle; per-muscle columns are "
                + ", ".join(f"emg_{m}" for m in muscles)
                + " (or one unnamed emg / emg_raw_V)",
                line=table.header_line,
                column=stray[0],
            )
    scale = 1.0
    if opensim:
        if "indegrees" not in table.meta:  # the endheader line: where it belongs
            raise InputFileError(path, "header lacks inDegrees=yes|no", line=table.header_line - 1)
        scale = 1.0 if table.meta["indegrees"][0] == "yes" else math.degrees(1.0)
    t = check_time(table, fmt.time_column, max_duration=max_duration, measured=True)
    out = dict(kin_time=t)
    degrees = [table.columns[c] * scale if opensim else table.columns[c] for c in angles]
    if scale == 1.0:
        _check_not_radians(table, angles, degrees)
    for name, column, key, deg in zip(("flexion", "deviation"), angles, ANGLE_KEYS, degrees):
        if angle_range:
            _check_angle(table, column, deg, angle_range[key], radians=scale != 1.0)
        out[name] = np.radians(deg)
    out["muscle_emg"] = {}
    for column, muscle in zip(per_muscle, muscles):
        if column in table.columns:
            out["emg_time"], out["muscle_emg"][muscle] = _envelope(
                table, _Signal(column, column), None, False, max_duration
            )
    if emg is None:
        unnamed = (signal.column, signal.default, RAW_EMG_COLUMN)
        if out["muscle_emg"] and not any(c in table.columns for c in unnamed if c):
            if emg_max is not None:
                raise table.error(
                    "--emg-max/--mvc-emg normalise raw EMG, but the file's EMG is processed "
                    f"per-muscle columns ({', '.join(f'emg_{m}' for m in out['muscle_emg'])})",
                    row=None,
                )
            out["emg"] = None  # per-muscle columns only
        else:
            out["emg_time"], out["emg"] = _envelope(table, signal, emg_max, False, max_duration)
    else:
        out["emg_time"], out["emg"] = read_emg(
            emg, column=emg_column, emg_max=emg_max, max_duration=max_duration
        )
        check_emg_covers_motion(emg, out["emg_time"], t)
    out["impact"] = _impact(table, t)
    return out


RADIAN_LOOK = (math.pi / 2, 0.2)  # deg: a stroke within ±1.571 that moves > 0.2


def _check_not_radians(table, columns, degrees) -> None:
    """Refuses a stroke whose degree columns look like radians: both stay within ±π/2
    while the wrist moves (a backhand in degrees spans tens of degrees)."""
    bound, moving = RADIAN_LOOK
    largest = max(float(np.max(np.abs(d))) for d in degrees)
    if largest <= bound and max(float(np.ptp(d)) for d in degrees) > moving:
        where = (
            "inDegrees=yes" if table.format is TableFormat.OPENSIM else "the columns are in degrees"
        )
        raise table.error(
            f"the wrist angles stay within ±{bound:.4g} (largest |value| {largest:.4g}) while "
            f"the wrist moves, yet {where}: these look like radians (a stroke in degrees "
            "spans tens of degrees); convert them, or give a motion file with inDegrees=no",
            row=None,
            column=columns[0],
        )


def _check_angle(table, column, deg, lo_hi, *, radians: bool):
    lo, hi = lo_hi
    bad = np.flatnonzero(~((deg >= lo) & (deg <= hi)))
    if bad.size:
        i = int(bad[0])
        message = _DEG_RANGE.format(value=float(deg[i]), lo=lo, hi=hi)
        if radians:  # the message gives the file's own value too
            raw = float(table.columns[column][i])
            message += f" (the file holds radians, inDegrees=no: {raw:.6g} rad)"
        raise table.error(message, row=i, column=column)


def _impact(table: Table, t: np.ndarray) -> float | None:
    cols = table.columns
    if "impact_s" in table.meta and "impact" in cols:
        raise table.error("gives the impact twice ('# impact_s:' and an 'impact' column)")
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
        return impact
    if "impact" in cols and np.any(cols["impact"] > 0):
        return float(t[int(np.flatnonzero(cols["impact"] > 0)[0])])
    return None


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
