"""Global sensitivity and parameter sweeps: SALib designs evaluated on Dask.

A sweep is described by a **spec** (a small TOML or JSON file; the built-in ones ship in
``forearm_sim/data/sweeps/``)::

    name = "isometric-fpl"
    experiment = "isometric"      # isometric | backhand | ishigami (SALib's test function)
    method = "sobol"              # sobol (first-order and total indices) | morris
    n = 256                       # SALib's N (Sobol: a power of two)
    seed = 1
    batch = 64                    # samples per Dask task
    outcomes = ["peak_force_N", "time_to_peak_s"]
    [options]                     # per experiment, e.g. group = "advanced" for backhand
    [parameters]                  # name = { pct = 20 } or { bounds = [low, high] } (SI)
    hill_b = { pct = 20 }

Sampling and estimation are SALib's (Saltelli/Sobol' sequences and Sobol indices without
second order; Morris trajectories with 4 levels), never written here. Samples are
evaluated in batches on a Dask cluster — a ``LocalCluster`` of worker processes, or a
running scheduler — and each finished batch is written at once to the sweep's store
(``DIR/store/*.parquet``, keyed by sample index, each file written under a temporary
name and renamed). A killed sweep, run again with the same spec and ``--out``, evaluates
only the missing samples; because every sample is deterministic and the estimators are
seeded, its indices are bitwise those of an uninterrupted run. A different spec refuses
to use an existing store. A batch whose worker dies is run again by Dask on another
worker; only that batch is lost.

Outcomes per experiment (:data:`OUTCOMES`): the isometric contraction is appendix A's
(:mod:`forearm_sim.experiments.sensitivity`), the backhand is a shipped stroke's dynamic
replay. Parameters are changed with :func:`forearm_sim.muscle.variation.with_changes`.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import hashlib
import json
import math
import os
import time
from collections.abc import Callable, Mapping
from importlib import resources
from pathlib import Path

import numpy as np

from forearm_sim import registry
from forearm_sim.errors import InputFileError
from forearm_sim.io import files
from forearm_sim.muscle import variation
from forearm_sim.muscle.parameters import ActivationPreset

METHODS = ("sobol", "morris")
MAX_N = 2**16  # SALib's N; a Sobol design has N (D + 2) samples
DEFAULT_MUSCLE = {"isometric": "fpl", "backhand": "ecrb"}
EXPERIMENTS = ("isometric", "backhand", "ishigami")
OUTCOMES = {
    "isometric": (
        "peak_force_N",
        "peak_force_rel",
        "time_to_peak_s",
        "time_to_99pct_peak_s",
        "rise_time_10_90_s",
    ),
    "backhand": (
        "peak_force_N",
        "peak_force_time_rel_impact_s",
        "max_tendon_stress_MPa",
    ),
    "ishigami": ("y",),
}
# Outcome -> (what it is, its unit), for figures and reports.
OUTCOME_LABELS = {
    "peak_force_N": ("peak force", "N"),
    "peak_force_rel": ("peak force over Po", "1"),
    "time_to_peak_s": ("time to peak force", "s"),
    "time_to_99pct_peak_s": ("time to 99 % of peak force", "s"),
    "rise_time_10_90_s": ("10-90 % rise time", "s"),
    "peak_force_time_rel_impact_s": ("time of peak force after impact", "s"),
    "max_tendon_stress_MPa": ("peak tendon stress", "MPa"),
    "y": ("Ishigami function", "1"),
}
WIDE_INTERVAL = 0.1  # a Sobol 95 % half-width above this cannot rank indices (report warns)
ISHIGAMI_PARAMETERS = ("x1", "x2", "x3")
SOBOL_COLUMNS = ("outcome", "parameter", "S1", "S1_conf", "ST", "ST_conf")
MORRIS_COLUMNS = ("outcome", "parameter", "mu_star", "mu_star_conf", "sigma")
MORRIS_LEVELS = 4
BUILTIN = ("isometric-fpl", "backhand-ecrb")


class SpecError(ValueError):
    """A sweep spec that cannot be run; the message names the file and the field."""


@dataclasses.dataclass(frozen=True)
class Spec:
    """A validated sweep spec (see the module docstring).

    Attributes:
        name: Spec name.
        experiment: One of :data:`EXPERIMENTS`.
        method: ``"sobol"`` or ``"morris"``.
        n: SALib's N.
        seed: Seed of the sampler and of the estimators' bootstrap.
        batch: Samples per Dask task.
        outcomes: Outcome names of the experiment.
        parameters: Names, in order.
        bounds: (low, high) per parameter, SI units.
        options: Experiment options (muscle, group).
        source: Where the spec came from.
    """

    name: str
    experiment: str
    method: str
    n: int
    seed: int
    batch: int
    outcomes: tuple[str, ...]
    parameters: tuple[str, ...]
    bounds: tuple[tuple[float, float], ...]
    options: Mapping[str, str]
    source: str = ""

    def problem(self) -> dict:
        """The SALib problem dict."""
        return {
            "num_vars": len(self.parameters),
            "names": list(self.parameters),
            "bounds": [list(b) for b in self.bounds],
        }

    @property
    def muscle(self) -> str | None:
        """The muscle the experiment varies (``None`` for the test function)."""
        return self.options.get("muscle", DEFAULT_MUSCLE.get(self.experiment))

    def canonical(self) -> dict:
        """Everything in the spec that determines the samples and results (not the source)."""
        d = dataclasses.asdict(self)
        d.pop("source")
        d["options"] = dict(sorted(self.options.items()))
        return d

    def fingerprint(self) -> str:
        """The spec, the package version and the base muscle's packed parameters: results
        of another model (an upgrade, a new reconstruction) never mix into a store."""
        from forearm_sim import __version__

        model = ""
        if self.muscle is not None:
            packed = _base_muscle(self.experiment, self.muscle).packed
            model = hashlib.sha256(packed.tobytes()).hexdigest()
        text = json.dumps(
            {"spec": self.canonical(), "version": __version__, "model": model}, sort_keys=True
        )
        return hashlib.sha256(text.encode()).hexdigest()


# --- Specs ------------------------------------------------------------------------------


def load_spec(spec: str | Path) -> Spec:
    """A spec from a file (``.toml`` or ``.json``) or a built-in name (:data:`BUILTIN`)."""
    text_path = Path(str(spec))
    if str(spec) in BUILTIN and not text_path.exists():
        res = resources.files("forearm_sim.data") / "sweeps" / f"{spec}.toml"
        return parse_spec(res.read_text(), source=f"built-in {spec}", fmt="toml")
    if not os.path.lexists(text_path):
        raise SpecError(f"{spec}: no such spec file and not a built-in spec ({', '.join(BUILTIN)})")
    fmt = "json" if text_path.suffix.lower() == ".json" else "toml"
    try:  # a regular file of at most MAX_SMALL_BYTES (a FIFO or /dev/zero refused)
        text = files.read_text(text_path, limit=files.MAX_SMALL_BYTES, what="a sweep spec")
    except InputFileError as exc:
        raise SpecError(str(exc)) from None
    return parse_spec(text, source=str(text_path), fmt=fmt)


def parse_spec(text: str, *, source: str, fmt: str = "toml") -> Spec:
    """Validates a spec's text; every error names ``source`` and the field."""
    try:
        if fmt == "json":
            raw = json.loads(text)
        else:
            try:
                import tomllib
            except ModuleNotFoundError:  # Python 3.10
                import tomli as tomllib

            raw = tomllib.loads(text)
    except Exception as exc:  # tomllib.TOMLDecodeError / json.JSONDecodeError
        raise SpecError(f"{source}: not valid {fmt.upper()}: {exc}") from None
    if not isinstance(raw, dict):
        raise SpecError(f"{source}: a spec is a table of fields")

    def err(field, what):
        return SpecError(f"{source}: field {field!r}: {what}")

    known = {"name", "description", "experiment", "method", "n", "seed", "batch", "outcomes",
             "options", "parameters"}  # fmt: skip
    for key in raw:
        if key not in known:
            raise err(key, f"unknown field; known: {', '.join(sorted(known))}")
    for key in ("experiment", "method", "n", "parameters", "outcomes"):
        if key not in raw:
            raise err(key, "missing")
    experiment = raw["experiment"]
    if experiment not in EXPERIMENTS:
        raise err("experiment", f"must be one of {', '.join(EXPERIMENTS)}, got {experiment!r}")
    method = raw["method"]
    if method not in METHODS:
        raise err("method", f"must be one of {', '.join(METHODS)}, got {method!r}")
    n = raw["n"]
    if not (isinstance(n, int) and not isinstance(n, bool) and 2 <= n <= MAX_N):
        raise err("n", f"must be a whole number in 2..{MAX_N}, got {n!r}")
    if method == "sobol" and n & (n - 1):
        raise err("n", f"Sobol sampling needs a power of two, got {n} (try {1 << n.bit_length()})")
    seed = raw.get("seed", 0)
    if not (isinstance(seed, int) and not isinstance(seed, bool) and 0 <= seed < 2**32):
        raise err("seed", f"must be a whole number in 0..2**32-1, got {seed!r}")
    batch = raw.get("batch", 64)
    if not (isinstance(batch, int) and not isinstance(batch, bool) and 1 <= batch <= 100_000):
        raise err("batch", f"must be a whole number in 1..100000, got {batch!r}")
    outcomes = raw["outcomes"]
    if not (isinstance(outcomes, list) and outcomes and all(isinstance(o, str) for o in outcomes)):
        raise err("outcomes", "must be a non-empty list of outcome names")
    for o in outcomes:
        if o not in OUTCOMES[experiment]:
            raise err(
                "outcomes",
                f"unknown outcome {o!r} of {experiment}; choose from "
                f"{', '.join(OUTCOMES[experiment])}",
            )
    if len(set(outcomes)) != len(outcomes):
        raise err("outcomes", "lists an outcome twice")
    options = raw.get("options", {})
    if not isinstance(options, dict):
        raise err("options", "must be a table")
    allowed = {"isometric": {"muscle"}, "backhand": {"group"}, "ishigami": set()}[experiment]
    for key in options:
        if key not in allowed:
            raise err(f"options.{key}", f"not an option of {experiment} ({sorted(allowed)})")
    muscle_name = options.get("muscle", DEFAULT_MUSCLE.get(experiment))
    if experiment == "isometric" and muscle_name not in registry.names():
        known = " or ".join(registry.names())
        raise err("options.muscle", f"must be {known}, got {muscle_name!r}")
    if experiment == "backhand" and options.get("group", "advanced") not in ("novice", "advanced"):
        raise err("options.group", f"must be novice or advanced, got {options['group']!r}")
    params = raw["parameters"]
    if not (isinstance(params, dict) and params):
        raise err(
            "parameters", "must be a non-empty table of name = { pct = P } or { bounds = [lo, hi] }"
        )
    base = None if experiment == "ishigami" else _base_muscle(experiment, muscle_name)
    names, bounds = [], []
    for name, rng in params.items():
        field = f"parameters.{name}"
        valid = ISHIGAMI_PARAMETERS if experiment == "ishigami" else variation.PARAMETERS
        if name not in valid:
            raise err(field, f"unknown parameter; choose from {', '.join(valid)}")
        if not isinstance(rng, dict) or set(rng) not in ({"pct"}, {"bounds"}):
            raise err(field, "must be { pct = P } or { bounds = [low, high] }")
        if "pct" in rng:
            pct = rng["pct"]
            if not (_is_number(pct) and 0 < pct < 100):
                raise err(field, f"pct must be in (0, 100), got {pct!r}")
            if base is None:
                raise err(field, "the test function takes bounds, not pct")
            v = variation.base_value(base, name)
            lo, hi = v * (1 - pct / 100), v * (1 + pct / 100)
        else:
            b = rng["bounds"]
            if not (isinstance(b, list) and len(b) == 2 and all(_is_number(x) for x in b)):
                raise err(field, f"bounds must be two finite numbers, got {b!r}")
            lo, hi = float(b[0]), float(b[1])
        if not lo < hi:
            raise err(field, f"empty range: low {lo!r} must be below high {hi!r}")
        if base is not None:
            for end in (lo, hi):  # the muscle must be buildable at both ends
                try:
                    variation.with_changes(base, {name: end})
                except ValueError as exc:
                    raise err(field, f"range end {end!r} is impossible: {exc}") from None
        names.append(name)
        bounds.append((float(lo), float(hi)))
    if len(names) < 2:
        raise err(
            "parameters",
            f"a sensitivity analysis needs at least 2 parameters (SALib's estimators rank "
            f"one against the others), got {len(names)}",
        )
    return Spec(
        name=str(raw.get("name", Path(source).stem)),
        experiment=experiment,
        method=method,
        n=n,
        seed=seed,
        batch=batch,
        outcomes=tuple(outcomes),
        parameters=tuple(names),
        bounds=tuple(bounds),
        options={k: str(v) for k, v in options.items()},
        source=source,
    )


