"""Writing experiment results: summary.json, time series, figures, recordings, never
half-written. :func:`write_run` runs one experiment into its folder; every command uses it
or, for outputs of another shape, the folder context :func:`run_output` beneath it.

An output folder OUT is whole or untouched (:func:`run_output`):

* a run writes into its own scratch folder beside OUT (``.OUT.tmp-<run id>``), writes
  ``manifest.json`` last (run id, command, inputs' hashes, package version, every file
  written, ``"complete": true``) and then swaps the folder in by two renames: a reader
  sees the old complete folder or the new complete one (between the renames, for
  microseconds, neither);
* a second run on the same OUT while one runs is refused: a lock file ``.OUT.lock``
  beside OUT, held with ``flock`` (the kernel releases it if the process dies);
* a failed or interrupted run leaves OUT as it was; what a killed run left (its scratch,
  a half-swapped old folder) is removed or put back by the next run on OUT, which finds
  them in the killed run's journal (the lock file), never by their names alone;
* a run never replaces what it reads: OUT may neither hold one of the run's inputs nor
  lie inside one (a session folder), nor hold or lie inside the package itself
  (:func:`check_folder`, which every command runs before any work);
* only folders the tool wrote are replaced: OUT must be absent, empty, or hold a
  complete manifest listing every file in it with its SHA-256 unchanged; a folder with
  other files, or with a file changed since, is refused naming the file unless
  ``force``, and then the results are added to it, replacing only files of the same
  names and never removing the others; a same-named entry of another kind (a folder
  where the results have a file) refuses the run before any file is moved.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime
import errno
import fcntl
import hashlib
import importlib.metadata
import json
import math
import os
import re
import shutil
import stat
import uuid
from pathlib import Path

import numpy as np

from forearm_sim.errors import OutputFolderError
from forearm_sim.io import files

# A time (a key ending in _s) is written to 1 ns: no float noise like 1.4499999999998958.
TIME_DIGITS = 9


def _is_time(key: str) -> bool:
    """A key in seconds (``time_to_peak_s``), not a rate (``peak_velocity_rad_s``)."""
    return key.endswith("_s") and not key.endswith(("rad_s", "m_s", "deg_s", "per_s"))


def _jsonable(value, key: str = ""):
    if isinstance(value, dict):
        return {str(k): _jsonable(v, str(k)) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v, key) for v in value]
    if isinstance(value, (np.floating, float)):
        v = float(value)
        if not math.isfinite(v):
            raise ValueError(f"refusing to write a non-finite value ({v!r}) to a summary")
        return round(v, TIME_DIGITS) if _is_time(key) else v
    if isinstance(value, (np.integer,)):
        return int(value)
    return value


def write_json(path: Path, data: dict) -> None:
    Path(path).write_text(json.dumps(_jsonable(data), indent=2) + "\n")


def write_csv(path: Path, columns: dict[str, np.ndarray]) -> None:
    """CSV with one header row of names (units in the names) and one row per sample."""
    names = list(columns)
    data = np.column_stack([np.asarray(columns[n], dtype=float) for n in names])
    if not np.all(np.isfinite(data)):
        raise ValueError("refusing to write non-finite samples to a time series")
    np.savetxt(path, data, delimiter=",", header=",".join(names), comments="", fmt="%.10g")


MANIFEST = "manifest.json"
_active: list[Path] = []  # scratch folders of the top-level runs in progress here


def _version() -> str:
    try:
        return importlib.metadata.version("forearm-sim")
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def read_manifest(out: Path) -> dict | None:
    """``out``'s manifest if it is complete, else None (absent, partial or unreadable)."""
    try:  # a regular file within a limit: a FIFO or /dev/zero there is not a manifest
        data = json.loads(
            files.read_text(Path(out) / MANIFEST, limit=files.MAX_SMALL_BYTES, what="a manifest")
        )
    except (OSError, ValueError):  # InputFileError is a ValueError
        return None
    if not (isinstance(data, dict) and data.get("complete") is True):
        return None
    if not isinstance(data.get("files"), dict):
        return None
    return data


def _nonempty(folder: Path) -> bool:
    return folder.is_dir() and any(folder.iterdir())


