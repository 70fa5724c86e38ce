"""The Hill muscle inside MuJoCo, applied every step through ``mjcb_control``.

Each muscle ``<name>`` is a tendon with four actuators on it (see ``models/README.md``):

* ``<name>`` — a tendon motor carrying the force: ``ctrl = -F``, so the force shows in
  ``actuator_force`` and the sensors;
* ``<name>_stimulation`` — no force; its ``ctrl`` is the neural stimulation u in [0, 1]
  (already past the electromechanical delay);
* ``<name>_activation`` and ``<name>_cc_length`` — integrators with no force whose
  ``act`` holds the muscle state (activation, CC length, m).

One global control callback, installed by :func:`hill_callbacks`, serves every attached
model in the process (looked up by the model it is called with; other models are passed
to whatever callback was installed before). Per step and muscle it runs one compiled
kernel that

1. writes the motor's ``ctrl = -F``, the series force at the current state and tendon
   length, and
2. takes the implicit muscle step over ``opt.timestep`` to the tendon length predicted at
   the step's end (L + dt dL/dt) with the current stimulation, and writes its increments
   divided by dt as the integrators' ``ctrl``, so MuJoCo's Euler update of ``act`` lands
   exactly on the implicit step.

Because the state lives in ``act``, only MuJoCo's integration advances it: ``mj_forward``,
``physics.forward()``, dm_control's resets and extra callback calls never integrate it
twice, and ``get_state``/``set_state``, copies and checkpoints restore it. With RK4,
MuJoCo combines the four stages' secant slopes; use Euler or implicitfast (the models'
default) for the exact implicit step.

New stimulation and the first substep: ``mj_step`` calls the callback after the user has
set ``ctrl``, so the step uses the new stimulation. dm_control's ``legacy_step=True``
calls it at the end of ``mj_step1``, before the agent's new action is written;
:class:`forearm_sim.tasks.common.MusclePhysics` therefore calls :func:`refresh` before each
step, so the first substep sees the new stimulation in either mode. Anyone driving
``mj_step1``/``mj_step2`` by hand should do the same.

The muscle sees its musculotendon length as the model reference length plus the change
of the MuJoCo tendon length from the reference posture (the centroid path includes the
belly's aponeurosis, which the lumped model has not).
"""

from __future__ import annotations

import contextlib
import dataclasses

import mujoco
import numpy as np
from numba import njit

from forearm_sim import curves
from forearm_sim.errors import MuscleStateError
from forearm_sim.musculotendon import (
    KF0,
    KF1,
    KFE,
    N_OUT,
    OUT_ACT,
    OUT_LCC,
    OUT_STATUS,
    STATUS_OK,
    MuscleState,
    Musculotendon,
    series_force,
    step_kernel,
)

STIMULATION_MESSAGE = "stimulation of {name} must be finite and within [0, 1], got {value!r}"

# Columns of the per-model index table read by the kernel.
I_TENDON, I_FORCE, I_STIM, I_RATE_A, I_RATE_L, I_ACT_A, I_ACT_L = range(7)
ACT_OK, ACT_BAD_STIMULATION, ACT_BAD_STATE, ACT_STEP_FAILED = range(4)


@njit(cache=True)
def force_kernel(p, a, l_cc, l_mtu):
    """Series force at a state and musculotendon length, N."""
    kf = curves.secf_stiffness(a, p[KF0], p[KF1], p[KFE])
    return series_force(l_mtu - l_cc, kf, p)[0]


@njit(cache=True)
def control_kernel(packed, index, offset, act, ctrl, ten_length, ten_velocity, dt, out):
    """For every muscle of a model: ctrl = -F and the implicit step's rates.

    A just-reset muscle (state all zero) is inert (zero force, zero rates) until
    :func:`initialize`.

    Returns:
        (k, code): the first failing muscle and its ACT_* code, or (-1, ACT_OK).
    """
    for k in range(index.shape[0]):
        a, l_cc = act[index[k, I_ACT_A]], act[index[k, I_ACT_L]]
        if a == 0.0 and l_cc == 0.0:
            ctrl[index[k, I_FORCE]] = 0.0
            ctrl[index[k, I_RATE_A]] = 0.0
            ctrl[index[k, I_RATE_L]] = 0.0
            continue
        if not (l_cc > 0.0 and 0.0 <= a <= 1.0):
            return k, ACT_BAD_STATE
        t = index[k, I_TENDON]
        l_mtu = offset[k] + ten_length[t]
        ctrl[index[k, I_FORCE]] = -force_kernel(packed[k], a, l_cc, l_mtu)
        u = ctrl[index[k, I_STIM]]
        if not (0.0 <= u <= 1.0):
            return k, ACT_BAD_STIMULATION
        step_kernel(packed[k], a, l_cc, u, l_mtu + dt * ten_velocity[t], dt, out)
        if out[OUT_STATUS] != STATUS_OK:
            return k, ACT_STEP_FAILED
        ctrl[index[k, I_RATE_A]] = (out[OUT_ACT] - a) / dt
        ctrl[index[k, I_RATE_L]] = (out[OUT_LCC] - l_cc) / dt
    return -1, ACT_OK


