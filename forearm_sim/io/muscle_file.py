"""Muscle files: one muscle's parameters in TOML, e.g. a subject's estimated muscle.

A muscle file names the registered muscle it replaces and gives every field of
:class:`~forearm_sim.muscle.parameters.MuscleParameters` (but ``name`` and ``notes``) as a
table with its value in SI units, the unit (checked against the field's), provenance and
source::

    format = "forearm-sim muscle 1"
    muscle = "fpl"          # the registered muscle it replaces

    [parameters.max_isometric_force]
    value = 161.3
    unit = "N"
    provenance = "stated"
    source = "ch.2 §3.1: 1.39 N m / 8.6 mm"

``tendon_model`` and ``force_length_axis`` are lower-case names (``"line"``,
``"kinematic"``), ``mtu_reference_length`` a length or ``"anchored"``. Where the muscle
runs in a model its reference length is the body's, not the file's
(:meth:`forearm_sim.registry.MuscleEntry.musculotendon`).

Example:
    >>> import pathlib, tempfile
    >>> from forearm_sim.muscle.parameters import fpl
    >>> with tempfile.TemporaryDirectory() as folder:
    ...     path = pathlib.Path(folder) / "muscle.toml"
    ...     write_muscle_file(path, fpl())
    ...     read_muscle_file(path) == fpl()
    True
"""

from __future__ import annotations

import contextlib
import contextvars
import dataclasses
import functools
import math
from pathlib import Path

from forearm_sim import registry
from forearm_sim.errors import InputFileError
from forearm_sim.io import files
from forearm_sim.muscle import plausibility
from forearm_sim.muscle.parameters import (
    ForceLengthAxis,
    MuscleParameters,
    Note,
    Provenance,
    TendonModel,
    fpl,
)

FORMAT = "forearm-sim muscle 1"
ANCHORED = "anchored"
FIELDS = tuple(
    f.name for f in dataclasses.fields(MuscleParameters) if f.name not in ("name", "notes")
)
_ENUMS = {"tendon_model": TendonModel, "force_length_axis": ForceLengthAxis}
_KEYS = ("value", "unit", "provenance", "source")
# Notes of the quantities computed from the fields (info() lists them too).
_DERIVED_NOTES = {
    "max_shortening_velocity": Note("m/s", Provenance.DERIVED, "b * Po / a"),
    "secf_stiffness_max": Note(
        "N/m", Provenance.DERIVED, "secf_stiffness_passive + secf_stiffness_gain"
    ),
}
_HEADER = """\
# forearm-sim muscle file: one muscle's parameters (SI units), each with its unit,
# provenance (stated, derived, reconstructed or estimated) and source. Read with
# forearm_sim.io.muscle_file.read_muscle_file or --muscle-file; the muscle replaces the
# registered one of its name, in that muscle's body (its reference length is the body's).
"""


@functools.cache
def units() -> dict[str, str]:
    """Field name -> its SI unit (those of :func:`~forearm_sim.muscle.parameters.fpl`'s
    notes; ``""`` for the enum fields)."""
    notes = fpl().notes
    return {name: notes[name].unit for name in FIELDS}


def write_muscle_file(path, params: MuscleParameters, *, comment: str | None = None) -> None:
    """Writes ``params`` as a muscle file (TOML, UTF-8).

    Floats are written with ``repr``, so they read back bit for bit. Each value's unit is
    its field's SI unit; provenance and source are the note's (``derived`` and ``""`` for
    a field without one, as :meth:`MuscleParameters.info` shows it).

    Args:
        path: File to write (replaced if it exists).
        params: The muscle; ``params.name`` is the registered muscle it replaces.
        comment: Extra text for the file's header comment (e.g. how it was estimated).
    """
    lines = [_HEADER.rstrip("\n")]
    if comment:
        lines += [f"# {line}".rstrip() for line in comment.splitlines()]
    lines += [
        "",
        f"format = {_string(FORMAT)}",
        f"muscle = {_string(params.name)}  # the registered muscle it replaces",
    ]
    for name in FIELDS:
        value = getattr(params, name)
        if name in _ENUMS:
            text = _string(_ENUMS[name](value).name.lower())
        elif value is None:
            text = _string(ANCHORED)
        else:
            text = repr(float(value))
        note = params.notes.get(name)
        lines += [
            "",
            f"[parameters.{name}]",
            f"value = {text}",
            f"unit = {_string(units()[name])}",
            f"provenance = {_string(note.provenance.value if note else Provenance.DERIVED.value)}",
            f"source = {_string(note.source if note else '')}",
        ]
    Path(path).write_text("\n".join(lines) + "\n", encoding="utf-8")


