"""Reading user files: stimulation traces (CSV)."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from forearm_sim import signals
from forearm_sim.errors import InputFileError


def read_table(path, *, required: tuple[str, ...], optional: tuple[str, ...] = ()):
    """Reads a numeric CSV with a header row; ``#`` lines are comments.

    Returns:
        (columns: name -> float array, metadata: dict of ``# key: value`` comments).

    Raises:
        InputFileError: naming file, line and column of the first problem.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise InputFileError(path, f"cannot read: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise InputFileError(path, "not UTF-8 text") from None
    meta, names, rows = {}, None, []
    for lineno, line in enumerate(text.splitlines(), start=1):
        s = line.strip()
        if not s:
            continue
        if s.startswith("#"):
            if ":" in s:
                k, v = s[1:].split(":", 1)
                meta[k.strip().lower()] = v.strip()
            continue
        cells = [c.strip() for c in next(csv.reader([line]))]
        if names is None:
            names, header_line = cells, lineno
            continue
        rows.append((lineno, cells))
    if names is None:
        raise InputFileError(path, "no header row")
    for col in required:
        if col not in names:
            raise InputFileError(
                path,
                f"required column {col!r} is missing (columns: {', '.join(names)})",
                line=header_line,
            )
    if not rows:
        raise InputFileError(path, "no data rows", line=header_line)
    wanted = [c for c in (*required, *optional) if c in names]
    out = {c: np.empty(len(rows)) for c in wanted}
    for r, (lineno, cells) in enumerate(rows):
        if len(cells) != len(names):
            raise InputFileError(
                path, f"has {len(cells)} cells, expected {len(names)}", line=lineno
            )
        for c in wanted:
            cell = cells[names.index(c)]
            try:
                value = float(cell)
            except ValueError:
                raise InputFileError(
                    path, f"not a number: {cell!r}", line=lineno, column=c
                ) from None
            if not math.isfinite(value):
                raise InputFileError(path, f"not a finite number: {cell!r}", line=lineno, column=c)
            out[c][r] = value
    return out, meta, {c: [ln for ln, _ in rows] for c in wanted}


def check_time(path, time, lines, column="time_s"):
    bad = np.flatnonzero(np.diff(time) <= 0)
    if bad.size:
        i = int(bad[0]) + 1
        raise InputFileError(path, "time must increase strictly", line=lines[i], column=column)


def read_stimulation(path, *, emg_max: float | None = None):
    """A stimulation trace: CSV with ``time_s`` and either ``stimulation`` (processed,
    in [0, 1]) or ``emg_raw_V`` (raw EMG, processed here by the thesis pipeline:
    full-wave rectification, 3 Hz 2nd-order dual-pass Butterworth, normalised to
    ``emg_max`` V or to the trace's own peak).

    Returns:
        (time s, stimulation), arrays of shape (n,).
    """
    path = Path(path)
    cols, _, lines = read_table(path, required=("time_s",), optional=("stimulation", "emg_raw_V"))
    t = cols["time_s"]
    check_time(path, t, lines["time_s"])
    if "stimulation" in cols:
        u = cols["stimulation"]
        bad = np.flatnonzero((u < 0) | (u > 1))
        if bad.size:
            i = int(bad[0])
            raise InputFileError(
                path,
                f"stimulation must be within [0, 1], got {float(u[i])!r}",
                line=lines["stimulation"][i],
                column="stimulation",
            )
        return t, u
    if "emg_raw_V" in cols:
        fs = 1.0 / float(np.median(np.diff(t)))
        try:
            return t, signals.stimulation_from_emg(cols["emg_raw_V"], fs=fs, maximum=emg_max)
        except ValueError as exc:
            raise InputFileError(path, str(exc), column="emg_raw_V") from None
    raise InputFileError(path, "needs a 'stimulation' or an 'emg_raw_V' column", line=1)
