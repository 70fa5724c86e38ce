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
  a half-swapped old folder) is removed or put back by the next run on OUT;
* only folders the tool wrote are replaced: OUT must be absent, empty, or hold a
  complete manifest listing every file in it; a folder with other files is refused
  unless ``force``, and then the results are added to it, replacing only files of the
  same names and never removing the others.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime
import fcntl
import hashlib
import importlib.metadata
import json
import math
import os
import shutil
import uuid
from pathlib import Path

import numpy as np

from forearm_sim.errors import OutputFolderError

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
    try:
        data = json.loads((Path(out) / MANIFEST).read_text())
    except (OSError, ValueError):
        return None
    if not (isinstance(data, dict) and data.get("complete") is True):
        return None
    if not isinstance(data.get("files"), dict):
        return None
    return data


def _ours(out: Path) -> bool:
    """True if ``out`` holds nothing but what its complete manifest lists."""
    manifest = read_manifest(out)
    if manifest is None:
        return False
    files = set(manifest["files"]) | {MANIFEST}
    dirs = {str(p) for f in files for p in Path(f).parents if str(p) != "."}
    for p in out.rglob("*"):
        rel = str(p.relative_to(out))
        if not (rel in dirs if p.is_dir() and not p.is_symlink() else rel in files):
            return False
    return True


@contextlib.contextmanager
def _lock(path: Path, out: Path):
    """Exclusive lock on ``path`` or an OutputFolderError naming ``out``."""
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise OutputFolderError(
                f"{out}: another forearm-sim run is writing to this folder (lock {path})"
            ) from None
        try:
            if os.stat(path).st_ino == os.fstat(fd).st_ino:
                break
        except FileNotFoundError:
            pass
        os.close(fd)  # its holder removed the file on finishing: lock the new one
    try:
        yield
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(path)  # while held, so no one locks the removed file
        os.close(fd)


def _tidy(parent: Path, name: str, out: Path) -> None:
    """Removes what killed runs on ``out`` left: scratch folders, and an old folder
    whose swap was cut short (put back if the new one never arrived)."""
    for old in sorted(parent.glob(f".{name}.old-*")):
        if not out.exists():
            os.rename(old, out)
        else:
            shutil.rmtree(old, ignore_errors=True)
    for tmp in parent.glob(f".{name}.tmp-*"):
        shutil.rmtree(tmp, ignore_errors=True)


def _merge(src: Path, dst: Path) -> None:
    """Moves ``src``'s files into ``dst``, replacing same-named files only."""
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
        OutputFolderError: ``out`` is in use, not a folder, or foreign (without force).
    """
    out = Path(os.path.realpath(out))  # a symlinked --out: swap its target, keep the link
    if any(s == out or s in out.parents for s in _active):
        out.mkdir(parents=True, exist_ok=True)
        yield out
        return
    if out.parent == out:
        raise OutputFolderError(f"{out}: refusing to write results into a filesystem root")
    parent, name = out.parent, out.name
    made = [p for p in (parent, *parent.parents) if not p.exists()]
    parent.mkdir(parents=True, exist_ok=True)
    try:
        with _lock(parent / f".{name}.lock", out):
            _tidy(parent, name, out)
            if out.exists() and not out.is_dir():
                raise OutputFolderError(f"{out}: exists and is not a folder")
            merge = out.exists() and any(out.iterdir()) and not _ours(out)
            if merge and not force:
                raise OutputFolderError(
                    f"{out}: folder holds files forearm-sim did not write (no complete "
                    f"{MANIFEST} lists them); choose a new or empty folder, or add --force "
                    "to write into it (files of other names are kept)"
                )
            run_id = f"{datetime.datetime.now():%Y%m%dT%H%M%S}-{uuid.uuid4().hex[:8]}"
            started = _now()
            scratch = parent / f".{name}.tmp-{run_id}"
            scratch.mkdir()
            _active.append(scratch)
            try:
                yield scratch
                _write_manifest(scratch, run_id, command, inputs, started)
            except BaseException:
                shutil.rmtree(scratch, ignore_errors=True)
                raise
            finally:
                _active.remove(scratch)
            if merge:
                (out / MANIFEST).unlink(missing_ok=True)  # ours, if any: now out of date
                _merge(scratch, out)
            elif out.exists():
                old = parent / f".{name}.old-{run_id}"
                os.rename(out, old)
                os.rename(scratch, out)
                shutil.rmtree(old)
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