_allow_implausible: contextvars.ContextVar[bool] = contextvars.ContextVar(
    "allow_implausible", default=False
)


@contextlib.contextmanager
def implausible_allowed():
    """Within the block, :func:`read_muscle_file` reads values outside the plausible
    ranges (``--allow-implausible``: every reader of the command's muscle file, however
    deep in the library, takes the deliberate choice)."""
    token = _allow_implausible.set(True)
    try:
        yield
    finally:
        _allow_implausible.reset(token)


def read_muscle_file(path, *, allow_implausible: bool | None = None) -> MuscleParameters:
    """Reads and validates a muscle file.

    Besides the format, every value is checked against the plausible ranges of a human
    forearm muscle (:mod:`forearm_sim.muscle.plausibility`), and the muscle must
    contract: 0.5 s of full activation at its body's reference length, integrated as every
    run integrates it, must neither fail nor leave it far from its isometric force.

    Args:
        path: The file (see the module docstring for the format).
        allow_implausible: Read values outside the plausible ranges, and a muscle too
            slow to reach half its force in 0.5 s (one whose integration fails is still
            refused). None: as the enclosing :func:`implausible_allowed`, else no.

    Returns:
        The muscle's parameters (SI units); ``notes`` carry each value's unit,
        provenance and source from the file.

    Raises:
        InputFileError: The file cannot be read, is not TOML, or has a wrong or missing
            ``format``, an unregistered ``muscle``, a missing or unknown parameter, a
            value that is not a finite number (or not one of the names), a wrong unit, an
            unknown provenance, or values the muscle cannot have. The message names the
            file and the parameter.
    """
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        import tomli as tomllib
    # A regular file of at most MAX_SMALL_BYTES, UTF-8 with or without a byte-order mark.
    text = files.read_text(path, limit=files.MAX_SMALL_BYTES, what="a muscle file")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputFileError(path, f"not TOML: {exc}") from None

    def fail(message):
        raise InputFileError(path, message)

    for key in data:
        if key not in ("format", "muscle", "parameters"):
            fail(f"unknown key {key!r}; a muscle file has format, muscle and parameters")
    if data.get("format") != FORMAT:
        got = f"got {data['format']!r}" if "format" in data else "it is missing"
        fail(f"format must be {FORMAT!r}, {got}")
    name = data.get("muscle")
    if name is None:
        fail("muscle is missing (the registered muscle the file replaces)")
    if name not in registry.names():
        fail(f"muscle {name!r} is not registered; choose one of {', '.join(registry.names())}")
    tables = data.get("parameters")
    if not isinstance(tables, dict):
        fail("parameters must be a table of [parameters.<name>] tables")
    for key in tables:
        if key not in FIELDS:
            fail(f"parameters.{key}: unknown parameter; the parameters are {', '.join(FIELDS)}")
    values, notes = {}, dict(_DERIVED_NOTES)
    for field in FIELDS:
        where = f"parameters.{field}"
        table = tables.get(field)
        if table is None:
            fail(f"{where} is missing")
        if not isinstance(table, dict):
            fail(f"{where} must be a table with value, unit, provenance and source")
        for key in table:
            if key not in _KEYS:
                fail(f"{where}: unknown key {key!r}; the keys are {', '.join(_KEYS)}")
        for key in ("value", "unit", "provenance"):
            if key not in table:
                fail(f"{where}: {key} is missing")
        try:
            values[field] = _value(field, table["value"])
        except ValueError as exc:
            fail(f"{where}: {exc}")
        unit = table["unit"]
        if unit != units()[field]:
            fail(f"{where}: unit must be {units()[field]!r}, got {unit!r}")
        try:
            provenance = Provenance(table["provenance"])
        except ValueError:
            fail(
                f"{where}: provenance must be one of {', '.join(p.value for p in Provenance)}, "
                f"got {table['provenance']!r}"
            )
        source = table.get("source", "")
        if not isinstance(source, str):
            fail(f"{where}: source must be a string, got {source!r}")
        notes[field] = Note(unit, provenance, source)
    try:
        params = MuscleParameters(name=name, notes=notes, **values)
    except ValueError as exc:
        raise InputFileError(path, str(exc)) from None
    implausible = plausibility.problems(params)
    if allow_implausible is None:
        allow_implausible = _allow_implausible.get()
    if implausible and not allow_implausible:
        fail(
            "implausible for a human forearm muscle (a unit or typing error?): "
            + "; ".join(implausible)
            + ". The ranges are in docs/muscle-files.md; --allow-implausible reads the file "
            "as it is"
        )
    problem = contraction_problem(params, slow_ok=allow_implausible)
    if problem is not None:
        fail(problem + (f" (likely cause: {'; '.join(implausible)})" if implausible else ""))
    return params


