"""Writing experiment results: summary.json and timeseries.csv, never half-written.

Each experiment directory is first written as ``<name>.partial`` and renamed when
complete, so an interrupted or failed run leaves nothing that looks finished.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
from pathlib import Path

import numpy as np


def _jsonable(value):
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (np.floating, float)):
        v = float(value)
        if not math.isfinite(v):
            raise ValueError(f"refusing to write a non-finite value ({v!r}) to a summary")
        return v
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


RESULT_FILES = ("summary.json", "timeseries.csv", "run.rrd")
SCRATCH = ".partial"


@contextlib.contextmanager
def run_output(out: Path):
    """Yields a scratch directory inside ``out`` whose files move into ``out`` on success.

    Old result files in ``out`` are removed first; ``summary.json`` is moved last, so a
    run that fails or is interrupted leaves no summary, time series or recording behind.
    Other files in ``out`` are left alone.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    for name in RESULT_FILES:
        (out / name).unlink(missing_ok=True)
    scratch = out / SCRATCH
    if scratch.exists():
        shutil.rmtree(scratch)
    scratch.mkdir()
    try:
        yield scratch
    except BaseException:
        shutil.rmtree(scratch, ignore_errors=True)
        raise
    for f in sorted(scratch.iterdir(), key=lambda f: f.name == "summary.json"):
        os.replace(f, out / f.name)
    scratch.rmdir()


def write_experiment(
    out: Path, summary: dict, columns: dict | None = None, *, figures=(), rrd=None
) -> Path:
    """Writes ``out/{summary.json,timeseries.csv,run.rrd}`` and figures atomically.

    Args:
        figures: Callables ``f(directory) -> None`` that save figures into the directory.
        rrd: Callable ``f(path) -> None`` that writes the recording to ``path``.
    """
    with run_output(out) as d:
        if columns is not None:
            write_csv(d / "timeseries.csv", columns)
        if rrd is not None:
            rrd(d / "run.rrd")
        for fig in figures:
            fig(d)
        write_json(d / "summary.json", summary)
    return Path(out)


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
