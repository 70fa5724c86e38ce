"""Muscle laws and their integrator: activation, element curves, parameters (stated,
reconstructed, scaled) and the musculotendon step.

The package is also callable: ``forearm_sim.muscle("fpl")`` is :func:`by_name`.
"""

from __future__ import annotations

import sys
import types


def by_name(name: str, activation: str | None = None, *, changes=None, muscle_file=None):
    """A registered muscle as a :class:`~forearm_sim.muscle.musculotendon.Musculotendon`.

    Args:
        name: ``"fpl"``, ``"ecrb"``, ``"ecrl"``, ``"ecu"``, ``"fcr"``, ``"fcu"``
            (:func:`forearm_sim.registry.names`).
        activation: Activation preset, ``"methods"`` or ``"isometric"`` (default the
            muscle's own).
        changes: Parameter name -> value, SI (:func:`forearm_sim.muscle.variation.with_changes`).
        muscle_file: A muscle file of this muscle (e.g. a subject's estimate) in place of
            the registered parameters, its geometry kept.

    Raises:
        ValueError: an unknown muscle (the message lists them) or parameter.
    """
    from forearm_sim import registry
    from forearm_sim.io.muscle_file import read_muscle_file

    params = read_muscle_file(muscle_file) if muscle_file is not None else None
    return registry.muscle(name).musculotendon(activation, changes=changes, params=params)


class _CallableModule(types.ModuleType):
    """``forearm_sim.muscle(...)`` builds a muscle by name; the module is the package of
    muscle laws as well (``forearm_sim.muscle.curves``...)."""

    def __call__(self, name: str, activation: str | None = None, **kwargs):
        return by_name(name, activation, **kwargs)


sys.modules[__name__].__class__ = _CallableModule