def _foreign(out: Path) -> str | None:
    """Why ``out`` is not wholly the tool's (None if it is): a file its complete manifest
    does not list, or a listed file whose size or SHA-256 is no longer the manifest's."""
    manifest = read_manifest(out)
    if manifest is None:
        return f"no complete {MANIFEST} lists its files"
    files = set(manifest["files"]) | {MANIFEST}
    dirs = {str(p) for f in files for p in Path(f).parents if str(p) != "."}
    for p in sorted(out.rglob("*")):
        rel = str(p.relative_to(out))
        if not (rel in dirs if p.is_dir() and not p.is_symlink() else rel in files):
            return f"{rel} is not in its {MANIFEST}"
    for rel, entry in sorted(manifest["files"].items()):
        path = out / rel
        if not isinstance(entry, dict) or "sha256" not in entry:
            continue  # a manifest without hashes (hand-written): names only
        if not path.is_file() or path.is_symlink():
            return f"{rel}, listed in its {MANIFEST}, is missing"
        if path.stat().st_size != entry.get("bytes") or _sha256(path) != entry["sha256"]:
            return f"{rel} was changed since forearm-sim wrote it (its SHA-256 is not {MANIFEST}'s)"
    return None


@contextlib.contextmanager
def _lock(path: Path, out: Path):
    """Exclusive lock on ``path`` or an OutputFolderError naming ``out``; yields the open
    lock file's descriptor (the run's journal, :func:`_journal`).

    The lock file must be forearm-sim's own: a new file, or a journal a killed run left.
    A link (which would have the journal written into its target, an input perhaps), a
    file of other names (a hard link), a FIFO or device, or a file of other contents is
    refused, and left as it is."""
    while True:
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_NONBLOCK, 0o644)
        except OSError as exc:
            why = "a symbolic link" if exc.errno == errno.ELOOP else exc.strerror
            raise _not_a_lock(path, out, why) from None
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode) or st.st_nlink != 1:
            os.close(fd)
            kind = "a file of other names too" if stat.S_ISREG(st.st_mode) else "no file"
            raise _not_a_lock(path, out, kind)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise OutputFolderError(
                f"{out}: another forearm-sim run is writing to this folder (lock {path})"
            ) from None
        try:
            if os.stat(path, follow_symlinks=False).st_ino == st.st_ino:
                break
        except FileNotFoundError:
            pass
        os.close(fd)  # its holder removed the file on finishing: lock the new one
    try:
        _journal_entries(fd, path, out)  # refuses a file that is not a journal
    except BaseException:
        os.close(fd)
        raise
    try:
        yield fd
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(path)  # while held, so no one locks the removed file
        os.close(fd)


def _not_a_lock(path: Path, out: Path, why) -> OutputFolderError:
    return OutputFolderError(
        f"{out}: {path} is not forearm-sim's lock file ({why}); it is kept: move it away, "
        "or choose another output folder"
    )


MAX_JOURNAL_BYTES = 1 << 16  # a journal holds a few lines of folder names


def _journal_entries(fd: int, path: Path, out: Path) -> list[tuple[str, str]]:
    """The (kind, folder name) lines of the journal ``fd``, read from its start; an
    OutputFolderError if it holds anything else (it is not ours)."""
    os.lseek(fd, 0, os.SEEK_SET)
    text = os.read(fd, MAX_JOURNAL_BYTES + 1)
    if len(text) > MAX_JOURNAL_BYTES:
        raise _not_a_lock(path, out, f"over {MAX_JOURNAL_BYTES} bytes")
    entries = []
    for line in text.decode(errors="replace").splitlines():
        try:
            ((kind, name),) = json.loads(line).items()
        except (ValueError, AttributeError):
            raise _not_a_lock(path, out, "it holds other text") from None
        if kind not in ("scratch", "old") or not isinstance(name, str):
            raise _not_a_lock(path, out, "it holds other text")
        entries.append((kind, name))
    return entries


# The lock file is the run's journal: before it makes a folder beside OUT (its scratch,
# or the old OUT it swaps out) a run writes the folder's name there. A run that finishes,
# fails or is interrupted removes the lock file; one that is killed leaves it, and the next
# run on OUT tidies exactly the folders listed, never a folder it did not write that
# merely looks like one.
def _journal(fd: int, kind: str, name: str) -> None:
    os.write(fd, (json.dumps({kind: name}) + "\n").encode())
    os.fsync(fd)


def _tidy(fd: int, parent: Path, out: Path) -> None:
    """Removes what a killed run on ``out`` left (its journal, the lock file ``fd``): its
    scratch folder, and an old folder whose swap was cut short (put back if the new one
    never arrived). Then empties the journal."""
    entries = [
        (kind, parent / name)
        for kind, name in _journal_entries(fd, parent / f".{out.name}.lock", out)
        if name == Path(name).name and name.startswith(f".{out.name}.")
    ]
    for kind, folder in sorted(entries, key=lambda e: e[0] != "old"):
        if not folder.is_dir() or folder.is_symlink():
            continue
        if kind == "old" and not out.exists():
            os.rename(folder, out)
        else:
            shutil.rmtree(folder, ignore_errors=True)
    os.ftruncate(fd, 0)
    os.lseek(fd, 0, os.SEEK_SET)


