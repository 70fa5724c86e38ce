"""Editing models and specs: writing Hill muscles into a compiled model (:func:`attach`)
or a spec (:func:`attach_spec`), adding and removing a muscle's elements, and the length
offset that anchors a muscle to its path."""

from __future__ import annotations

from collections.abc import Mapping

import mujoco
import numpy as np

from forearm_sim.coupling.layout import (
    _RK4,
    N_PARAMS,
    NUMERIC_PREFIX,
    NUMERIC_SIZE,
    RK4_MESSAGE,
    encode,
    tag,
)
from forearm_sim.coupling.muscles import (
    _KNOWN_MUSCLES,
    _REGISTRY,
    HillActuator,
    _Layout,
    muscles_of,
    numeric_name,
)
from forearm_sim.coupling.plugin import PLUGIN_NAME
from forearm_sim.muscle.musculotendon import Musculotendon


def muscle_numeric(
    model: mujoco.MjModel, name: str, muscle: Musculotendon, *, reference_qpos: dict[str, float]
) -> np.ndarray:
    """The numeric a model stores for a muscle, shape (NUMERIC_SIZE,).

    Args:
        reference_qpos: Joint name -> angle (rad) of the reference posture, where the
            muscle's length is its ``reference_mtu_length()``; other joints at 0.
    """
    offset = length_offset(model, name, muscle, reference_qpos=reference_qpos)
    bare = numeric_name(model, name)[1]
    return np.concatenate([[N_PARAMS, tag(bare)], encode(np.append(muscle.packed, offset))])


def reference_path_length(
    model: mujoco.MjModel, tendon: str, *, reference_qpos: Mapping[str, float]
) -> float:
    """Length of a tendon's MuJoCo path at the reference posture, m (joint name -> angle,
    rad; other joints at 0). The one place the anchoring posture is posed: the coupling's
    length offset and the backhand replay's excursions both start from it."""
    scratch = mujoco.MjData(model)
    for joint, value in reference_qpos.items():
        scratch.qpos[model.joint(joint).qposadr[0]] = value
    mujoco.mj_kinematics(model, scratch)
    mujoco.mj_tendon(model, scratch)
    return float(scratch.ten_length[model.tendon(tendon).id])


def length_offset(
    model: mujoco.MjModel, name: str, muscle: Musculotendon, *, reference_qpos: Mapping[str, float]
) -> float:
    """Musculotendon length minus MuJoCo tendon length, m: the muscle has its
    ``reference_mtu_length()`` where its path has :func:`reference_path_length`."""
    path = reference_path_length(model, _tendon_of(model, name), reference_qpos=reference_qpos)
    return muscle.reference_mtu_length() - path


def _tendon_of(model, name):
    """The tendon muscle ``name`` acts on (its activation actuator's), else tendon ``name``."""
    try:
        i = model.actuator(f"{name}_activation").id
    except KeyError:
        return name
    return model.tendon(int(model.actuator_trnid[i, 0])).name


def attach(
    model: mujoco.MjModel,
    muscles: dict[str, Musculotendon],
    *,
    reference_qpos: Mapping[str, float] | None = None,
    postures: Mapping[str, Mapping[str, float]] | None = None,
) -> list[HillActuator]:
    """Writes Hill muscles into a compiled model (to the tendons of the same names).

    The parameters, length offset and ids go into the model itself, so copies of it
    carry them. Models from ``models/`` already carry their default muscles; attach
    replaces them (e.g. with another activation preset).

    Args:
        model: A model with, per muscle ``name``, the numeric and actuators listed in the
            module docstring (``models/thumb_ip.xml``, or :func:`add_muscle`).
        muscles: Tendon name -> musculotendon.
        reference_qpos: Joint name -> angle (rad) of the reference posture.
        postures: Muscle name -> its own reference posture (instead of
            ``reference_qpos``).

    Returns:
        The attached actuators.

    Raises:
        ValueError: a part is missing or of the wrong type, the force actuator's gear is
            not 1, or the integrator is RK4.
    """
    if model.opt.integrator == _RK4:
        raise ValueError(RK4_MESSAGE)
    try:
        for name, muscle in muscles.items():
            layout = _Layout.of(model, name, check_parameters=False)
            gear = model.actuator_gear[layout.force_id]
            if gear[0] != 1.0 or np.any(gear[1:] != 0.0):
                raise ValueError(
                    f"actuator {name!r}: gear must be 1 (the force is the muscle's, in N, "
                    f"along its tendon), got {gear[0]:g}; a gear would scale the joint "
                    "torque unchecked"
                )
            posture = (postures or {}).get(name, reference_qpos or {})
            adr = layout.numeric_adr
            model.numeric_data[adr : adr + NUMERIC_SIZE] = muscle_numeric(
                model, name, muscle, reference_qpos=posture
            )
            _KNOWN_MUSCLES[muscle.packed.tobytes()] = muscle
    finally:  # the muscles written before a failure are new too
        _REGISTRY.forget(model)
    return [h for h in muscles_of(model) if h.name in muscles]


