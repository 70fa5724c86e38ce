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
    text = read_text(path)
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


def read_text(path) -> str:
    """A user file's text, or an InputFileError naming it."""
    try:
        return Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise InputFileError(path, f"cannot read: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise InputFileError(path, "not UTF-8 text") from None


def _read_envelope(path, column: str, emg_max: float | None):
    """``time_s`` and either ``column`` (processed, in [0, 1]) or ``emg_raw_V`` (raw EMG,
    processed by the thesis pipeline: full-wave rectification, 3 Hz 2nd-order dual-pass
    Butterworth, normalised to ``emg_max`` V or to the trace's own peak)."""
    path = Path(path)
    cols, _, lines = read_table(path, required=("time_s",), optional=(column, "emg_raw_V"))
    t = cols["time_s"]
    check_time(path, t, lines["time_s"])
    if column in cols:
        _check_range(
            path,
            cols[column],
            lines[column],
            column,
            0.0,
            1.0,
            f"{column} must be within [0, 1], got {{value!r}}",
        )
        return t, cols[column]
    if "emg_raw_V" in cols:
        fs = 1.0 / float(np.median(np.diff(t)))
        try:
            return t, signals.stimulation_from_emg(cols["emg_raw_V"], fs=fs, maximum=emg_max)
        except ValueError as exc:
            raise InputFileError(path, str(exc), column="emg_raw_V") from None
    raise InputFileError(path, f"needs a {column!r} or an 'emg_raw_V' column", line=1)


def read_stimulation(path, *, emg_max: float | None = None):
    """A stimulation trace: CSV with ``time_s`` and ``stimulation`` (processed, 0-1) or
    ``emg_raw_V`` (processed here, see :func:`_read_envelope`).

    Returns:
        (time s, stimulation), arrays of shape (n,).
    """
    return _read_envelope(path, "stimulation", emg_max)


def read_emg(path, *, emg_max: float | None = None):
    """EMG of a stroke: CSV with ``time_s`` and ``emg`` (processed, 0-1) or ``emg_raw_V``.

    Returns:
        (time s, processed EMG in [0, 1]).
    """
    return _read_envelope(path, "emg", emg_max)


def _check_range(
    path,
    values,
    lines,
    column,
    lo,
    hi,
    message="{value!r} deg is outside the model's range {lo:g}..{hi:g} deg",
):
    bad = np.flatnonzero((values < lo) | (values > hi))
    if bad.size:
        i = int(bad[0])
        raise InputFileError(
            path, message.format(value=float(values[i]), lo=lo, hi=hi), line=lines[i], column=column
        )


def read_stroke_csv(path, *, emg_max=None, angle_range=None):
    """A stroke CSV: ``time_s``, ``emg`` or ``emg_raw_V``, ``flexion_deg`` (flexion +),
    ``deviation_deg`` (ulnar +); impact from a ``# impact_s: T`` comment or an ``impact``
    column (1 at the impact sample).

    Args:
        angle_range: Optional {"flexion_deg": (lo, hi), "deviation_deg": (lo, hi)} in deg.

    Returns:
        dict(kin_time, flexion, deviation (rad), emg_time, emg, impact).
    """
    path = Path(path)
    cols, meta, lines = read_table(
        path, required=("time_s", "flexion_deg", "deviation_deg"), optional=("impact",)
    )
    t = cols["time_s"]
    check_time(path, t, lines["time_s"])
    for c in ("flexion_deg", "deviation_deg"):
        if angle_range:
            _check_range(path, cols[c], lines[c], c, *angle_range[c])
    et, emg = read_emg(path, emg_max=emg_max)
    impact = None
    if "impact_s" in meta:
        try:
            impact = float(meta["impact_s"])
        except ValueError:
            raise InputFileError(
                path, f"impact_s must be a number, got {meta['impact_s']!r}", line=1
            ) from None
    elif "impact" in cols and np.any(cols["impact"] > 0):
        impact = float(t[int(np.flatnonzero(cols["impact"] > 0)[0])])
    return dict(
        kin_time=t,
        flexion=np.radians(cols["flexion_deg"]),
        deviation=np.radians(cols["deviation_deg"]),
        emg_time=et,
        emg=emg,
        impact=impact,
    )


def read_motion(path, *, flexion_column: str, deviation_column: str, angle_range=None):
    """OpenSim motion/storage file (.mot/.sto): header ending in ``endheader`` (with
    ``inDegrees=yes|no``), then tab- or space-separated column labels with ``time``.

    Returns:
        dict(kin_time, flexion, deviation (rad), impact=None).
    """
    path = Path(path)
    lines = read_text(path).splitlines()
    in_degrees = None
    end = None
    for i, line in enumerate(lines):
        s = line.strip()
        if s.lower() == "endheader":
            end = i
            break
        if s.lower().startswith("indegrees"):
            in_degrees = s.split("=", 1)[1].strip().lower() == "yes"
    if end is None:
        raise InputFileError(path, "no 'endheader' line (not an OpenSim motion file)")
    if in_degrees is None:
        raise InputFileError(path, "header lacks inDegrees=yes|no", line=end + 1)
    labels = lines[end + 1].split()
    for c in ("time", flexion_column, deviation_column):
        if c not in labels:
            raise InputFileError(
                path, f"column {c!r} not found (columns: {', '.join(labels)})", line=end + 2
            )
    idx = [labels.index(c) for c in ("time", flexion_column, deviation_column)]
    rows, numbers = [], []
    for k, line in enumerate(lines[end + 2 :], start=end + 3):
        if not line.strip():
            continue
        cells = line.split()
        if len(cells) != len(labels):
            raise InputFileError(path, f"has {len(cells)} cells, expected {len(labels)}", line=k)
        vals = []
        for j, name in zip(idx, ("time", flexion_column, deviation_column)):
            try:
                v = float(cells[j])
            except ValueError:
                raise InputFileError(
                    path, f"not a number: {cells[j]!r}", line=k, column=name
                ) from None
            if not math.isfinite(v):
                raise InputFileError(
                    path, f"not a finite number: {cells[j]!r}", line=k, column=name
                )
            vals.append(v)
        numbers.append(vals)
        rows.append(k)
    if not numbers:
        raise InputFileError(path, "no data rows", line=end + 2)
    data = np.array(numbers)
    t = data[:, 0]
    check_time(path, t, rows, column="time")
    fe, dev = data[:, 1], data[:, 2]
    if not in_degrees:
        fe, dev = np.degrees(fe), np.degrees(dev)
    if angle_range:
        _check_range(path, fe, rows, flexion_column, *angle_range["flexion_deg"])
        _check_range(path, dev, rows, deviation_column, *angle_range["deviation_deg"])
    return dict(kin_time=t, flexion=np.radians(fe), deviation=np.radians(dev), impact=None)


def mvc_from_file(path) -> float:
    """Envelope peak (V) of a maximal contraction's raw EMG (CSV: time_s, emg_raw_V),
    processed by the thesis pipeline; use it to normalise other EMG."""
    path = Path(path)
    cols, _, lines = read_table(path, required=("time_s", "emg_raw_V"))
    check_time(path, cols["time_s"], lines["time_s"])
    fs = 1.0 / float(np.median(np.diff(cols["time_s"])))
    try:
        peak = float(signals.linear_envelope(cols["emg_raw_V"], fs=fs).max())
    except ValueError as exc:
        raise InputFileError(path, str(exc), column="emg_raw_V") from None
    if not peak > 0:
        raise InputFileError(
            path, "the maximal contraction's EMG envelope is zero", column="emg_raw_V"
        )
    return peak