def _clashes(src: Path, dst: Path) -> list[Path]:
    """Paths in ``dst`` that ``src``'s same-named entries cannot replace: a file where
    the results have a folder, or a folder (or a link) where they have a file."""
    out = []
    for f in src.iterdir():
        target = dst / f.name
        if not os.path.lexists(target):
            continue
        if f.is_dir():
            if target.is_symlink() or not target.is_dir():
                out.append(target)
            else:
                out += _clashes(f, target)
        elif target.is_dir() or target.is_symlink():
            out.append(target)
    return out


def _merge(src: Path, dst: Path) -> None:
    """Moves ``src``'s files into ``dst``, replacing same-named files only (the caller
    checked :func:`_clashes` first)."""
    dst.mkdir(exist_ok=True)
    for f in sorted(src.iterdir(), key=lambda f: f.name == MANIFEST):
        if f.is_dir() and (dst / f.name).is_dir():
            _merge(f, dst / f.name)
        else:
            os.replace(f, dst / f.name)
    src.rmdir()


def _write_manifest(scratch: Path, run_id: str, command, inputs, started: str) -> None:
    files = {
        str(p.relative_to(scratch)): {"bytes": p.stat().st_size, "sha256": _sha256(p)}
        for p in sorted(scratch.rglob("*"))
        if p.is_file()
    }
    sources = []
    for path in inputs:
        try:
            sources.append({"path": str(Path(path).absolute()), "sha256": _sha256(Path(path))})
        except OSError as exc:
            sources.append({"path": str(path), "sha256": None, "error": exc.strerror})
    manifest = {
        "tool": "forearm-sim",
        "version": _version(),
        "run_id": run_id,
        "command": list(command) if command is not None else None,
        "started_utc": started,
        "finished_utc": _now(),
        "inputs": sources,
        "files": files,
        "complete": True,
    }
    write_json(scratch / MANIFEST, manifest)


def _now() -> str:
    return datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")


def _mount_points() -> set[Path]:
    """Every mount point of this process's view (``/proc/self/mountinfo``), bind mounts
    too, which ``os.path.ismount`` misses (same device as their parent)."""
    try:
        with open("/proc/self/mountinfo", encoding="utf-8", errors="replace") as f:
            lines = f.read(1 << 22).splitlines()
    except OSError:
        return set()
    points = set()
    for line in lines:
        fields = line.split(" ")
        if len(fields) > 4:  # the 5th field, with spaces and such written as octal escapes
            points.add(Path(re.sub(r"\\([0-7]{3})", lambda m: chr(int(m[1], 8)), fields[4])))
    return points


def _identity(path) -> tuple[int, int] | None:
    """``path``'s (device, inode), following links; None if it does not exist."""
    try:
        st = os.stat(path)
    except (OSError, ValueError):
        return None
    return st.st_dev, st.st_ino


def _chain(path) -> list[tuple[int, int]]:
    """The identities of ``path`` and of every folder above it, as named and as resolved
    (those that exist)."""
    ids = []
    for q in (Path(os.path.abspath(path)), Path(os.path.realpath(path))):
        for r in (q, *q.parents):
            i = _identity(r)
            if i is not None:
                ids.append(i)
    return ids


def _package_folders() -> list[Path]:
    """The installed package's folders (its data, models and tasks): inputs of every run."""
    package = Path(__file__).resolve().parents[1]
    return [package, *(Path(os.path.realpath(package / n)) for n in ("models", "tasks"))]


