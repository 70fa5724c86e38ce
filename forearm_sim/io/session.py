"""A subject's experimental session: ``trials.csv`` and one table file per trial.

The format (docs/estimation.md has a template)::

    SESSION/
      trials.csv        one row per trial: its file, protocol and conditions
      mvc_30deg.csv     time_s, angle_deg, torque_Nm [, velocity_deg_s] [, emg_raw_V]
      ...

``trials.csv`` columns (a cell may be empty where a column does not apply):

========================  ============================================================
``trial``                 a unique name
``file``                  the trial's table, relative to the session folder: a CSV
                          (``time_s``) or an OpenSim ``.sto``/``.mot`` (``time``) with
                          ``angle_deg`` (IP flexion, deg), ``torque_Nm`` (the transducer's
                          flexion torque, N m), optionally ``velocity_deg_s``
``protocol``              ``mvc``, ``quick-release`` or ``quick-stretch``
``start_angle_deg``       IP flexion held before the trial, deg (every protocol)
``hold_torque_Nm``        quick release and stretch: the isometric hold, N m (empty for a
                          relaxed stretch)
``step_torque_Nm``        quick release: the motor torque after the step, N m
``release_s``             quick release: time of the torque step in the file, s
``amplitude_deg``         stretch: the rotation, deg
``duration_ms``           stretch: the ramp's duration, ms
``onset_s``               stretch: time the ramp starts in the file, s
``direction``             quick release ``concentric``/``eccentric``; stretch
                          ``stretch``/``release``
``relaxed``               stretch: ``yes`` for a relaxed-muscle stretch, else ``no``/empty
========================  ============================================================

Every problem is an :class:`~forearm_sim.errors.InputFileError` naming the file, line and
column (a ``trials.csv`` row by its line).
"""

from __future__ import annotations

import csv
import dataclasses
import enum
import math
import os
from pathlib import Path

import numpy as np

from forearm_sim.errors import InputFileError
from forearm_sim.io import files, tables

INDEX = "trials.csv"
MAX_INDEX_ROWS = 10_000


class Protocol(str, enum.Enum):
    """The chapter-2 protocols a session's trials follow."""

    MVC = "mvc"
    """Maximal voluntary isometric contraction at one IP angle (force-length, Po)."""
    QUICK_RELEASE = "quick-release"
    """Torque step from an isometric hold at constant effort (force-velocity)."""
    QUICK_STRETCH = "quick-stretch"
    """Isovelocity rotation from a hold (series stiffness)."""


COLUMNS = (
    "trial",
    "file",
    "protocol",
    "start_angle_deg",
    "hold_torque_Nm",
    "step_torque_Nm",
    "release_s",
    "amplitude_deg",
    "duration_ms",
    "onset_s",
    "direction",
    "relaxed",
)
NUMBERS = (
    "start_angle_deg",
    "hold_torque_Nm",
    "step_torque_Nm",
    "release_s",
    "amplitude_deg",
    "duration_ms",
    "onset_s",
)
# The conditions each protocol needs (the others must be empty or are ignored: see below).
NEEDS = {
    Protocol.MVC: ("start_angle_deg",),
    Protocol.QUICK_RELEASE: (
        "start_angle_deg",
        "hold_torque_Nm",
        "step_torque_Nm",
        "release_s",
        "direction",
    ),
    Protocol.QUICK_STRETCH: (
        "start_angle_deg",
        "amplitude_deg",
        "duration_ms",
        "onset_s",
        "direction",
    ),
}
DIRECTIONS = {
    Protocol.QUICK_RELEASE: ("concentric", "eccentric"),
    Protocol.QUICK_STRETCH: ("stretch", "release"),
}
ANGLE_RANGE_DEG = (-10.0, 100.0)  # the IP joint's range (models/thumb_ip.xml)
ANGLE_SLACK_DEG = 5.0  # a recorded angle may pass the range by this much (a soft stop)