@dataclasses.dataclass
class HillActuator:
    """One Hill muscle attached to a compiled model.

    Attributes:
        name: Muscle name (the tendon's name).
        muscle: The musculotendon model.
        tendon_id: Id of the tendon.
        force_id, state_id: Ids of the force motor and of the stimulation actuator.
        rate_ids: Ids of the activation and CC-length integrators.
        act_adr: Addresses of activation and CC length in ``act``.
        length_offset: Muscle length minus MuJoCo tendon length, m.
    """

    name: str
    muscle: Musculotendon
    tendon_id: int
    force_id: int
    state_id: int
    rate_ids: tuple[int, int]
    act_adr: tuple[int, int]
    length_offset: float

    def mtu_length(self, data: mujoco.MjData) -> float:
        """The muscle's musculotendon length at the data's posture, m."""
        return self.length_offset + float(data.ten_length[self.tendon_id])

    def state(self, data: mujoco.MjData) -> MuscleState:
        return MuscleState(float(data.act[self.act_adr[0]]), float(data.act[self.act_adr[1]]))

    def force(self, data: mujoco.MjData) -> float:
        """Series force at the data's state, N (0 for a just-reset, inert muscle)."""
        s = self.state(data)
        if s.activation == 0.0 and s.cc_length == 0.0:
            return 0.0
        return force_kernel(self.muscle.packed, s.activation, s.cc_length, self.mtu_length(data))


@dataclasses.dataclass
class _ModelEntry:
    """The muscles of one model, packed for the kernel."""

    muscles: list[HillActuator]
    packed: np.ndarray  # (k, 16)
    index: np.ndarray  # (k, 7) int, columns I_*
    offset: np.ndarray  # (k,) m
    out: np.ndarray  # step output scratch

    @classmethod
    def of(cls, muscles):
        rows = [[h.tendon_id, h.force_id, h.state_id, *h.rate_ids, *h.act_adr] for h in muscles]
        return cls(
            muscles,
            np.array([h.muscle.packed for h in muscles]),
            np.array(rows, dtype=np.int64),
            np.array([h.length_offset for h in muscles]),
            np.zeros(N_OUT),
        )


class _Dispatcher:
    """The process-wide control callback; attached models keyed by address."""

    def __init__(self):
        self.models: dict[int, _ModelEntry] = {}
        self.depth = 0
        self.previous = None

    def control(self, model, data):
        e = self.models.get(model._address)
        if e is None:
            if self.previous is not None:
                self.previous(model, data)
            return
        k, code = control_kernel(
            e.packed,
            e.index,
            e.offset,
            data.act,
            data.ctrl,
            data.ten_length,
            data.ten_velocity,
            model.opt.timestep,
            e.out,
        )
        if k >= 0:
            raise _error(code, e.muscles[k], model, data)


def _error(code, h, model, data):
    u = float(data.ctrl[h.state_id])
    if code == ACT_BAD_STIMULATION:
        return ValueError(STIMULATION_MESSAGE.format(name=h.name, value=u))
    s = h.state(data)
    what = "has an impossible state" if code == ACT_BAD_STATE else "step failed"
    return MuscleStateError(
        f"muscle {h.name} {what} at t={data.time!r} s: activation={s.activation!r}, "
        f"cc_length={s.cc_length!r} m, stimulation={u!r}, mtu_length={h.mtu_length(data)!r} m, "
        f"dt={model.opt.timestep!r} s"
    )


_DISPATCHER = _Dispatcher()


@contextlib.contextmanager
def hill_callbacks():
    """Installs the dispatcher's control callback for the block, restoring the previous.

    Nested blocks share one installation. Exceptions raised in the callback (a
    :class:`MuscleStateError`, or ValueError for a bad stimulation) reach the caller of
    ``mj_step``/``mj_forward`` with their traceback.
    """
    d = _DISPATCHER
    if d.depth == 0:
        d.previous = mujoco.get_mjcb_control()
        mujoco.set_mjcb_control(d.control)
    d.depth += 1
    try:
        yield d
    finally:
        d.depth -= 1
        if d.depth == 0:
            mujoco.set_mjcb_control(d.previous)
            d.previous = None