def attach_spec(
    spec: mujoco.MjSpec,
    muscles: dict[str, Musculotendon],
    *,
    reference_qpos: Mapping[str, float] | None = None,
    postures: Mapping[str, Mapping[str, float]] | None = None,
) -> None:
    """Writes Hill muscles into a spec (as :func:`attach` into a model), so that every
    model compiled from it, ``spec.recompile``, ``spec.to_xml()`` and ``spec.copy()``
    carry them with their parameters. (A muscle attached to a compiled model lives in
    that model only: its spec still holds the file's muscle.)

    Raises:
        ValueError: as :func:`attach`.
    """
    model = spec.copy().compile()  # the muscles' numerics and ids, as attach writes them
    attach(model, muscles, reference_qpos=reference_qpos, postures=postures)
    for name in muscles:
        layout = _Layout.of(model, name)
        spec.numeric(numeric_name(model, name)[0]).data = model.numeric_data[
            layout.numeric_adr : layout.numeric_adr + NUMERIC_SIZE
        ]
    _REGISTRY.forget(model)


def add_muscle(spec: mujoco.MjSpec, name: str, *, tendon: str | None = None) -> None:
    """Adds a Hill muscle's numeric and actuators to a spec, on tendon ``tendon``
    (default ``name``); after compiling, :func:`attach` gives it parameters."""
    numeric = spec.add_numeric()
    numeric.name = NUMERIC_PREFIX + name
    numeric.data = np.zeros(NUMERIC_SIZE)
    trn = mujoco.mjtTrn.mjTRN_TENDON
    user_dyn = mujoco.mjtDyn.mjDYN_USER
    for suffix, kw in (
        (
            "",
            dict(
                gaintype=mujoco.mjtGain.mjGAIN_AFFINE,
                gainprm=[0, 0, 1] + [0] * 7,
                dyntype=user_dyn,
                actearly=True,
            ),
        ),
        ("_stimulation", dict(ctrlrange=[0, 1], ctrllimited=mujoco.mjtLimited.mjLIMITED_TRUE)),
        ("_activation", dict(actdim=1)),
        ("_cc_length", dict(dyntype=user_dyn)),
    ):
        a = spec.add_actuator()
        a.name = name + suffix
        a.target = tendon or name
        a.trntype = trn
        a.gainprm = kw.pop("gainprm", [0] * 10)
        for key, value in kw.items():
            setattr(a, key, value)
        if suffix == "_activation":
            make_plugin_instance(spec, a)


def make_plugin_instance(spec: mujoco.MjSpec, actuator) -> None:
    """Makes a spec's actuator an instance of forearm-sim's plugin, named after it
    (``MjSpec.copy()`` loses the link to an unnamed instance made through the API)."""
    spec.activate_plugin(PLUGIN_NAME)  # idempotent
    instance = spec.add_plugin()
    instance.name = actuator.name
    instance.plugin_name = PLUGIN_NAME
    instance.active = True
    actuator.plugin = instance


def remove_muscle(spec: mujoco.MjSpec, name: str) -> None:
    """Removes a Hill muscle from a spec: its four actuators, its numeric and, where the
    generator added it, its ``<name>_force`` sensor (the tendon stays: a path without a
    muscle). The inverse of :func:`add_muscle`. The other muscles step on unchanged: the
    plugin finds each muscle's parts by name when a data is made.

    Raises:
        ValueError: the spec has no muscle ``name``.
    """
    if spec.actuator(name + "_activation") is None or spec.numeric(NUMERIC_PREFIX + name) is None:
        raise ValueError(f"the spec has no muscle {name!r} (no numeric {NUMERIC_PREFIX}{name})")
    for suffix in ("", "_stimulation", "_activation", "_cc_length"):
        spec.delete(spec.actuator(name + suffix))
    sensor = spec.sensor(name + "_force")
    if sensor is not None:
        spec.delete(sensor)
    spec.delete(spec.numeric(NUMERIC_PREFIX + name))
