"""Changing a muscle's parameters by name: the one way sweeps and sensitivity runs do it.

:func:`with_changes` returns a new :class:`~forearm_sim.muscle.musculotendon.Musculotendon` with
named parameters changed, absolutely or relatively, and validated again. It changes
exactly the named parameters — a perturbation, not a re-scaling (the scaling rule of
:mod:`forearm_sim.muscle.scaling` builds a *new* muscle from morphometry and is not applied
here). What follows from the fields follows by itself, because it is computed from them
and stored nowhere:

* Vmax = b Po / a and the SECf stiffness at activation 1;
* changing Po does **not** change Hill's a (a/Po changes), nor the tendon slack length.

The body's geometry stays: the musculotendon length at the reference posture
(``mtu_reference_length``, e.g. ECRB's 0.296 m at the neutral wrist) is fixed at the
original muscle's value, so a changed tendon slack length, Lo or SECf stiffness moves the
CC within the same path — as in a musculoskeletal model whose bones do not change — and
the kinematic F-L axis keeps 1.01 Lo at the reference posture. (The built-in muscles are
*anchored* instead: their reference length is where the CC is at Lo carrying Po.)

Names (:data:`PARAMETERS`): the musculotendon fields that enter the model, the activation
dynamics (``tau_rise``, ``tau_fall``, ``delay``) and ``k_secf``, a factor (1 = unchanged)
on both SECf terms (passive and activation-dependent), the thesis's "muscle fibre
stiffness" of appendix A.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Mapping

from forearm_sim.muscle.musculotendon import Musculotendon

# Musculotendon fields that enter the simulation (morphometry-only fields such as pcsa,
# specific tension and pennation do not, so varying them would show nothing).
MUSCLE_FIELDS = (
    "max_isometric_force",
    "optimal_fiber_length",
    "hill_a",
    "hill_b",
    "eccentric_saturation",
    "secf_stiffness_passive",
    "secf_stiffness_gain",
    "secf_activation_exponent",
    "tendon_slack_length",
    "tendon_csa",
    "tendon_line_modulus",
    "fl_width_short",
    "fl_width_long",
    "fl_reference_length",
)
ACTIVATION_FIELDS = ("tau_rise", "tau_fall", "delay")
K_SECF = "k_secf"
PARAMETERS = (*MUSCLE_FIELDS, *ACTIVATION_FIELDS, K_SECF)


def base_value(muscle: Musculotendon, name: str) -> float:
    """The current value of a named parameter (SI units; ``k_secf`` is 1)."""
    _check_name(name)
    if name == K_SECF:
        return 1.0
    if name in ACTIVATION_FIELDS:
        return float(getattr(muscle.activation, name))
    return float(getattr(muscle.params, name))


def with_changes(
    muscle: Musculotendon, changes: Mapping[str, float], *, relative: bool = False
) -> Musculotendon:
    """A copy of ``muscle`` with named parameters changed.

    Args:
        muscle: The muscle to start from.
        changes: Parameter name -> new value (SI units), or with ``relative`` the
            fractional change (0.1 = +10 %).
        relative: Whether the values are fractional changes.

    Returns:
        A new musculotendon; ``muscle`` is unchanged.

    Raises:
        TypeError: ``muscle`` is not a :class:`Musculotendon` (e.g. bare parameters), or
            ``changes`` is no mapping.
        ValueError: An unknown name, a value that is no finite number (a bool neither),
            or an impossible result (the message names the parameter).
    """
    if not isinstance(muscle, Musculotendon):
        raise TypeError(
            "with_changes takes a Musculotendon (forearm_sim.muscle(name), or "
            "Musculotendon(params) around MuscleParameters), got "
            f"{type(muscle).__name__}"
        )
    if not isinstance(changes, Mapping):
        raise TypeError(
            "changes: expected a mapping parameter name -> value (e.g. {'delay': 0.0}), got "
            f"{type(changes).__name__} {changes!r}"
        )
    muscle_changes, activation_changes = {}, {}
    k_scale = 1.0
    for name, value in changes.items():
        _check_name(name)
        # A bool is an int to Python (True was a delay of 1 s); numpy's numbers are Real.
        if isinstance(value, bool) or not (
            isinstance(value, numbers.Real) and math.isfinite(value)
        ):
            raise ValueError(f"parameter {name}: the change must be a finite number, got {value!r}")
        new = base_value(muscle, name) * (1.0 + value) if relative else float(value)
        if name == K_SECF:
            if not new > 0:
                raise ValueError(f"parameter k_secf must be > 0, got {new!r}")
            k_scale = new
        elif name in ACTIVATION_FIELDS:
            activation_changes[name] = new
        else:
            muscle_changes[name] = new
    if k_scale != 1.0:
        for field in ("secf_stiffness_passive", "secf_stiffness_gain"):
            muscle_changes[field] = (
                muscle_changes.get(field, getattr(muscle.params, field)) * k_scale
            )
    # Freeze the geometry before changing the muscle (see the module docstring).
    muscle_changes.setdefault("mtu_reference_length", muscle.reference_mtu_length())
    params = muscle.params.replace(**muscle_changes)
    activation = (
        dataclasses.replace(muscle.activation, **activation_changes, name="custom")
        if activation_changes
        else muscle.activation
    )
    return Musculotendon(params, activation)


def _check_name(name: str) -> None:
    if name not in PARAMETERS:
        raise ValueError(f"unknown parameter {name!r}; choose from {', '.join(PARAMETERS)}")