def refresh(model: mujoco.MjModel, data: mujoco.MjData) -> None:
    """Recomputes force and rates from the current state and ctrl (as the callback does)."""
    _DISPATCHER.control(model, data)


def _actuator(model, name, *, dyntype=None):
    try:
        i = model.actuator(name).id
    except KeyError:
        raise ValueError(f"model has no actuator {name!r}") from None
    if dyntype is not None and model.actuator_dyntype[i] != dyntype:
        raise ValueError(f"actuator {name!r} must have dyntype {dyntype.name}")
    return i


def attach(
    model: mujoco.MjModel, muscles: dict[str, Musculotendon], *, reference_qpos: dict[str, float]
) -> list[HillActuator]:
    """Attaches Hill muscles to a compiled model (to the tendons of the same names).

    Args:
        model: A model with, per muscle ``name``, a tendon ``name`` carrying a motor
            ``name``, an actuator ``name_stimulation`` and integrators ``name_activation``
            and ``name_cc_length`` (see ``models/thumb_ip.xml``).
        muscles: Tendon name -> musculotendon.
        reference_qpos: Joint name -> angle (rad) of the reference posture, where the
            muscle's length is its ``reference_mtu_length()``; other joints at 0.

    Returns:
        The attached actuators (registered with the dispatcher until :func:`detach`).
    """
    scratch = mujoco.MjData(model)
    for joint, value in reference_qpos.items():
        scratch.qpos[model.joint(joint).qposadr[0]] = value
    mujoco.mj_kinematics(model, scratch)
    mujoco.mj_tendon(model, scratch)
    attached = []
    integrator = mujoco.mjtDyn.mjDYN_INTEGRATOR
    for name, muscle in muscles.items():
        try:
            tid = model.tendon(name).id
        except KeyError:
            raise ValueError(f"model has no tendon {name!r}") from None
        rates = (
            _actuator(model, f"{name}_activation", dyntype=integrator),
            _actuator(model, f"{name}_cc_length", dyntype=integrator),
        )
        attached.append(
            HillActuator(
                name=name,
                muscle=muscle,
                tendon_id=tid,
                force_id=_actuator(model, name),
                state_id=_actuator(model, f"{name}_stimulation"),
                rate_ids=rates,
                act_adr=tuple(int(model.actuator_actadr[i]) for i in rates),
                length_offset=muscle.reference_mtu_length() - float(scratch.ten_length[tid]),
            )
        )
    _DISPATCHER.models[model._address] = _ModelEntry.of(attached)
    return attached


def detach(model: mujoco.MjModel) -> None:
    """Removes a model's muscles from the dispatcher."""
    _DISPATCHER.models.pop(model._address, None)


def muscles_of(model: mujoco.MjModel) -> list[HillActuator]:
    """The muscles attached to a model (empty if none)."""
    entry = _DISPATCHER.models.get(model._address)
    return entry.muscles if entry is not None else []


def initialize(model: mujoco.MjModel, data: mujoco.MjData, *, activation: float = 0.0) -> None:
    """Sets every attached muscle to static equilibrium at the data's posture.

    Call after ``mj_resetData`` or after setting ``qpos``; then ``mj_forward``.
    """
    mujoco.mj_kinematics(model, data)
    mujoco.mj_tendon(model, data)
    for h in muscles_of(model):
        s = h.muscle.equilibrium(h.mtu_length(data), activation)
        data.act[h.act_adr[0]] = s.activation
        data.act[h.act_adr[1]] = s.cc_length


@dataclasses.dataclass(frozen=True)
class MuscleReading:
    """What one muscle is doing at a data's state (SI units)."""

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
    p = h.muscle.params
    s = h.state(data)
    l_mtu = h.mtu_length(data)
    kf = curves.secf_stiffness(
        s.activation, p.secf_stiffness_passive, p.secf_stiffness_gain, p.secf_activation_exponent
    )
    f, _, xf, lt = series_force(l_mtu - s.cc_length, kf, h.muscle.packed)
    return MuscleReading(
        force=float(f),
        activation=s.activation,
        cc_length=s.cc_length,
        secf_stretch=float(xf),
        tendon_length=float(lt),
        tendon_strain=float(lt / p.tendon_slack_length - 1.0),
        mtu_length=float(l_mtu),
    )


def joint_torques(model: mujoco.MjModel, data: mujoco.MjData, h: HillActuator) -> np.ndarray:
    """Joint torques of one muscle, -F x dL/dq (N m), shape (nv,)."""
    from forearm_sim.models import tendon_jacobian

    return -h.force(data) * tendon_jacobian(model, data)[h.tendon_id]