def check_folder(out, inputs=()) -> Path:
    """``out``'s real path, if it can take a run's results; what a run checks before any
    work (:func:`run_output` checks again, holding the lock).

    Args:
        out: The output folder.
        inputs: Paths (files or folders) the run reads: ``out`` may neither hold one nor
            lie inside one, since the results replace the folder's contents.

    Raises:
        OutputFolderError: ``out`` is empty text, a loop of links, a filesystem root, a
            mount point (a bind mount too), under a file, holds an input or lies inside
            one (or inside forearm-sim's own package), naming it.
    """
    if not str(out):
        raise OutputFolderError("the output folder is empty text ('')")
    try:
        os.stat(out)
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise OutputFolderError(f"{out}: is a loop of symbolic links") from None
    given, out = Path(out), Path(os.path.realpath(out))  # a link: its target is swapped
    if out.parent == out:
        raise OutputFolderError(f"{out}: refusing to write results into a filesystem root")
    # By identity (device, inode), not by name: a second path to a folder (a bind mount,
    # a link, another spelling, a case-insensitive filesystem) is the same folder.
    out_id, around_out = _identity(out), set(_chain(given)) | set(_chain(out))
    for p in [*inputs, *_package_folders()]:
        p_id = _identity(p)
        if out_id is not None and out_id in _chain(p):
            raise OutputFolderError(
                f"{given}: {'is' if p_id == out_id else 'holds'} {p}, which this run reads; "
                "the results replace the folder's contents: choose an output folder apart "
                "from the inputs"
            )
        if p_id is not None and p_id in around_out:
            raise OutputFolderError(
                f"{given}: is inside {p}, which this run reads; choose an output folder "
                "apart from the inputs"
            )
        if p_id is not None and p_id == _identity(out.parent / f".{out.name}.lock"):
            raise OutputFolderError(
                f"{given}: its lock file {out.parent / f'.{out.name}.lock'} is {p}, which "
                "this run reads; move it away or choose another output folder"
            )
    if any(s == out or s in out.parents for s in _active):
        return out  # inside an enclosing run's scratch: that run swaps it in
    if os.path.ismount(out) or out in _mount_points():
        raise OutputFolderError(
            f"{out}: is a mount point, which cannot be swapped for the results; write into "
            "a folder inside it"
        )
    blocked = next((p for p in out.parents if p.exists() and not p.is_dir()), None)
    if blocked is not None:
        raise OutputFolderError(f"{out}: cannot be made, {blocked} is a file, not a folder")
    if out.exists() and not out.is_dir():
        raise OutputFolderError(f"{out}: exists and is not a folder")
    return out


@contextlib.contextmanager
def run_output(out: Path, *, command=None, inputs=(), force: bool = False):
    """Yields a scratch folder whose contents become ``out`` when the block completes
    (see the module docstring for the guarantees).

    Inside another run's scratch (``reproduce`` writing its experiments), it yields the
    sub-folder itself: the enclosing run swaps everything in at once.

    Args:
        command: The command line, for the manifest.
        inputs: Paths of the files the run read; their SHA-256 go into the manifest.
        force: Add the results to a folder holding files the tool did not write.

    Raises:
        OutputFolderError: ``out`` is in use, not a folder, foreign (without force), or
            holds one of ``inputs`` or lies inside one (:func:`check_folder`).
    """
    out = check_folder(out, inputs)
    if any(s == out or s in out.parents for s in _active):
        out.mkdir(parents=True, exist_ok=True)
        yield out
        return
    parent, name = out.parent, out.name
    made = [p for p in (parent, *parent.parents) if not p.exists()]
    parent.mkdir(parents=True, exist_ok=True)
    try:
        with _lock(parent / f".{name}.lock", out) as journal:
            _tidy(journal, parent, out)
            if out.exists() and not out.is_dir():
                raise OutputFolderError(f"{out}: exists and is not a folder")
            why = _foreign(out) if out.exists() and any(out.iterdir()) else None
            if why is not None and not force:
                raise OutputFolderError(
                    f"{out}: folder holds files forearm-sim did not write ({why}); they are "
                    "kept: choose a new or empty folder, or add --force to write into it "
                    "(files of other names are kept)"
                )
            run_id = f"{datetime.datetime.now():%Y%m%dT%H%M%S}-{uuid.uuid4().hex[:8]}"
            started = _now()
            scratch = parent / f".{name}.tmp-{run_id}"
            _journal(journal, "scratch", scratch.name)
            scratch.mkdir()
            _active.append(scratch)
            try:
                yield scratch
                _write_manifest(scratch, run_id, command, inputs, started)
                clashes = _clashes(scratch, out) if why is not None else []
                if clashes:
                    raise OutputFolderError(
                        f"{out}: cannot write the results, "
                        + ", ".join(str(c) for c in clashes)
                        + " would have to be replaced by an entry of another kind (a file by "
                        "a folder or a folder by a file); nothing was written: move "
                        + ("them" if len(clashes) > 1 else "it")
                        + " away or choose another folder"
                    )
                # OUT may have changed while the run ran (a run can take hours): what is
                # there now must still be wholly ours before it is swapped out and deleted.
                late = _foreign(out) if why is None and _nonempty(out) else None
                if late is not None:
                    raise OutputFolderError(
                        f"{out}: changed while the run ran ({late}); nothing was replaced, "
                        "your files are as they are: run again into a new or empty folder"
                    )
            except BaseException:
                shutil.rmtree(scratch, ignore_errors=True)
                raise
            finally:
                _active.remove(scratch)
            if why is not None:
                (out / MANIFEST).unlink(missing_ok=True)  # ours, if any: now out of date
                _merge(scratch, out)
            elif os.path.lexists(out):
                old = parent / f".{name}.old-{run_id}"
                _journal(journal, "old", old.name)
                os.rename(out, old)
                try:
                    os.rename(scratch, out)
                except BaseException:  # an interrupt between the renames: the old back
                    os.rename(old, out)
                    raise
                try:
                    shutil.rmtree(old)
                except BaseException:  # interrupted while deleting our old result
                    shutil.rmtree(old, ignore_errors=True)
                    raise
            else:
                os.rename(scratch, out)
    except BaseException:
        for p in made:  # folders this run created for nothing
            with contextlib.suppress(OSError):
                p.rmdir()
        raise


