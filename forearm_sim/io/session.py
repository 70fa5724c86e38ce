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
import hashlib
import math
import os
import stat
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


def read_session(
    folder, *, max_duration: float = tables.MAX_DURATION_S, allow_implausible: bool | None = None
) -> Session:
    """Reads ``folder/trials.csv`` and every trial file it names, checking each.

    Args:
        max_duration: The longest trial accepted, s (``--max-duration``).
        allow_implausible: Read torques beyond :data:`MAX_TORQUE_NM` as they are (else
            refused as a unit error); None: as the command's ``--allow-implausible``
            (:func:`implausible_allowed`).

    Raises:
        InputFileError: naming the file, line and column of the first problem: a missing
            index or trial file, an index leading out of the folder, a file named by two
            rows (by any path or link) or copied over another (the same bytes), a
            duplicated column, an unknown protocol or direction, a missing or non-numeric
            condition, time that does not increase, torque of the wrong sign (a flexor's
            hold must read positive) or of an implausible size (a unit error), a file cut
            short, conditions the data contradict (the angle held, a stretch's amplitude,
            when the movement starts), a hold too noisy to read.
    """
    folder = Path(folder)
    index = folder / INDEX
    if not folder.is_dir():
        raise InputFileError(folder, "is not a session folder (no such folder)")
    if not os.path.lexists(index):
        raise InputFileError(index, "missing: a session folder needs an index of its trials")
    # realpath, not resolve(): a loop of links raises no RuntimeError (files names it).
    real, target = Path(os.path.realpath(folder)), Path(os.path.realpath(index))
    if real not in target.parents:  # as its trial files must
        raise InputFileError(
            index,
            f"leads out of the session folder (a link to {target}): the index must "
            "lie inside the folder, as its trial files must, so the session moves as one",
        )
    rows = _read_index(index)
    allowed = implausible_allowed(allow_implausible)
    trials = []
    names, by_file, sizes = set(), {}, {}
    for line, row in rows:  # names and files first: a duplicate is the index's error
        if row["trial"] in names:
            raise InputFileError(
                index, f"trial name {row['trial']!r} is used twice", line=line, column="trial"
            )
        names.add(row["trial"])
        # One recording per trial, compared by what the file is, not by its name: './x.csv',
        # 'sub/../x.csv', a symbolic or a hard link all name x.csv's bytes (same device and
        # inode). A file that cannot be looked at is _read_trial's to name.
        try:
            st = os.stat(folder / row["file"]) if row["file"] else None
        except OSError:
            st = None
        if st is None:
            continue
        key = (st.st_dev, st.st_ino)
        if key in by_file:
            trial, name, first = by_file[key]
            raise InputFileError(
                index,
                f"trial file {row['file']!r} is the file of trial {trial!r} (line {first})"
                + ("" if name == row["file"] else f", {name!r}, by another path or a link")
                + ": one file per trial (each repeat is its own recording)",
                line=line,
                column="file",
            )
        by_file[key] = (row["trial"], row["file"], line)
        inside = (
            not Path(row["file"]).is_absolute()
            and real in Path(os.path.realpath(folder / row["file"])).parents
        )
        if stat.S_ISREG(st.st_mode) and inside:  # else _read_trial refuses it unread
            sizes.setdefault(st.st_size, []).append((folder / row["file"], row, line))
    _check_copies(index, sizes)
    for line, row in rows:
        trials.append(_read_trial(folder, index, line, row, max_duration, allowed))
    if not trials:
        raise InputFileError(index, "lists no trials")
    return Session(folder, tuple(trials))


def _check_copies(index: Path, sizes: dict) -> None:
    """One recording per trial by content too: a file copied over another (``cp``) is the
    same recording under two names. Only files of one size can be equal, so the others are
    not read here; a file that cannot be read is _read_trial's to name."""
    for same_size in sizes.values():
        if len(same_size) < 2:
            continue
        seen = {}
        for path, row, line in same_size:
            digest = hashlib.sha256()
            try:
                with files.open_binary(path, limit=files.MAX_TABLE_BYTES, what="a table") as f:
                    while chunk := f.read(1 << 20):
                        digest.update(chunk)
            except (OSError, InputFileError):
                continue
            key = digest.digest()
            if key in seen:
                trial, first = seen[key]
                raise InputFileError(
                    index,
                    f"trial file {row['file']!r} has the same contents as trial {trial!r}'s "
                    f"(line {first}): one recording per trial (a copy of a recording is no "
                    "repeat of it)",
                    line=line,
                    column="file",
                )
            seen[key] = (row["trial"], line)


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
    for i, name in enumerate(header):  # else the last copy would silently win
        if name in header[:i]:
            raise InputFileError(
                index,
                f"column appears twice (columns {header.index(name) + 1} and {i + 1}); keep one",
                line=header_line,
                column=name,
            )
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