@dataclasses.dataclass(frozen=True)
class Trial:
    """One trial: its conditions (SI units) and its recorded series.

    Attributes:
        name: The ``trial`` cell.
        protocol: :class:`Protocol`.
        path: The trial's table file.
        line: Its row's line in ``trials.csv``.
        start_angle: rad.
        hold_torque: N m (None: relaxed or MVC).
        step_torque: N m (quick release).
        release_time: s (quick release).
        amplitude: rad (stretch).
        duration: s (stretch ramp).
        onset: s (stretch ramp start).
        direction: ``concentric``/``eccentric``/``stretch``/``release`` or None.
        relaxed: A relaxed-muscle stretch.
        time: s, shape (n,).
        angle: IP flexion, rad, shape (n,).
        torque: Transducer flexion torque, N m, shape (n,).
        velocity: rad/s, shape (n,), or None (not recorded).
    """

    name: str
    protocol: Protocol
    path: Path
    line: int
    start_angle: float
    hold_torque: float | None
    step_torque: float | None
    release_time: float | None
    amplitude: float | None
    duration: float | None
    onset: float | None
    direction: str | None
    relaxed: bool
    time: np.ndarray
    angle: np.ndarray
    torque: np.ndarray
    velocity: np.ndarray | None

    def error(self, message: str, *, index: Path, column: str | None = None) -> InputFileError:
        """An error about this trial's conditions, naming its row of ``trials.csv``."""
        return InputFileError(
            index, f"trial {self.name!r}: {message}", line=self.line, column=column
        )


@dataclasses.dataclass(frozen=True)
class Session:
    """A session folder read and checked: its trials by protocol."""

    folder: Path
    trials: tuple[Trial, ...]

    @property
    def index(self) -> Path:
        return self.folder / INDEX

    def of(self, protocol: Protocol) -> tuple[Trial, ...]:
        return tuple(t for t in self.trials if t.protocol is protocol)

    @property
    def files(self) -> list[Path]:
        """Every file the session consists of (for a manifest's inputs)."""
        return [self.index, *(t.path for t in self.trials)]


def read_session(folder) -> Session:
    """Reads ``folder/trials.csv`` and every trial file it names, checking each.

    Raises:
        InputFileError: naming the file, line and column of the first problem: a missing
            index or trial file, an unknown protocol or direction, a missing or
            non-numeric condition, time that does not increase, torque of the wrong sign
            (a flexor's hold must read positive), conditions the data contradict (the
            angle held, a stretch's amplitude).
    """
    folder = Path(folder)
    index = folder / INDEX
    if not folder.is_dir():
        raise InputFileError(folder, "is not a session folder (no such folder)")
    if not os.path.lexists(index):
        raise InputFileError(index, "missing: a session folder needs an index of its trials")
    rows = _read_index(index)
    trials = []
    names, by_file = set(), {}
    for line, row in rows:  # names and files first: a duplicate is the index's error
        if row["trial"] in names:
            raise InputFileError(
                index, f"trial name {row['trial']!r} is used twice", line=line, column="trial"
            )
        if row["file"] in by_file:
            raise InputFileError(
                index,
                f"trial file {row['file']!r} is also trial {by_file[row['file']]!r}'s: one file "
                "per trial",
                line=line,
                column="file",
            )
        names.add(row["trial"])
        by_file[row["file"]] = row["trial"]
    for line, row in rows:
        trials.append(_read_trial(folder, index, line, row))
    if not trials:
        raise InputFileError(index, "lists no trials")
    return Session(folder, tuple(trials))


def _read_index(index: Path) -> list[tuple[int, dict]]:
    text = files.read_text(index, limit=files.MAX_INDEX_BYTES, what="a session's trials.csv")
    lines = [
        (i + 1, s) for i, s in enumerate(text.splitlines()) if s.strip() and not s.startswith("#")
    ]
    if not lines:
        raise InputFileError(index, "is empty: it needs a header row and one row per trial")
    if len(lines) > MAX_INDEX_ROWS:
        raise InputFileError(index, f"lists more than {MAX_INDEX_ROWS} trials")
    reader = csv.reader([s for _, s in lines])
    try:
        parsed = list(reader)
    except csv.Error as exc:
        raise InputFileError(index, f"not a CSV table: {exc}") from None
    header = [h.strip() for h in parsed[0]]
    header_line = lines[0][0]
    unknown = [h for h in header if h not in COLUMNS]
    if unknown:
        raise InputFileError(
            index,
            f"unknown column {unknown[0]!r}; the columns are {', '.join(COLUMNS)}",
            line=header_line,
            column=unknown[0],
        )
    for required in ("trial", "file", "protocol", "start_angle_deg"):
        if required not in header:
            raise InputFileError(index, f"missing column {required!r}", line=header_line)
    out = []
    for (line, _), cells in zip(lines[1:], parsed[1:]):
        if len(cells) != len(header):
            raise InputFileError(
                index, f"has {len(cells)} cells, the header {len(header)}", line=line
            )
        row = dict.fromkeys(COLUMNS, "")
        row.update({h: c.strip() for h, c in zip(header, cells)})
        out.append((line, row))
    return out