RECORDING = "run.rrd"
SUMMARY = "summary.json"


@dataclasses.dataclass(frozen=True)
class RunResult:
    """What :func:`write_run` writes of a run; experiments' results have these fields.

    Attributes:
        name: The run's name (the ``.sto`` header's first line).
        summary: The run's numbers, written as ``summary.json``.
        columns: Time series, name -> shape (n,), with ``time_s``; None writes none.
    """

    name: str
    summary: dict
    columns: dict | None = None


def write_run(
    out: Path,
    run,
    *,
    figures=(),
    record: bool = True,
    formats=("csv",),
    command=None,
    inputs=(),
    force: bool = False,
):
    """Runs one experiment into ``out``, whole or not at all (:func:`run_output`): its
    recording, time series, figures and summary.json.

    Args:
        run: ``run(rrd)`` -> a result with ``name``, ``summary`` and ``columns`` (see
            :class:`RunResult`); ``rrd`` is the recording's path in the scratch folder
            (``run.rrd``), or None without ``record``.
        figures: Callables ``f(directory, result)`` that save figures into the directory.
        formats: Time-series files to write: ``"csv"`` (timeseries.csv) and/or ``"sto"``.
        command, inputs, force: As for :func:`run_output`.

    Returns:
        The result of ``run``.
    """
    with run_output(out, command=command, inputs=inputs, force=force) as d:
        result = run(d / RECORDING if record else None)
        if result.columns is not None:
            write_series(d, result.columns, name=result.name, formats=formats)
        for fig in figures:
            fig(d, result)
        write_json(d / SUMMARY, result.summary)
    return result


def write_sto(path: Path, columns: dict[str, np.ndarray], *, name: str) -> None:
    """An OpenSim storage file (version 1) of a time series, for OpenSim's
    ``TimeSeriesTable`` / ``STOFileAdapter``.

    The ``time_s`` column becomes OpenSim's ``time`` column; the other labels keep their
    SI-unit names; angles stay in radians, so the header says ``inDegrees=no``.

    Args:
        path: File to write (``.sto``).
        columns: Series, each shape (n,), including ``time_s``.
        name: The header's first line (the run's name).
    """
    if "time_s" not in columns:
        raise ValueError("an .sto time series needs a time_s column")
    labels = [n for n in columns if n != "time_s"]
    data = np.column_stack(
        [np.asarray(columns["time_s"], dtype=float)]
        + [np.asarray(columns[n], dtype=float) for n in labels]
    )
    if not np.all(np.isfinite(data)):
        raise ValueError("refusing to write non-finite samples to a time series")
    header = [
        name.replace("\n", " "),
        "version=1",
        f"nRows={data.shape[0]}",
        f"nColumns={data.shape[1]}",
        "inDegrees=no",
        "endheader",
        "\t".join(["time", *labels]),
    ]
    body = "\n".join("\t".join(f"{v:.10g}" for v in row) for row in data)
    Path(path).write_text("\n".join(header) + "\n" + body + "\n")


def write_series(folder: Path, columns: dict[str, np.ndarray], *, name: str, formats=("csv",)):
    """``timeseries.csv`` and/or ``timeseries.sto`` (OpenSim) of one run into ``folder``."""
    if "csv" in formats:
        write_csv(Path(folder) / "timeseries.csv", columns)
    if "sto" in formats:
        write_sto(Path(folder) / "timeseries.sto", columns, name=name)