def _read_trial(
    folder: Path, index: Path, line: int, row: dict, max_duration: float, allowed: bool
) -> Trial:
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
    for column in ("hold_torque_Nm", "step_torque_Nm"):
        if values[column] is not None and values[column] > MAX_TORQUE_NM and not allowed:
            raise InputFileError(
                index,
                TORQUE_UNITS.format(what=f"{values[column]:g} N m", limit=MAX_TORQUE_NM),
                line=line,
                column=column,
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
    try:
        table = tables.read_table(
            path,
            required=(tcol, "angle_deg", "torque_Nm"),
            optional=("velocity_deg_s",),
            allowed=frozenset({tcol, "angle_deg", "torque_Nm", "velocity_deg_s", "emg_raw_V"}),
        )
    except InputFileError as exc:
        raise _cut_short(exc) from None
    time = tables.check_time(table, tcol, max_duration=max_duration, uniform=True)
    for column in ("angle_deg", "torque_Nm", "velocity_deg_s"):
        if column in table.columns:
            bad = np.flatnonzero(~np.isfinite(table.columns[column]))
            if bad.size:
                raise table.error("must be a finite number", row=int(bad[0]), column=column)
    torque = table.columns["torque_Nm"]
    k = int(np.argmax(np.abs(torque)))
    if abs(torque[k]) > MAX_TORQUE_NM and not allowed:
        raise table.error(
            TORQUE_UNITS.format(what=f"|torque| {abs(torque[k]):g} N m", limit=MAX_TORQUE_NM),
            row=k,
            column="torque_Nm",
        )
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


# A human FPL's maximal torque at the IP joint is about 1-2 N m (the thesis's subject:
# 1.39 N m, 161.3 N over 8.6 mm). Ten times the largest of those is no thumb's: a torque
# beyond it is a unit error (N mm reads 1000 times, N cm 100 times too big).
MAX_TORQUE_NM = 10.0
TORQUE_UNITS = (
    "{what} is beyond {limit:g} N m, and a human FPL's maximal torque at the IP joint is "
    "about 1-2 N m (the thesis's 1.39 N m): is the torque in N mm (1000 times) or N cm (100 "
    "times)? Torques are in N m (--allow-implausible reads the session as it is)"
)


def implausible_allowed(given: bool | None = None) -> bool:
    """Whether values outside the plausible ranges are read as they are: ``given``, or
    where None, the command's ``--allow-implausible`` (the CLI sets it for the whole
    command, as :func:`forearm_sim.io.muscle_file.implausible_allowed`)."""
    if given is not None:
        return bool(given)
    from forearm_sim.io import muscle_file

    # The context variable behind muscle_file.implausible_allowed(): one deliberate
    # choice covers the command's muscle file and its session alike.
    return muscle_file._allow_implausible.get()


def _cut_short(exc: InputFileError) -> InputFileError:
    """``exc`` (a trial file's refusal), with the likely cause added where its line is
    the file's last and has no line end: a file cut mid-line (a recording stopped, a copy
    cut short). A missing final line end alone is common and is not refused."""
    path, line = Path(exc.path), exc.line
    if line is None:
        return exc
    with files.open_binary(path, limit=files.MAX_TABLE_BYTES, what="a table") as f:
        ends, last = 0, b""
        while chunk := f.read(1 << 20):
            ends, last = ends + chunk.count(b"\n"), chunk[-1:]
    if last in (b"", b"\n") or line != ends + 1:
        return exc
    where = f"{path}, line {line}" + ("" if exc.column is None else f", column {exc.column!r}")
    return InputFileError(
        path,
        str(exc).removeprefix(f"{where}: ")
        + "; the file ends mid-line (its last line has no line end): was it cut short "
        "while it was written or copied?",
        line=line,
        column=exc.column,
    )


# How far the data may stray from the stated conditions before they contradict them.
ANGLE_TOLERANCE_DEG = 2.0
AMPLITUDE_TOLERANCE = 0.3  # relative
HOLD_TOLERANCE = 0.25  # relative
HOLD_S = 0.02  # s: the hold read before a step or ramp
STEADY_TOLERANCE = 0.01  # of the hold torque (release) or the amplitude (stretch)
STEP_REACHED = 0.5  # a quick release's torque must go at least half-way to its step
RELEASE_AFTER_S = 0.05  # s a quick release's file must cover after the step
STRETCH_AFTER_S = 0.003  # s after a stretch's ramp: the static window's end
# An MVC's plateau: its last PLATEAU_S may not average more than PLATEAU_RISE above the
# PLATEAU_S before. A torque still rising at the end is a plateau not reached: the virtual
# subject's 0.7 s MVC at 30 deg cut at 0.35 s (half) reads 248 %, at 0.45 s 31 % (its best
# 0.2 s 2.9 % below the plateau), at 0.5 s 11 % (1.0 %), at 0.55 s 3.7 % (0.4 %); whole,
# 0.1-0.2 %. The slower muscle of `subject --changes hill_b=-0.8` ends its 0.7 s MVCs at
# 8.6-10 % (estimated, they gave Po 10 % low). Effort wobbles: a sinusoid of amplitude A
# moves the two windows' means apart by at most 1.45 A (at 2.5 Hz for 0.15 s windows,
# less at any other frequency), so a whole MVC wobbling by +-2.5 % at 1-4 Hz, any phase,
# reads at most 3.9 % (+-4 %: 5.8 %). Real MVCs fluctuate by a few percent: a 1 % limit
# over 0.1 s windows refused a +-1.5 % wobble at 2 Hz.
PLATEAU_S = 0.15
PLATEAU_RISE = 0.06
# A hold's torque noise (per sample, over the samples before the step or ramp) may be at
# most this fraction of the hold. On the virtual subject's 0.2 N m holds, 10 times its
# noise reads 6-11 % and Hill's a comes out 8 % high; 15 times, 9-17 % and 11 %; 25 times,
# 15-28 % and 77 %.
NOISE_LIMIT = 0.15
# When the joint starts to move (movement_onset) must agree with release_s / onset_s
# within ONSET_TOLERANCE_S, plus two sample intervals, plus the onset's spread (the time
# the movement takes to rise out of the angle's noise). The virtual session's 147 releases
# and stretches agree within 0-4.5 ms (its 14-bit angle resolves a 0.01 N m step's first
# movement late), with 0.05-0.2 deg of angle noise added within 15 ms, inside the spread.
ONSET_TOLERANCE_S = 0.010
ONSET_SEARCH_S = 0.1  # s after the stated start: the onset fit's longest window
MOVE_END_DEG = 0.5  # the onset fit's end: the early movement, 23 steps of a 14-bit encoder


def _noise(x: np.ndarray) -> float:
    """The noise of a steady signal per sample: its differences' median absolute value
    over 0.6745 (a normal's MAD), over sqrt 2. A step or a few moving samples at the end
    of the window do not raise it, as they would raise a standard deviation."""
    if x.size < 3:
        return 0.0
    return float(np.median(np.abs(np.diff(x)))) / 0.6745 / math.sqrt(2.0)


@dataclasses.dataclass(frozen=True)
class Onset:
    """When a trial's movement starts (:func:`movement_onset`).

    Attributes:
        time: s.
        spread: s, how long the fitted movement takes to rise out of the hold's angle
            noise (three times it): the time's uncertainty beyond a sample's (0 for a
            noiseless angle).
    """

    time: float
    spread: float


def movement_onset(trial: Trial) -> Onset | None:
    """When the joint starts to move in a quick release or stretch, read from the angle
    alone; None where it never leaves its hold.

    A change point fitted by least squares: the angle is the hold's a0 until t0, then
    a0 + v (t - t0) + c (t - t0)^2, which holds a released phalanx's start from rest (v = 0),
    a stretch's isovelocity ramp (c = 0) and a small eccentric step's slow yield between
    them. The fit spans :data:`HOLD_S` before the stated start to where the angle first
    leaves the hold by :data:`MOVE_END_DEG` (a stretch: half its amplitude) or five times
    its noise, whichever is larger; t0 is the sample of least squared error (the noise
    averages over the window, where a threshold's crossing would move with it). Where that
    departure comes later than :data:`ONSET_SEARCH_S` after the stated start, its time is
    returned unfitted: the movement starts well after the stated time.
    """
    release = trial.protocol is Protocol.QUICK_RELEASE
    start = trial.release_time if release else trial.onset
    t, angle = trial.time, np.degrees(trial.angle)
    first, begin = np.searchsorted(t, (start - HOLD_S, start))
    hold = angle[first:begin]
    if hold.size < 2:
        return None
    noise = _noise(hold)
    end = MOVE_END_DEG if release else min(MOVE_END_DEG, math.degrees(trial.amplitude) / 2)
    away = np.abs(angle[first:] - np.median(hold)) > max(end, 5.0 * noise)
    if not away.any():
        return None
    stop = first + int(np.argmax(away)) + 1
    if t[stop - 1] > start + ONSET_SEARCH_S or stop - first < 3:
        return Onset(float(t[stop - 1]), 0.0)
    tw, aw = t[first:stop], angle[first:stop]
    # Every candidate t0 (a sample with the hold before it) at once: designs (k, n, 3).
    lag = np.maximum(tw[None, :] - tw[1:-1, None], 0.0)
    designs = np.stack([np.ones_like(lag), lag, lag * lag], axis=-1)
    coef = np.linalg.pinv(designs) @ aw  # (k, 3); pinv: the last candidates have rank < 3
    err = np.sum((np.einsum("knj,kj->kn", designs, coef) - aw) ** 2, axis=-1)
    k = int(np.argmin(err))
    _, v, c = np.abs(coef[k])  # the rise out of the noise: |v| tau + |c| tau^2 = 3 noise
    spread = 0.0
    if noise > 0:
        spread = 2 * 3 * noise / (v + math.sqrt(v * v + 4 * c * 3 * noise)) if v or c else math.inf
    return Onset(float(tw[1 + k]), spread)


def _check_plateau(trial: Trial, table: tables.Table) -> None:
    """An MVC's torque must have reached its plateau by the end of the recording."""
    t, torque = trial.time, trial.torque
    # A recording shorter than the two windows is judged by its two halves (one shorter
    # than the estimate's 0.2 s plateau window is refused there).
    n = min(int(round(PLATEAU_S / float(np.median(np.diff(t))))), torque.size // 2)
    if n < 2:
        return
    last, before = float(torque[-n:].mean()), float(torque[-2 * n : -n].mean())
    noise = 6.0 * _noise(torque[-2 * n :]) * math.sqrt(2.0 / n)  # of the means' difference
    if last - before > PLATEAU_RISE * abs(before) + noise:
        ms = n * float(np.median(np.diff(t))) * 1e3
        above = f"{100 * (last / before - 1):.1f} %" if before > 0 else f"{last - before:.3g} N m"
        raise table.error(
            f"the torque is still rising at the end of the recording: its last {ms:.0f} ms "
            f"average {last:.4g} N m, {above} above the {ms:.0f} ms before (a plateau holds "
            f"within {100 * PLATEAU_RISE:g} %, effort fluctuations included), so the MVC did "
            "not reach its plateau: the recording was cut short, or the contraction was too "
            "short for this muscle",
            row=torque.size - 1,
            column="torque_Nm",
        )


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
    if trial.protocol is Protocol.MVC:
        _check_plateau(trial, table)
    if start is not None and trial.hold_torque:
        # Before the hold is compared with hold_torque_Nm: a hold lost in noise would be
        # refused as another torque, for the wrong reason.
        column = "release_s" if trial.protocol is Protocol.QUICK_RELEASE else "onset_s"
        noise = _noise(trial.torque[t < start])  # the whole hold: a steadier estimate
        if noise > NOISE_LIMIT * trial.hold_torque:
            raise trial.error(
                f"the torque's noise in the hold before {column} is "
                f"{noise:.3g} N m per sample, {100 * noise / trial.hold_torque:.0f} % of its "
                f"hold (at most {100 * NOISE_LIMIT:g} %): the data points this trial gives "
                "would be its noise; is the torque signal this noisy, or its gain or filter "
                f"wrong? ({trial.path.name})",
                index=index,
                column="hold_torque_Nm",
            )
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
        onset = movement_onset(trial)
        moved_at = None if onset is None else onset.time
        tolerance = (
            ONSET_TOLERANCE_S + 2.0 * float(np.median(np.diff(t))) + (onset.spread if onset else 0)
        )
        if moved_at is not None and abs(moved_at - start) > tolerance:
            what = "step" if trial.protocol is Protocol.QUICK_RELEASE else "ramp"
            raise trial.error(
                f"{column} says {start:g} s, but the joint starts to move at {moved_at:.4g} s, "
                f"{abs(moved_at - start) * 1e3:.1f} ms {'later' if moved_at > start else 'earlier'}"
                f" (at most {tolerance * 1e3:.3g} ms apart): is {column} the time the {what} "
                f"starts in this file? ({trial.path.name})",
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
