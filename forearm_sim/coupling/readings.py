"""Readings: a muscle's force, activation and element lengths at a data's state, one
muscle, several at once or over a run's samples; setting the muscles to equilibrium; and
what a run loop reads and writes by address between steps (:func:`exchange`)."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping

import mujoco
import numpy as np
from numba import njit

from forearm_sim.coupling.layout import ACT_OK
from forearm_sim.coupling.muscles import _REGISTRY, HillActuator, muscle, muscles_of
from forearm_sim.coupling.native import _f64p, _i32p
from forearm_sim.coupling.plugin import _D_WARNING, _OFF
from forearm_sim.muscle.musculotendon import (
    EL_FORCE,
    EL_SECF_STRETCH,
    EL_TENDON_LENGTH,
    EL_TENDON_STRAIN,
    N_ELEMENTS,
    STATUS_OK,
    elements_kernel,
    equilibrium_kernel,
)

TIME_OFFSET = _OFF["d.time"]  # bytes from an mjData's address to its time
WARNING_OFFSET = _D_WARNING  # ... to its warnings: mjNWARNING {int lastinfo, int number}


@njit(cache=True)
def exchange(k, sources, rows, targets, values, codes, warnings, nwarning):
    """What a run loop does between two steps, in one compiled call.

    Copies the float64 at each address of ``sources`` (n,) into ``rows[k]``, then writes
    ``values[k]`` to the addresses ``targets`` (the next step's inputs; nothing when k is
    past the last row of ``values``).

    Returns:
        -1 if a float64 at an address of ``codes`` (the muscles' ACT_* codes) is not
        ACT_OK, else the sum of the ``nwarning`` warning counters at ``warnings`` (a
        run compares it with the sum before the run).
    """
    row = rows[k]
    for j in range(sources.shape[0]):
        row[j] = _f64p(sources[j])[0]
    if k < values.shape[0]:
        for j in range(targets.shape[0]):
            _f64p(targets[j])[0] = values[k, j]
    for j in range(codes.shape[0]):
        if _f64p(codes[j])[0] != ACT_OK:
            return -1
    w = _i32p(warnings)
    total = 0
    for j in range(nwarning):
        total += w[2 * j + 1]
    return total


def initialize(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    *,
    activation: float | Mapping[str, float] = 0.0,
) -> None:
    """Sets every muscle to static equilibrium at the data's posture.

    ``activation``: one value for every muscle, or muscle name -> activation with the
    muscles not named at 0 (a model with several muscles where one is held active).
    Call after ``mj_resetData`` or after setting ``qpos``; then ``mj_forward``. (A state
    left zero by a reset is re-initialised at activation 0 by the step itself.)
    """
    by_muscle = activations(model, activation)
    mujoco.mj_kinematics(model, data)
    mujoco.mj_tendon(model, data)
    for h in muscles_of(model):
        a = by_muscle[h.name]
        l_cc, status = equilibrium_kernel(h.packed, h.mtu_length(data), float(a))
        if status != STATUS_OK:
            raise ValueError(
                f"no equilibrium for muscle {h.name} at mtu_length={h.mtu_length(data)!r} m, "
                f"activation={a!r}"
            )
        data.act[h.act_adr[0]] = a
        data.act[h.act_adr[1]] = l_cc


def activations(model: mujoco.MjModel, activation) -> dict[str, float]:
    """Muscle name -> activation from one value for all muscles or a mapping (the muscles
    not named at 0).

    Raises:
        ValueError: a name that is not one of the model's muscles, or a value that is not
            a finite number in [0, 1] (both named).
    """
    names = [h.name for h in muscles_of(model)]
    if isinstance(activation, Mapping):
        unknown = sorted(set(activation) - set(names))
        if unknown:
            raise ValueError(
                f"activation names {', '.join(unknown)}, not a muscle of this model "
                f"(muscles: {', '.join(names)})"
            )
        out = {n: activation.get(n, 0.0) for n in names}
    else:
        out = dict.fromkeys(names, activation)
    for n, a in out.items():
        if not (isinstance(a, (int, float)) and math.isfinite(a) and 0.0 <= a <= 1.0):
            raise ValueError(f"activation of {n} must be a finite number in [0, 1], got {a!r}")
    return {n: float(a) for n, a in out.items()}


@dataclasses.dataclass(frozen=True)
class MuscleReading:
    """What one muscle is doing at a data's state (SI units); from :func:`read_series`
    each field is an array of shape (n,)."""

    force: float
    activation: float
    cc_length: float
    secf_stretch: float
    tendon_length: float
    tendon_strain: float
    mtu_length: float

    @property
    def fiber_length(self) -> float:
        return self.cc_length + self.secf_stretch


def read(h: HillActuator, data: mujoco.MjData) -> MuscleReading:
    """Force, activation and element lengths of a muscle at the current state."""
    s = h.state(data)
    r = read_series(
        h, np.array([s.activation]), np.array([s.cc_length]), data.ten_length[[h.tendon_id]]
    )
    return MuscleReading(*(float(getattr(r, f.name)[0]) for f in dataclasses.fields(r)))


@njit(cache=True)
def _read_all(packed, offset, tendon, adr, act, ten_length, out):
    """Rows of ``out`` (n, 7): each muscle's force, activation, CC length, SECf stretch,
    tendon length, tendon strain and musculotendon length at the data's state."""
    el = np.empty((1, N_ELEMENTS))
    a, l_cc, l_mtu = np.empty(1), np.empty(1), np.empty(1)
    for i in range(packed.shape[0]):
        a[0], l_cc[0] = act[adr[i, 0]], act[adr[i, 1]]
        l_mtu[0] = offset[i] + ten_length[tendon[i]]
        elements_kernel(packed[i], a, l_cc, l_mtu, el)
        out[i, 0], out[i, 1], out[i, 2] = el[0, EL_FORCE], a[0], l_cc[0]
        out[i, 3], out[i, 4] = el[0, EL_SECF_STRETCH], el[0, EL_TENDON_LENGTH]
        out[i, 5], out[i, 6] = el[0, EL_TENDON_STRAIN], l_mtu[0]


def readings(model: mujoco.MjModel, data: mujoco.MjData, names: tuple[str, ...]) -> MuscleReading:
    """:func:`read` of several muscles at once (one compiled call); each field is an
    array of shape (len(names),) in the order of ``names``.

    Raises:
        KeyError: a name that is not a muscle of the model (as :func:`muscle`).
    """
    tables = _REGISTRY.tables(model)
    reader = tables.get(names)
    if reader is None:
        reader = tables[names] = Reader([muscle(model, n) for n in names])
    return reader(data)


class Reader:
    """:func:`readings` of the muscles ``hs`` of one model, found once (what a task
    observes every step: it keeps one for each attached set of muscles)."""

    def __init__(self, hs: list[HillActuator]):
        self._table = (
            np.stack([h.packed for h in hs]),
            np.array([h.length_offset for h in hs]),
            np.array([h.tendon_id for h in hs], dtype=np.int64),
            np.array([h.act_adr for h in hs], dtype=np.int64).reshape(len(hs), 2),
        )

    def __call__(self, data: mujoco.MjData) -> MuscleReading:
        out = np.empty((self._table[1].size, 7))
        _read_all(*self._table, data.act, data.ten_length, out)
        return MuscleReading(*out.T)


def read_series(h: HillActuator, activation, cc_length, ten_length) -> MuscleReading:
    """:func:`read` over samples of a run: the muscle's state (activation, CC length m)
    and its MuJoCo tendon length (m), arrays of shape (n,); the reading's fields are
    arrays of shape (n,)."""
    a = np.ascontiguousarray(activation, dtype=np.float64)
    l_cc = np.ascontiguousarray(cc_length, dtype=np.float64)
    l_mtu = h.length_offset + np.ascontiguousarray(ten_length, dtype=np.float64)
    out = np.empty((a.shape[0], N_ELEMENTS))
    elements_kernel(h.packed, a, l_cc, l_mtu, out)
    return MuscleReading(
        force=out[:, EL_FORCE],
        activation=a,
        cc_length=l_cc,
        secf_stretch=out[:, EL_SECF_STRETCH],
        tendon_length=out[:, EL_TENDON_LENGTH],
        tendon_strain=out[:, EL_TENDON_STRAIN],
        mtu_length=l_mtu,
    )


def joint_torques(model: mujoco.MjModel, data: mujoco.MjData, h: HillActuator) -> np.ndarray:
    """Joint torques of one muscle's force, -F x dL/dq (N m), shape (nv,)."""
    from forearm_sim.models import tendon_jacobian

    return -h.force(data) * tendon_jacobian(model, data)[h.tendon_id]