def override_n(spec: Spec, n: int) -> str:
    """The spec as JSON text with another N (validated again by :func:`parse_spec`)."""
    raw = {
        "name": spec.name,
        "experiment": spec.experiment,
        "method": spec.method,
        "n": n,
        "seed": spec.seed,
        "batch": spec.batch,
        "outcomes": list(spec.outcomes),
        "options": dict(spec.options),
        "parameters": {p: {"bounds": list(b)} for p, b in zip(spec.parameters, spec.bounds)},
    }
    return json.dumps(raw)


def _is_number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def samples(spec: Spec) -> np.ndarray:
    """The SALib design, shape (n_samples, n_parameters), SI units."""
    if spec.method == "sobol":
        from SALib.sample import sobol

        return sobol.sample(spec.problem(), spec.n, calc_second_order=False, seed=spec.seed)
    from SALib.sample import morris

    return morris.sample(spec.problem(), spec.n, num_levels=MORRIS_LEVELS, seed=spec.seed)


# --- Evaluation (runs on the workers) ------------------------------------------------------


@functools.lru_cache(maxsize=4)
def _base_muscle(experiment: str, muscle: str):
    # Both experiments vary the muscle with the methods activation (the backhand
    # replay's, and the sensitivity study's base muscle).
    return registry.muscle(muscle).musculotendon(ActivationPreset.METHODS)