def _number(index, line, row, column) -> float | None:
    """A condition's cell: None where empty (it does not apply), else a finite number."""
    text = row[column]
    return None if text == "" else tables.cell_number(index, text, line, column)


def _read_trial(folder: Path, index: Path, line: int, row: dict) -> Trial:
    try:
        protocol = Protocol(row["protocol"])
    except ValueError:
        choices = ", ".join(p.value for p in Protocol)
        raise InputFileError(
            index,
            f"unknown protocol {row['protocol']!r}; choose one of {choices}",
            line=line,
            column="protocol",
        ) from None
    if not row["trial"]:
        raise InputFileError(index, "empty trial name", line=line, column="trial")
    values = {c: _number(index, line, row, c) for c in NUMBERS}
    for column in NEEDS[protocol]:
        if (values.get(column) if column in NUMBERS else row[column]) in (None, ""):
            raise InputFileError(
                index, f"a {protocol.value} trial needs {column}", line=line, column=column
            )
    direction = row["direction"] or None
    if protocol in DIRECTIONS and direction not in DIRECTIONS[protocol]:
        raise InputFileError(
            index,
            f"direction of a {protocol.value} trial must be "
            f"{' or '.join(DIRECTIONS[protocol])}, got {row['direction']!r}",
            line=line,
            column="direction",
        )
    relaxed_text = row["relaxed"].lower()
    if relaxed_text not in ("", "yes", "no"):
        raise InputFileError(
            index, f"relaxed must be yes or no, got {row['relaxed']!r}", line=line, column="relaxed"
        )
    relaxed = relaxed_text == "yes"
    if relaxed and protocol is not Protocol.QUICK_STRETCH:
        raise InputFileError(
            index,
            f"relaxed = yes applies to quick-stretch trials, not to a {protocol.value} trial",
            line=line,
            column="relaxed",
        )
    if protocol is Protocol.QUICK_STRETCH and not relaxed and values["hold_torque_Nm"] is None:
        raise InputFileError(
            index,
            "a quick-stretch trial needs hold_torque_Nm (or relaxed = yes)",
            line=line,
            column="hold_torque_Nm",
        )
    lo, hi = ANGLE_RANGE_DEG
    if not lo <= values["start_angle_deg"] <= hi:
        raise InputFileError(
            index,
            f"{values['start_angle_deg']:g} deg is outside the IP joint's range {lo:g}..{hi:g} deg",
            line=line,
            column="start_angle_deg",
        )
    for column in ("hold_torque_Nm", "step_torque_Nm", "amplitude_deg", "duration_ms"):
        if values[column] is not None and not values[column] >= 0:
            raise InputFileError(
                index, f"must be >= 0, got {values[column]:g}", line=line, column=column
            )
    for column in ("amplitude_deg", "duration_ms"):
        if protocol is Protocol.QUICK_STRETCH and not values[column] > 0:
            raise InputFileError(
                index, f"must be > 0, got {values[column]:g}", line=line, column=column
            )
    if protocol is Protocol.QUICK_RELEASE:
        hold, step = values["hold_torque_Nm"], values["step_torque_Nm"]
        if (step < hold) != (direction == "concentric") or step == hold:
            raise InputFileError(
                index,
                f"a {direction} step goes {'below' if direction == 'concentric' else 'above'} "
                f"its hold, but step_torque_Nm {step:g} N m against hold_torque_Nm {hold:g} N m "
                "does not",
                line=line,
                column="step_torque_Nm",
            )
    if not row["file"]:
        raise InputFileError(index, "empty file name", line=line, column="file")
    path = folder / row["file"]
    if Path(row["file"]).is_absolute() or folder.resolve() not in path.resolve().parents:
        raise InputFileError(
            index,
            f"trial file {row['file']!r} is not inside the session folder (give it relative "
            "to the folder, so the session moves as one)",
            line=line,
            column="file",
        )
    try:
        files.check_file(path)
    except InputFileError as exc:  # said from the index, where the name was written
        why = str(exc).removeprefix(f"{path}: ")
        raise InputFileError(
            index, f"trial file {row['file']!r} {why}", line=line, column="file"
        ) from None
    tcol = tables.time_column(path)
    table = tables.read_table(
        path,
        required=(tcol, "angle_deg", "torque_Nm"),
        optional=("velocity_deg_s",),
        allowed=frozenset(
            {tables.time_column(path), "angle_deg", "torque_Nm", "velocity_deg_s", "emg_raw_V"}
        ),
    )
    time = tables.check_time(table, tcol, max_duration=tables.MAX_DURATION_S, uniform=True)
    for column in ("angle_deg", "torque_Nm", "velocity_deg_s"):
        if column in table.columns:
            bad = np.flatnonzero(~np.isfinite(table.columns[column]))
            if bad.size:
                raise table.error("must be a finite number", row=int(bad[0]), column=column)
    angle_deg = table.columns["angle_deg"]
    out_of_range = np.flatnonzero(
        (angle_deg < lo - ANGLE_SLACK_DEG) | (angle_deg > hi + ANGLE_SLACK_DEG)
    )
    if out_of_range.size:
        i = int(out_of_range[0])
        raise table.error(
            f"{angle_deg[i]:g} deg is outside the IP joint's range {lo:g}..{hi:g} deg",
            row=i,
            column="angle_deg",
        )
    trial = Trial(
        name=row["trial"],
        protocol=protocol,
        path=path,
        line=line,
        start_angle=math.radians(values["start_angle_deg"]),
        hold_torque=values["hold_torque_Nm"],
        step_torque=values["step_torque_Nm"],
        release_time=values["release_s"],
        amplitude=None
        if values["amplitude_deg"] is None
        else math.radians(values["amplitude_deg"]),
        duration=None if values["duration_ms"] is None else values["duration_ms"] * 1e-3,
        onset=values["onset_s"],
        direction=direction,
        relaxed=relaxed,
        time=time,
        angle=np.radians(angle_deg),
        torque=table.columns["torque_Nm"],
        velocity=(
            np.radians(table.columns["velocity_deg_s"])
            if "velocity_deg_s" in table.columns
            else None
        ),
    )
    _check_against_data(trial, index, table)
    return trial


