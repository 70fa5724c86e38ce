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


@contextlib.contextmanager
def experiment_dir(root: Path, name: str):
    """Yields a scratch directory that becomes ``root/name`` only on success."""
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    final = root / name
    partial = root / f"{name}.partial"
    if partial.exists():
        shutil.rmtree(partial)
    partial.mkdir()
    try:
        yield partial
    except BaseException:
        shutil.rmtree(partial, ignore_errors=True)
        raise
    if final.exists():
        shutil.rmtree(final)
    os.replace(partial, final)


def write_experiment(root: Path, name: str, summary: dict, columns: dict | None = None,
                     figures=()) -> Path:
    """Writes ``root/name/{summary.json,timeseries.csv}`` and figures atomically.

    Args:
        figures: Callables ``f(directory) -> None`` that save figures into the directory.
    """
    with experiment_dir(root, name) as d:
        if columns is not None:
            write_csv(d / "timeseries.csv", columns)
        for fig in figures:
            fig(d)
        write_json(d / "summary.json", summary)
    return Path(root) / name