@functools.lru_cache(maxsize=4)
def _prepared_stroke(group: str):
    """The stroke's dynamic kinematics, computed once per worker process."""
    from forearm_sim.experiments import backhand

    return backhand.prepare(backhand.builtin_stroke(group), [backhand.Variant.DYNAMIC])


def _outcomes_isometric(spec: Spec, muscle) -> dict[str, float]:
    from forearm_sim.experiments import sensitivity
    from forearm_sim.experiments.muscle import isometric_contraction

    t, u = sensitivity.base_stimulation()
    s = isometric_contraction(t, u, muscle=muscle).summary()
    return {
        "peak_force_N": s["peak_force_N"],
        "peak_force_rel": s["peak_force_N"]
        / _base_muscle("isometric", spec.muscle).params.max_isometric_force,
        **{k: s[k] for k in ("time_to_peak_s", "time_to_99pct_peak_s", "rise_time_10_90_s")},
    }


def _outcomes_backhand(spec: Spec, muscle) -> dict[str, float]:
    from forearm_sim.experiments import backhand

    replays = backhand.replay_prepared(
        _prepared_stroke(spec.options.get("group", "advanced")), muscle
    )
    return replays[backhand.Variant.DYNAMIC].summary()


def ishigami(x: np.ndarray, a: float = 7.0, b: float = 0.1) -> np.ndarray:
    """Ishigami & Homma (1990) test function, shape (n, 3) -> (n,)."""
    return np.sin(x[:, 0]) + a * np.sin(x[:, 1]) ** 2 + b * x[:, 2] ** 4 * np.sin(x[:, 0])


