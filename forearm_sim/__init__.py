"""forearm-sim: a MuJoCo-based simulator of human forearm muscles after Riek (1996).

A Hill muscle (contractile component, fibre series elasticity growing with activation,
compliant tendon) for flexor pollicis longus (FPL) as measured in the thesis and for the
wrist's prime movers scaled from it, coupled to MuJoCo models of the thumb IP joint and
the 2-DOF wrist.

Example:
    >>> import forearm_sim as fs
    >>> m = fs.muscle("fpl")                      # a Musculotendon
    >>> round(m.params.max_isometric_force, 1)    # Po, N
    161.3
    >>> stronger = fs.with_changes(m, {"max_isometric_force": 0.2}, relative=True)
    >>> round(stronger.params.max_isometric_force, 2)
    193.56
    >>> round(m.steady_force(m.reference_mtu_length(), 1.0), 1)  # MVC at 0.52 rad: Po FL(1.01)
    161.1

The pieces: ``muscle(name)`` (:func:`forearm_sim.muscle.by_name`) and :func:`with_changes`
(muscles by name, changed by name),
:mod:`forearm_sim.registry` (every muscle's entry), :mod:`forearm_sim.models` (the MJCF
models, ``load_thumb()``, ``load_wrist()``), :class:`Rig` and :func:`run` (a model with its
muscles attached, stepped), :mod:`forearm_sim.tasks` (dm-control tasks,
``tasks.load(name)``), :mod:`forearm_sim.experiments` (the thesis's experiments,
estimation) and the muscle files (:func:`read_muscle_file`, :func:`write_muscle_file`).
The ``forearm-sim`` command runs the same from a shell. Importing the package is light:
each piece is imported when first used.
"""

from __future__ import annotations

import importlib

__version__ = "0.1.0"

# Public name -> (module, attribute or None for the module itself), imported on first use
# so that `import forearm_sim` (and the CLI's --help) costs no numba, scipy or MuJoCo.
_LAZY = {
    "Musculotendon": ("forearm_sim.muscle.musculotendon", "Musculotendon"),
    "MuscleParameters": ("forearm_sim.muscle.parameters", "MuscleParameters"),
    "Rig": ("forearm_sim.coupling.simulation", "Rig"),
    "run": ("forearm_sim.coupling.simulation", "run"),
    "with_changes": ("forearm_sim.muscle.variation", "with_changes"),
    "read_muscle_file": ("forearm_sim.io.muscle_file", "read_muscle_file"),
    "write_muscle_file": ("forearm_sim.io.muscle_file", "write_muscle_file"),
    "muscle": ("forearm_sim.muscle", None),  # callable: muscle("fpl") is muscle.by_name
    "registry": ("forearm_sim.registry", None),
    "models": ("forearm_sim.models", None),
    "tasks": ("forearm_sim.tasks", None),
    "experiments": ("forearm_sim.experiments", None),
}

__all__ = ["__version__", *_LAZY]


def __getattr__(name: str):
    try:
        module, attribute = _LAZY[name]
    except KeyError:
        raise AttributeError(f"module 'forearm_sim' has no attribute {name!r}") from None
    value = importlib.import_module(module)
    value = value if attribute is None else getattr(value, attribute)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