# How far the data may stray from the stated conditions before they contradict them.
ANGLE_TOLERANCE_DEG = 2.0
AMPLITUDE_TOLERANCE = 0.3  # relative
HOLD_TOLERANCE = 0.25  # relative
HOLD_S = 0.02  # s: the hold read before a step or ramp
STEADY_TOLERANCE = 0.01  # of the hold torque (release) or the amplitude (stretch)
STEP_REACHED = 0.5  # a quick release's torque must go at least half-way to its step
RELEASE_AFTER_S = 0.05  # s a quick release's file must cover after the step
STRETCH_AFTER_S = 0.003  # s after a stretch's ramp: the static window's end


def _check_against_data(trial: Trial, index: Path, table: tables.Table) -> None:
    t = trial.time
    start = trial.release_time if trial.protocol is Protocol.QUICK_RELEASE else trial.onset
    if start is not None and not t[0] < start < t[-1]:
        column = "release_s" if trial.protocol is Protocol.QUICK_RELEASE else "onset_s"
        raise trial.error(
            f"{column} {start:g} s is outside the file's time {t[0]:g}..{t[-1]:g} s",
            index=index,
            column=column,
        )
    if start is not None:
        # The hold (20 ms before the step or ramp) and what the estimate reads after it.
        column = "release_s" if trial.protocol is Protocol.QUICK_RELEASE else "onset_s"
        need = RELEASE_AFTER_S if trial.protocol is Protocol.QUICK_RELEASE else trial.duration
        need += 0.0 if trial.protocol is Protocol.QUICK_RELEASE else STRETCH_AFTER_S
        if t[0] > start - HOLD_S or t[-1] < start + need:
            raise trial.error(
                f"the file ({t[0]:g}..{t[-1]:g} s) must cover {HOLD_S * 1e3:g} ms of hold before "
                f"{column} {start:g} s and {need * 1e3:g} ms after it ({trial.path.name})",
                index=index,
                column=column,
            )
    before = (t >= start - HOLD_S) & (t < start) if start is not None else np.ones(t.size, bool)
    if before.sum() < 2:
        raise trial.error("the file has fewer than 2 samples before the trial's start", index=index)
    held = float(np.degrees(np.median(trial.angle[before])))
    if abs(held - math.degrees(trial.start_angle)) > ANGLE_TOLERANCE_DEG:
        radians = abs(held - trial.start_angle) < 0.05 * max(abs(trial.start_angle), 0.1)
        raise trial.error(
            f"start_angle_deg says {math.degrees(trial.start_angle):g} deg, but the file holds "
            f"{held:.2f} deg ({trial.path.name})"
            + ("; are the file's angles in radians? angle_deg is in degrees" if radians else ""),
            index=index,
            column="start_angle_deg",
        )
    torque = float(np.median(trial.torque[before]))
    if not trial.relaxed and torque <= 0:
        raise InputFileError(
            trial.path,
            f"the torque before the trial's start is {torque:.3g} N m: a flexor's torque "
            "must be positive (flexion); is the sign reversed?",
            column="torque_Nm",
        )
    if trial.hold_torque is not None and trial.hold_torque > 0:
        if abs(torque - trial.hold_torque) > HOLD_TOLERANCE * trial.hold_torque:
            raise trial.error(
                f"hold_torque_Nm says {trial.hold_torque:g} N m, but the file holds "
                f"{torque:.3g} N m ({trial.path.name})",
                index=index,
                column="hold_torque_Nm",
            )
    if start is not None:
        # A step or ramp must start at its stated time: the hold before it is steady (the
        # means of its two halves agree within 1 % and their noise).
        series = trial.torque if trial.protocol is Protocol.QUICK_RELEASE else trial.angle
        hold = series[before]
        half = hold.size // 2
        drift = abs(float(hold[half:].mean() - hold[:half].mean()))
        noise = float(np.std(np.diff(hold))) / math.sqrt(2.0)  # per sample
        scale = abs(torque) if trial.protocol is Protocol.QUICK_RELEASE else trial.amplitude
        if drift > STEADY_TOLERANCE * scale + 6.0 * noise / math.sqrt(max(half, 1)):
            column = "release_s" if trial.protocol is Protocol.QUICK_RELEASE else "onset_s"
            what = "torque" if trial.protocol is Protocol.QUICK_RELEASE else "angle"
            unit = "N m" if trial.protocol is Protocol.QUICK_RELEASE else "rad"
            raise trial.error(
                f"the {HOLD_S * 1e3:g} ms before {column} {start:g} s are no steady hold (the "
                f"{what} changes by {drift:.3g} {unit} between their halves): is {column} the "
                f"time the trial starts? ({trial.path.name})",
                index=index,
                column=column,
            )
    if trial.protocol is Protocol.QUICK_RELEASE:
        after = (t > start) & (t <= start + RELEASE_AFTER_S)
        change = trial.step_torque - torque
        reached = (
            trial.torque[after].min() - torque if change < 0 else trial.torque[after].max() - torque
        )
        if not reached / change > STEP_REACHED:
            raise trial.error(
                f"step_torque_Nm says the torque goes from {torque:.3g} to "
                f"{trial.step_torque:g} N m, but within {RELEASE_AFTER_S * 1e3:g} ms of "
                f"release_s it changes by {reached:+.3g} N m ({trial.path.name})",
                index=index,
                column="step_torque_Nm",
            )
    if trial.protocol is Protocol.QUICK_STRETCH:
        end = t >= trial.onset + trial.duration
        moved = float(np.median(trial.angle[end]) - np.median(trial.angle[before]))
        if abs(abs(moved) - trial.amplitude) > AMPLITUDE_TOLERANCE * trial.amplitude:
            raise trial.error(
                f"amplitude_deg says {math.degrees(trial.amplitude):g} deg, but the joint moved "
                f"{math.degrees(abs(moved)):.2f} deg ({trial.path.name})",
                index=index,
                column="amplitude_deg",
            )
        # The thumb's flexor (FPL) lengthens as the IP joint extends (its angle falls).
        if (moved < 0) != (trial.direction == "stretch"):
            should = "extends" if trial.direction == "stretch" else "flexes"
            raise trial.error(
                f"a {trial.direction} of FPL {should} the IP joint, but the joint "
                f"{'flexed' if moved > 0 else 'extended'} by "
                f"{math.degrees(abs(moved)):.2f} deg ({trial.path.name})",
                index=index,
                column="direction",
            )