def _sample_text(spec: Spec, row) -> str:
    return ", ".join(f"{p} = {v:.6g}" for p, v in zip(spec.parameters, row))


def _check_finite(spec: Spec, start: int, x: np.ndarray, y: np.ndarray, *, where: str) -> None:
    """A ValueError naming the first sample whose outcomes are not finite numbers."""
    bad = np.flatnonzero(~np.all(np.isfinite(y), axis=1))
    if bad.size:
        i = int(bad[0])
        values = ", ".join(f"{o} = {v!r}" for o, v in zip(spec.outcomes, y[i]))
        raise ValueError(
            f"{where}: sample {start + i} ({_sample_text(spec, x[i])}) gave {values}; "
            f"{bad.size} of samples {start}..{start + len(y) - 1} are not finite: narrow the "
            "parameter ranges"
        )


def evaluate_batch(spec_json: str, start: int, x: np.ndarray) -> tuple[int, np.ndarray]:
    """Evaluates samples ``start .. start + len(x)``; returns (start, Y of shape (m, k)).

    Runs on a Dask worker; takes the spec as JSON so that it pickles the same everywhere.
    """
    spec = Spec(**{**json.loads(spec_json), "source": "worker"})
    spec = dataclasses.replace(spec, bounds=tuple(map(tuple, spec.bounds)))
    if spec.experiment == "ishigami":
        return start, ishigami(np.asarray(x))[:, None]
    base = _base_muscle(spec.experiment, spec.muscle)
    run = _outcomes_isometric if spec.experiment == "isometric" else _outcomes_backhand
    y = np.empty((len(x), len(spec.outcomes)))
    for i, row in enumerate(np.asarray(x)):
        try:
            muscle = variation.with_changes(base, dict(zip(spec.parameters, map(float, row))))
            out = run(spec, muscle)
        except (ValueError, ArithmeticError) as exc:  # e.g. no equilibrium at a range's end
            raise ValueError(
                f"sample {start + i} ({_sample_text(spec, row)}) failed: {exc}; narrow the "
                "parameter ranges"
            ) from None
        y[i] = [out[o] for o in spec.outcomes]
    return start, y


# --- The store ------------------------------------------------------------------------------