# The contraction every muscle file must survive: a 0.1 s ramp to full stimulation, held.
_CHECK_DT_S = 5e-4
_CHECK_DURATION_S = 0.5
_CHECK_RAMP_S = 0.1
_CHECK_FORCE_FRACTION = 0.5  # of the isometric equilibrium force at full activation
_SERIES_FIELDS = (
    "max_isometric_force, tendon_slack_length, tendon_csa, tendon_line_modulus, "
    "secf_stiffness_gain, optimal_fiber_length"
)
_SPEED_FIELDS = "hill_a, hill_b, secf_stiffness_passive, secf_stiffness_gain"


def contraction_problem(params: MuscleParameters, *, slow_ok: bool = False) -> str | None:
    """Why ``params`` cannot contract in its body (None if it can): the integrator fails
    in a full contraction at the body's reference length, as the first run using the
    muscle would, or (unless ``slow_ok``) the force stays below half its isometric
    equilibrium after 0.5 s, so every run would show a muscle that barely pulls."""
    import numpy as np

    from forearm_sim.errors import MuscleStateError

    muscle = registry.muscle(params.name).musculotendon(params=params)
    length = muscle.reference_mtu_length()
    t = np.arange(0.0, _CHECK_DURATION_S, _CHECK_DT_S)
    u = np.clip(t / _CHECK_RAMP_S, 0.0, 1.0)
    where = f"in {_CHECK_DURATION_S:g} s of full stimulation at its body's reference length"
    try:
        force = float(muscle.simulate(t, u, length, relaxed_start=True).force[-1])
        steady = muscle.steady_force(length, 1.0)
    except (MuscleStateError, ValueError) as exc:
        hint = ""
        if "too short for its tendon" in str(exc):
            hint = (
                ": its tendon and series elasticity need more length than its body gives "
                f"or its fibres can shorten by (check {_SERIES_FIELDS})"
            )
        return f"the muscle cannot contract: {where}, the {exc}{hint}"
    if not math.isfinite(force):
        return f"the muscle cannot contract: {where}, its force is {force}"
    if not slow_ok and force < _CHECK_FORCE_FRACTION * steady:
        return (
            f"the muscle is too slow to contract: {where} its force reaches only {force:.4g} N "
            f"of the {steady:.4g} N of its isometric equilibrium (check {_SPEED_FIELDS}); "
            "--allow-implausible reads it as it is"
        )
    return None


def _value(field: str, value):
    """A field's value from the file: a finite number, an enum's lower-case name, or
    ``"anchored"`` (``None``) for ``mtu_reference_length``. Raises ValueError."""
    if field in _ENUMS:
        choices = [m.name.lower() for m in _ENUMS[field]]
        if value not in choices:
            raise ValueError(f"value must be one of {', '.join(choices)}, got {value!r}")
        return _ENUMS[field][value.upper()]
    if field == "mtu_reference_length" and value == ANCHORED:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        anchored = " or 'anchored'" if field == "mtu_reference_length" else ""
        raise ValueError(f"value must be a finite number{anchored}, got {value!r}")
    return float(value)


def _string(text: str) -> str:
    """``text`` as a TOML basic string."""
    escaped = text.replace("\\", "\\\\").replace('"', '\\"')
    escaped = "".join(f"\\u{ord(c):04x}" if ord(c) < 0x20 or ord(c) == 0x7F else c for c in escaped)
    return f'"{escaped}"'