class Store:
    """Finished batches of one sweep: ``DIR/store/b<start>-<stop>.parquet`` + ``spec.json``.

    One runner at a time: the store is locked (``store/.lock``, an exclusive ``flock``)
    while it is open; a second sweep on the same directory is refused.
    """

    def __init__(self, out: Path, spec: Spec):
        import fcntl

        self.dir = Path(out) / "store"
        self.spec = spec
        # What this store makes, so that a run that ends before its first batch can take
        # exactly that away again (discard_unused), and nothing else.
        self._made_dirs = [p for p in (self.dir, *self.dir.parents) if not p.exists()]
        self.dir.mkdir(parents=True, exist_ok=True)
        self._made_files = [f for f in (self.dir / ".lock",) if not f.exists()]
        lock = self.dir / ".lock"
        if os.path.lexists(lock) and not (lock.is_file() and not lock.is_symlink()):
            raise SpecError(f"{lock}: is not a sweep's lock file (not a plain file); move it away")
        self._lock = open(lock, "a")  # held until close()
        try:
            fcntl.flock(self._lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            self._lock.close()
            raise SpecError(
                f"{self.dir} is in use by another sweep; wait for it or use another --out"
            ) from None
        marker = self.dir / "spec.json"
        if marker.exists():
            try:
                old = json.loads(
                    files.read_text(marker, limit=files.MAX_SMALL_BYTES, what="a sweep's spec.json")
                )
                if not isinstance(old, dict):
                    raise ValueError("not a JSON object")
            except (ValueError, OSError) as exc:
                self._lock.close()
                raise SpecError(
                    f"{marker}: unreadable ({exc}); it names the spec of the results in "
                    f"{self.dir}: remove the folder (or choose another --out) to start again"
                ) from None
            if old.get("fingerprint") != spec.fingerprint():
                differ = sorted(
                    k
                    for k, v in spec.canonical().items()
                    if old.get("spec", {}).get(k) != _plain(v)
                )
                raise SpecError(
                    f"{self.dir} holds results of a different sweep spec (fields that differ: "
                    f"{', '.join(differ) or 'unknown'}); use another --out or remove it"
                )
        else:
            tmp = marker.with_suffix(".tmp")
            tmp.write_text(
                json.dumps({"fingerprint": spec.fingerprint(), "spec": _plain(spec.canonical())})
            )
            os.replace(tmp, marker)
            self._made_files.append(marker)
        for leftover in self.dir.glob("*.tmp"):
            leftover.unlink()  # a batch being written when the last run was killed

    def done(self, n: int) -> dict[int, np.ndarray]:
        """Finished batches of a sweep of ``n`` samples: start -> Y. A batch must be one
        the sweep makes (a start at a multiple of the spec's batch, its length)."""
        import pyarrow.parquet as pq

        out = {}
        columns = ["index", *self.spec.outcomes]
        for f in sorted(self.dir.glob("b*.parquet")):

            def bad(what, f=f):
                return SpecError(
                    f"{f}: {what}; the store holds only files the sweep wrote: remove this "
                    "one to compute its samples again"
                )

            try:
                start, stop = (int(t) for t in f.stem[1:].split("-"))
                table = pq.read_table(f)
            except Exception as exc:  # a name or a file not the sweep's (pyarrow's errors)
                raise bad(f"not a batch of this sweep ({exc})") from None
            if table.column_names != columns:
                raise bad(f"columns {table.column_names}, expected {columns}")
            index = table.column("index").to_numpy()
            if not np.array_equal(index, np.arange(start, stop)):
                raise bad(f"rows are not samples {start}..{stop - 1}")
            if start % self.spec.batch or stop - start != min(self.spec.batch, n - start):
                raise bad(
                    f"samples {start}..{stop - 1} are not a batch of this sweep (batches of "
                    f"{self.spec.batch} of {n} samples)"
                )
            y = np.column_stack([table.column(o).to_numpy() for o in self.spec.outcomes])
            if not np.all(np.isfinite(y)):
                raise bad("holds outcomes that are not finite numbers")
            out[start] = y
        return out

    def write(self, start: int, y: np.ndarray) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq

        cols = {"index": np.arange(start, start + len(y), dtype=np.int64)}
        cols.update({o: y[:, j] for j, o in enumerate(self.spec.outcomes)})
        path = self.dir / f"b{start:09d}-{start + len(y):09d}.parquet"
        tmp = path.with_suffix(".tmp")  # the lock makes this name ours alone
        pq.write_table(pa.table(cols), tmp)
        os.replace(tmp, path)

    def discard_unused(self) -> None:
        """Removes what this store made (its spec.json and lock, new folders: only if
        empty), unless a batch is in it; called, holding the lock, when a run ends first."""
        if any(self.dir.glob("b*.parquet")):
            return
        for f in self._made_files:
            f.unlink(missing_ok=True)
        for d in self._made_dirs:  # deepest first; rmdir leaves a folder with anything in it
            with contextlib.suppress(OSError):
                d.rmdir()

    def close(self) -> None:
        self._lock.close()


def _plain(value):
    return json.loads(json.dumps(value))


# --- Running --------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class SweepResult:
    """A finished sweep.

    Attributes:
        spec: The spec.
        x: Samples, shape (n_samples, n_parameters).
        y: Outcomes, shape (n_samples, n_outcomes).
        indices: One dict per outcome x parameter, keys :data:`SOBOL_COLUMNS` or
            :data:`MORRIS_COLUMNS`.
        evaluated: Samples evaluated by this run (the rest came from the store).
        wall_time_s: Wall time of this run.
    """

    spec: Spec
    x: np.ndarray
    y: np.ndarray
    indices: list[dict]
    evaluated: int
    wall_time_s: float

    def summary(self) -> dict:
        return {
            "experiment": "sweep",
            "spec": self.spec.name,
            "spec_source": self.spec.source,
            "method": self.spec.method,
            "n": self.spec.n,
            "samples": int(len(self.x)),
            "evaluated_this_run": self.evaluated,
            "batch": self.spec.batch,
            "seed": self.spec.seed,
            "parameters": {p: list(b) for p, b in zip(self.spec.parameters, self.spec.bounds)},
            "outcomes": list(self.spec.outcomes),
            "wall_time_s": self.wall_time_s,
        }


def analyse(spec: Spec, x: np.ndarray, y: np.ndarray) -> list[dict]:
    """SALib's estimators for every outcome; rows keyed as :data:`SOBOL_COLUMNS` or
    :data:`MORRIS_COLUMNS`."""
    rows = []
    for j, outcome in enumerate(spec.outcomes):
        yj = np.ascontiguousarray(y[:, j])
        if spec.method == "sobol":
            from SALib.analyze import sobol

            r = sobol.analyze(spec.problem(), yj, calc_second_order=False, seed=spec.seed)
            keys = ("S1", "S1_conf", "ST", "ST_conf")
        else:
            from SALib.analyze import morris

            r = morris.analyze(spec.problem(), x, yj, num_levels=MORRIS_LEVELS, seed=spec.seed)
            keys = ("mu_star", "mu_star_conf", "sigma")
        for i, name in enumerate(spec.parameters):
            rows.append({"outcome": outcome, "parameter": name,
                         **{k: float(r[k][i]) for k in keys}})  # fmt: skip
    return rows


SCHEDULER_TIMEOUT_S = 10.0  # a Dask scheduler greets a new connection at once
DASK_SCHEMES = ("tcp", "tls", "ucx", "ws", "wss")  # distributed.comm's, less in-process


def check_scheduler(address: str, timeout: float | None = None) -> None:
    """A ValueError unless a Dask scheduler answers at ``address`` (``tcp://HOST:PORT``).

    Dask's client waits on a peer that accepts but never answers, and reads an HTTP
    server's reply as a frame length (EiB allocations); a scheduler, though, sends its
    handshake as soon as a connection opens: eight bytes of message length, eight of the
    frame count, the frames' lengths, then the frames. This reads that much within
    ``timeout`` and checks that the numbers are sane.
    """
    import socket
    import struct
    from urllib.parse import urlsplit

    timeout = SCHEDULER_TIMEOUT_S if timeout is None else timeout

    if "://" not in address:
        address = f"tcp://{address}"  # Dask's default protocol
    parts = urlsplit(address)
    if parts.scheme not in DASK_SCHEMES:  # Dask's own message names none of this
        hint = " (a dashboard's; a scheduler listens on tcp://, port 8786)"
        raise ValueError(
            f"--scheduler {address}: {parts.scheme}:// is no Dask scheduler's scheme"
            f"{hint if parts.scheme in ('http', 'https') else ''}; give HOST:PORT, "
            "tcp://HOST:PORT or tls://HOST:PORT (or ucx://, ws://, wss://)"
        )
    if parts.scheme != "tcp":
        return  # tls://, ucx:// ...: Dask's own client connects, with its timeout
    try:
        host, port = parts.hostname, parts.port
    except ValueError as exc:  # a port that is no number
        raise ValueError(f"--scheduler {address}: {exc}") from None
    if not host or port is None or parts.path not in ("", "/"):
        raise ValueError(f"--scheduler {address}: give the scheduler's address as tcp://HOST:PORT")
    try:
        with socket.create_connection((host, port), timeout=timeout) as sock:
            sock.settimeout(timeout)
            head = b""
            while len(head) < 16:
                chunk = sock.recv(16 - len(head))
                if not chunk:
                    break
                head += chunk
    except TimeoutError:
        raise ValueError(
            f"--scheduler {address}: no Dask scheduler answered within {timeout:g} s (the port "
            "accepts connections but sends nothing; a scheduler greets at once)"
        ) from None
    except OSError as exc:
        raise ValueError(f"--scheduler {address}: cannot connect: {exc.strerror or exc}") from None
    if len(head) < 16:
        raise ValueError(
            f"--scheduler {address}: the peer closed the connection; not a Dask scheduler"
        )
    length, frames = struct.unpack("<QQ", head)
    if not (0 < frames <= 64 and 8 * (frames + 1) <= length <= 1 << 20):
        raise ValueError(
            f"--scheduler {address}: the peer does not speak Dask's protocol (it sent "
            f"{head[:16]!r})"
        )


def run(
    spec: Spec,
    out: Path,
    *,
    workers: int = 2,
    scheduler: str | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> SweepResult:
    """Evaluates a spec's missing samples on Dask and analyses all of them.

    Args:
        spec: The sweep.
        out: Sweep directory (its ``store/`` keeps finished batches across runs).
        workers: Worker processes of the local cluster (ignored with ``scheduler``).
        scheduler: Address of a running Dask scheduler, e.g. ``tcp://127.0.0.1:8786``.
        progress: Called with (samples done, total) as batches finish.
    """

    start_time = time.perf_counter()
    if scheduler is None and not (isinstance(workers, int) and workers >= 1):
        raise ValueError(f"workers must be a whole number >= 1, got {workers!r}")
    if scheduler is not None:
        check_scheduler(scheduler)  # before the store is made
    x = samples(spec)
    store = Store(out, spec)
    try:
        return _run(spec, store, x, workers, scheduler, progress, start_time)
    except BaseException:
        store.discard_unused()
        # Closing the cluster after a stop (SIGTERM, Ctrl-C, a refused batch) can make
        # distributed log its closed comms as CommClosedError tracebacks; the stop's own
        # message is the one to read.
        import logging

        logging.getLogger("distributed").setLevel(logging.CRITICAL)
        raise
    finally:
        store.close()


STALL_PROBE_S = 30.0  # no batch for this long: is the scheduler still there?


def _watched(completed, scheduler):
    """The results of the futures of ``completed`` (a dask ``as_completed``) as they
    finish. While none has come for :data:`STALL_PROBE_S` (finished and fetched: a
    result lives on a worker and comes through the scheduler), the scheduler at
    ``scheduler`` (None: our own local cluster) is probed with :func:`check_scheduler`;
    two probes in a row unanswered end the sweep, naming it. A scheduler that stops
    answering mid-sweep (a stopped or wedged process keeps its connections open, and
    Dask waits on them for ever) is refused instead of hanging the sweep."""
    import queue
    import threading

    if scheduler is None:
        for future in completed:
            yield future.result()
        return
    finished: queue.Queue = queue.Queue()
    stop = threading.Event()

    def pump():
        try:
            for future in completed:
                while True:
                    try:
                        finished.put((future.result(timeout=1.0), None))
                        break
                    except TimeoutError:
                        if stop.is_set():
                            return
                    except Exception as exc:  # the batch's own failure, raised below
                        finished.put((None, exc))
                        return
        finally:
            finished.put(None)

    threading.Thread(target=pump, daemon=True).start()
    failed = 0
    try:
        while True:
            try:
                item = finished.get(timeout=STALL_PROBE_S)
            except queue.Empty:
                try:
                    check_scheduler(scheduler)
                    failed = 0
                except ValueError as exc:
                    failed += 1  # two in a row: not an event loop blocked for a moment
                    if failed < 2:
                        continue
                    raise ConnectionError(
                        f"--scheduler {scheduler}: the Dask scheduler stopped answering "
                        f"mid-sweep (no batch came for {2 * STALL_PROBE_S:g} s, two probes "
                        f"unanswered): {exc}"
                    ) from None
                continue
            failed = 0
            if item is None:
                return
            result, error = item
            if error is not None:
                raise error
            yield result
    finally:
        stop.set()  # the pump thread ends within a second
        completed.clear()


def _quiet_resource_tracker() -> None:
    """Starts multiprocessing's resource tracker (if not yet running) without its warning
    of leaked semaphores. The local cluster's queues are named semaphores that only this
    process unlinks; after a SIGKILL of it the tracker, orphaned but writing to our
    stderr, unlinks them as it should and warned about 12 of them on the terminal. It
    takes its warning filters from the interpreter flags of its command line."""
    import sys
    from multiprocessing import resource_tracker

    option = "ignore::UserWarning:multiprocessing.resource_tracker"
    sys.warnoptions.append(option)
    try:
        resource_tracker.ensure_running()
    finally:
        sys.warnoptions.remove(option)


def _restore_environment(environ: dict) -> None:
    """Puts this process's environment back as it was before a local cluster started.
    Dask's nanny sets its workers' variables in the parent's own environment and leaves
    them (MALLOC_TRIM_THRESHOLD_, OMP/MKL/OPENBLAS_NUM_THREADS=1, PYTHONHASHSEED,
    __DASK_PARENT_PID): every later subprocess of a notebook or test session that ran a
    sweep inherited them (one thread for BLAS, a fixed hash seed, malloc trimming)."""
    for key in set(os.environ) - set(environ):
        del os.environ[key]
    os.environ.update(environ)


def _run(spec, store, x, workers, scheduler, progress, start_time) -> SweepResult:
    from dask.distributed import Client, LocalCluster, as_completed

    done = store.done(len(x))
    starts = range(0, len(x), spec.batch)
    todo = [s for s in starts if s not in done]
    total, finished = len(x), sum(len(y) for y in done.values())
    if progress is not None:
        progress(finished, total)
    spec_json = json.dumps(spec.canonical())
    evaluated = 0
    if todo:
        cluster = None
        environ = dict(os.environ)  # restored below: see _restore_environment
        if scheduler is None:
            _quiet_resource_tracker()
            cluster = LocalCluster(
                n_workers=workers,
                threads_per_worker=1,
                processes=True,
                dashboard_address=None,
                # Its HTTP server (health, metrics) is started even so, on 8787, with a
                # warning on our stderr where another cluster holds that port.
                scheduler_kwargs={"dashboard_address": ":0"},
                # CRITICAL only: a worker's heartbeat to a scheduler that a SIGTERM has
                # just closed logs an ERROR with a traceback (seen at load 3); a sample's
                # own failure reaches the sweep through its future, not through the log.
                silence_logs=50,
            )
        client = Client(cluster if cluster is not None else scheduler, timeout="20s")
        try:
            try:
                client.wait_for_workers(1, timeout=60)
            except TimeoutError:
                raise TimeoutError(
                    f"--scheduler {scheduler}: no Dask worker joined within 60 s"
                ) from None
            futures = [
                client.submit(
                    evaluate_batch,
                    spec_json,
                    s,
                    x[s : s + spec.batch],
                    key=f"forearm-sim-sweep-{spec.fingerprint()[:12]}-{s}",
                    pure=False,  # a dead worker's batch is rescheduled by the scheduler
                )
                for s in todo
            ]
            for s, y in _watched(as_completed(futures), scheduler):
                _check_finite(spec, s, x[s : s + len(y)], y, where=f"sweep {spec.name}")
                store.write(s, y)
                done[s] = y
                evaluated += len(y)
                finished += len(y)
                if progress is not None:
                    progress(finished, total)
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
            _restore_environment(environ)
    y = np.concatenate([done[s] for s in starts])
    return SweepResult(
        spec=spec,
        x=x,
        y=y,
        indices=analyse(spec, x, y),
        evaluated=evaluated,
        wall_time_s=time.perf_counter() - start_time,
    )


# --- Output ---------------------------------------------------------------------------------


def write(result: SweepResult, out: Path) -> None:
    """``DIR/indices.csv``, ``DIR/samples.csv``, figures, ``DIR/report.md`` and, last,
    ``DIR/summary.json`` (the store stays for resuming)."""
    from forearm_sim.io.output import write_json
    from forearm_sim.reporting import figures

    out = Path(out)
    columns = SOBOL_COLUMNS if result.spec.method == "sobol" else MORRIS_COLUMNS
    _write_rows(out / "indices.csv", columns, result.indices)
    header = ["index", *result.spec.parameters, *result.spec.outcomes]
    data = np.column_stack([np.arange(len(result.x)), result.x, result.y])
    _atomic_text(
        out / "samples.csv",
        ",".join(header) + "\n" + "\n".join(",".join(f"{v:.10g}" for v in row) for row in data),
    )
    spec = result.spec
    ranges = {
        p: f"{p} [{lo:.3g}, {hi:.3g}] {parameter_unit(p)}".removesuffix(" 1")
        for p, (lo, hi) in zip(spec.parameters, spec.bounds)
    }
    for outcome in spec.outcomes:
        path = out / f"{spec.method}_{outcome}.png"
        what, unit = OUTCOME_LABELS[outcome]
        title = f"{spec.method.capitalize()} indices of the {what} ({outcome})\n{_design(result)}"
        if spec.method == "sobol":
            rows = [r for r in result.indices if r["outcome"] == outcome]
            widest = max(max(r["S1_conf"], r["ST_conf"]) for r in rows)
            if not widest <= WIDE_INTERVAL:
                title += f"\nN too small: intervals up to ±{widest:.2g}, indices not ranked"
            figures.sobol_indices(result.indices, outcome, path, title=title, labels=ranges)
        else:
            figures.morris_screening(result.indices, outcome, path, title=title, unit=unit)
    _atomic_text(out / "report.md", "\n".join(report_lines(result)) + "\n")
    tmp = out / "summary.json.tmp"
    write_json(tmp, result.summary())
    os.replace(tmp, out / "summary.json")


def parameter_unit(name: str) -> str:
    """A sweep parameter's SI unit (``"1"`` for a dimensionless one)."""
    from forearm_sim.io.muscle_file import units

    if name in variation.ACTIVATION_FIELDS:
        return "s"
    return units().get(name) or "1"


def _design(result: SweepResult) -> str:
    spec = result.spec
    what = spec.experiment + "".join(f", {k} {v}" for k, v in spec.options.items())
    return f"{spec.name}: {what}; N = {spec.n}, {len(result.x)} samples"


def _interval_warning(result: SweepResult) -> list[str]:
    """A warning when the Sobol intervals are too wide to rank the indices, with the N
    that would narrow them (they shrink as 1/sqrt(N))."""
    if result.spec.method != "sobol":
        return []
    widest = max(max(r["S1_conf"], r["ST_conf"]) for r in result.indices)
    if not widest > WIDE_INTERVAL:  # NaN warns too
        return []
    target = WIDE_INTERVAL / 2
    n = 2 ** math.ceil(math.log2(result.spec.n * (widest / target) ** 2)) if widest < 1e6 else None
    return [
        f"**Wide intervals.** With N = {result.spec.n} the widest 95 % interval is "
        f"±{widest:.3g}: indices closer than that cannot be told apart. The intervals "
        "shrink as 1/√N" + (f"; N = {n} would bring them to about ±{target:g}." if n else "."),
        "",
    ]


def report_lines(result: SweepResult) -> list[str]:
    """A markdown section with the indices, most influential first."""
    spec = result.spec
    lines = [
        f"## Sweep `{spec.name}` ({spec.method}, N = {spec.n}, {len(result.x)} samples)",
        "",
        f"Experiment {spec.experiment}"
        + "".join(f", {k} {v}" for k, v in spec.options.items())
        + "; parameters varied "
        f"uniformly over their ranges; SALib estimators, seed {spec.seed}; "
        f"{result.wall_time_s:.1f} s wall time for {result.evaluated} new samples.",
        "",
        *_interval_warning(result),
        "| parameter | low | high | unit |",
        "|---|---|---|---|",
        *(
            f"| {p} | {lo:.4g} | {hi:.4g} | {parameter_unit(p)} |"
            for p, (lo, hi) in zip(spec.parameters, spec.bounds)
        ),
        "",
    ]
    key = "ST" if spec.method == "sobol" else "mu_star"
    cols = SOBOL_COLUMNS if spec.method == "sobol" else MORRIS_COLUMNS
    for outcome in spec.outcomes:
        rows = sorted((r for r in result.indices if r["outcome"] == outcome), key=lambda r: -r[key])
        what, unit = OUTCOME_LABELS[outcome]
        lines += [f"**{outcome}**: {what} ({unit})", "", "| " + " | ".join(cols[1:]) + " |",
                  "|" + "---|" * (len(cols) - 1)]  # fmt: skip
        for r in rows:
            lines.append(
                "| " + " | ".join([r["parameter"]] + [f"{r[c]:.3g}" for c in cols[2:]]) + " |"
            )
        lines.append("")
    return lines


def _write_rows(path: Path, columns, rows) -> None:
    text = (
        ",".join(columns)
        + "\n"
        + "\n".join(
            ",".join(str(r[c]) if isinstance(r[c], str) else f"{r[c]:.10g}" for c in columns)
            for r in rows
        )
    )
    _atomic_text(path, text)


def _atomic_text(path: Path, text: str) -> None:
    tmp = Path(str(path) + ".tmp")
    tmp.write_text(text if text.endswith("\n") else text + "\n")
    os.replace(tmp, path)


# --- Throughput (for ``forearm-sim bench``) -------------------------------------------------


def throughput(spec: Spec, *, workers: int, samples_count: int = 1024) -> float:
    """Samples per second of a warm local cluster on a spec's design (its first samples).

    The cluster is started and every worker has compiled and cached its inputs (one small
    batch each) before the clock starts, so the figure is the steady rate a long sweep
    runs at.
    """
    from dask.distributed import Client, LocalCluster, wait

    x = samples(spec)[:samples_count]
    spec_json = json.dumps(spec.canonical())
    environ = dict(os.environ)
    try:
        with LocalCluster(
            n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
            silence_logs=40,
        ) as cluster, Client(cluster) as client:  # fmt: skip
            addresses = list(client.scheduler_info()["workers"])
            wait([client.submit(evaluate_batch, spec_json, 0, x[:4], workers=[a], pure=False)
                  for a in addresses])  # fmt: skip
            t0 = time.perf_counter()
            futures = [
                client.submit(evaluate_batch, spec_json, s, x[s : s + spec.batch], pure=False)
                for s in range(0, len(x), spec.batch)
            ]
            wait(futures)
            elapsed = time.perf_counter() - t0
    finally:
        _restore_environment(environ)
    return len(x) / elapsed
