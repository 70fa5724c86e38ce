"""The Hill muscle inside MuJoCo.

Each muscle is a pair of actuators on its tendon (see ``models/README.md``):

* ``<name>_muscle`` (dyntype user, actdim 2) holds the muscle state in ``mjData.act`` —
  activation and CC length — and its ``ctrl`` is the neural stimulation u in [0, 1]
  (already past the electromechanical delay);
* ``<name>`` (a tendon motor) carries the force: ``ctrl = -F``, so the force shows in
  ``actuator_force`` and the sensors.

Two global MuJoCo callbacks, installed by :func:`hill_callbacks`, serve every attached
model in the process (looked up by the model they are called with; models not attached
are passed to whatever callbacks were installed before):

* ``mjcb_control`` writes ``ctrl = -F``, the series force at the current state and
  tendon length;
* ``mjcb_act_dyn`` takes the implicit muscle step over ``opt.timestep`` to the tendon
  length predicted at the step's end (L + dt·dL/dt) with the *current* stimulation, and
  writes the increment divided by dt as ``act_dot``, so MuJoCo's Euler update of ``act``
  lands exactly on the implicit step.

Because the state lives in ``act``, only MuJoCo's integration advances it:
``mj_forward``, ``physics.forward()``, dm_control's resets and extra callback calls never
integrate it twice, and ``get_state``/``set_state``, copies and checkpoints restore it.
Because the step is taken in ``mjcb_act_dyn`` (inside ``mj_fwdActuation``, after the
controls are final), a new stimulation reaches the very first substep after it is set,
with dm_control's ``legacy_step`` on or off. With RK4, MuJoCo combines the four stages'
secant slopes; use Euler or implicitfast (the models' default) for the exact implicit
step.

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


@njit(cache=True)
def force_kernel(p, a, l_cc, l_mtu):
    """Series force at a state and musculotendon length, N."""
    kf = curves.secf_stiffness(a, p[KF0], p[KF1], p[KFE])
    return series_force(l_mtu - l_cc, kf, p)[0]


@dataclasses.dataclass
class HillActuator:
    """One Hill muscle attached to a compiled model.

    Attributes:
        name: Muscle name (the tendon's name).
        muscle: The musculotendon model.
        tendon_id, force_id, state_id: Ids of the tendon, the force motor and the state
            actuator.
        act_adr: Address of the state in ``act`` (activation, CC length).
        length_offset: Muscle length minus MuJoCo tendon length, m.
    """

    name: str
    muscle: Musculotendon
    tendon_id: int
    force_id: int
    state_id: int
    act_adr: int
    length_offset: float
    _out: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(N_OUT), repr=False)

    def mtu_length(self, data: mujoco.MjData) -> float:
        """The muscle's musculotendon length at the data's posture, m."""
        return self.length_offset + data.ten_length[self.tendon_id]

    def state(self, data: mujoco.MjData) -> MuscleState:
        return MuscleState(float(data.act[self.act_adr]), float(data.act[self.act_adr + 1]))

    def initialized(self, data: mujoco.MjData) -> bool:
        """False right after ``mj_resetData`` (state all zero) until :func:`initialize`."""
        return bool(data.act[self.act_adr + 1] != 0.0 or data.act[self.act_adr] != 0.0)

    def force(self, data: mujoco.MjData) -> float:
        a, l_cc = data.act[self.act_adr], data.act[self.act_adr + 1]
        if not l_cc > 0.0:
            raise MuscleStateError(
                f"muscle {self.name} has CC length {l_cc!r} m: its state was not initialised "
                "(call forearm_sim.coupling.initialize after mj_resetData)"
            )
        return force_kernel(self.muscle.packed, a, l_cc, self.mtu_length(data))

    def act_dot(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        u = data.ctrl[self.state_id]
        if not (0.0 <= u <= 1.0):
            raise ValueError(STIMULATION_MESSAGE.format(name=self.name, value=float(u)))
        dt = model.opt.timestep
        adr = self.act_adr
        a, l_cc = data.act[adr], data.act[adr + 1]
        l_next = self.mtu_length(data) + dt * data.ten_velocity[self.tendon_id]
        out = self._out
        step_kernel(self.muscle.packed, a, l_cc, u, l_next, dt, out)
        if out[OUT_STATUS] != STATUS_OK:
            raise MuscleStateError(
                f"muscle {self.name} step failed at t={data.time!r} s: activation={a!r}, "
                f"cc_length={l_cc!r} m, stimulation={u!r}, mtu_length={l_next!r} m, dt={dt!r} s"
            )
        data.act_dot[adr] = (out[OUT_ACT] - a) / dt
        data.act_dot[adr + 1] = (out[OUT_LCC] - l_cc) / dt


class _Dispatcher:
    """The process-wide callbacks; one registry of attached models keyed by address."""

    def __init__(self):
        self.models: dict[int, list[HillActuator]] = {}
        self.by_state: dict[tuple[int, int], HillActuator] = {}
        self.depth = 0
        self.previous = (None, None)

    def control(self, model, data):
        muscles = self.models.get(model._address)
        if muscles is None:
            if self.previous[0] is not None:
                self.previous[0](model, data)
            return
        for h in muscles:
            # A just-reset muscle (state all zero) is inert until initialize(): dm_control
            # runs forward() inside reset before the task sets the state.
            data.ctrl[h.force_id] = -h.force(data) if h.initialized(data) else 0.0

    def act_dyn(self, model, data, i):
        h = self.by_state.get((model._address, i))
        if h is None:
            if self.previous[1] is not None:
                return self.previous[1](model, data, i)
            return 0.0
        if h.initialized(data):
            h.act_dot(model, data)
        else:
            data.act_dot[h.act_adr : h.act_adr + 2] = 0.0
        return 0.0


_DISPATCHER = _Dispatcher()


@contextlib.contextmanager
def hill_callbacks():
    """Installs the dispatcher's callbacks for the block, restoring the previous ones.

    Nested blocks share one installation. Exceptions raised in a callback (e.g. a
    :class:`MuscleStateError`) reach the caller of ``mj_step``.
    """
    d = _DISPATCHER
    if d.depth == 0:
        d.previous = (mujoco.get_mjcb_control(), mujoco.get_mjcb_act_dyn())
        mujoco.set_mjcb_control(d.control)
        mujoco.set_mjcb_act_dyn(d.act_dyn)
    d.depth += 1
    try:
        yield d
    finally:
        d.depth -= 1
        if d.depth == 0:
            mujoco.set_mjcb_control(d.previous[0])
            mujoco.set_mjcb_act_dyn(d.previous[1])
            d.previous = (None, None)


def _check_actuator(model, name, *, user_state: bool):
    try:
        act = model.actuator(name)
    except KeyError:
        raise ValueError(f"model has no actuator {name!r}") from None
    if user_state and (
        model.actuator_dyntype[act.id] != mujoco.mjtDyn.mjDYN_USER
        or model.actuator_actnum[act.id] != 2
    ):
        raise ValueError(f"actuator {name!r} must have dyntype='user' and actdim='2'")
    return act.id


def attach(
    model: mujoco.MjModel, muscles: dict[str, Musculotendon], *, reference_qpos: dict[str, float]
) -> list[HillActuator]:
    """Attaches Hill muscles to a compiled model (to the tendons of the same names).

    Args:
        model: A model with, per muscle, a tendon ``name``, a motor ``name`` on it and a
            state actuator ``name_muscle`` (dyntype user, actdim 2).
        muscles: Tendon name -> musculotendon.
        reference_qpos: Joint name -> angle (rad) of the reference posture, where the
            muscle's length is its ``reference_mtu_length()``; other joints at 0.

    Returns:
        The attached actuators (also registered with the dispatcher until
        :func:`detach`).
    """
    scratch = mujoco.MjData(model)
    for joint, value in reference_qpos.items():
        scratch.qpos[model.joint(joint).qposadr[0]] = value
    mujoco.mj_kinematics(model, scratch)
    mujoco.mj_tendon(model, scratch)
    attached = []
    for name, muscle in muscles.items():
        tid = model.tendon(name).id
        force_id = _check_actuator(model, name, user_state=False)
        state_id = _check_actuator(model, f"{name}_muscle", user_state=True)
        attached.append(
            HillActuator(
                name=name,
                muscle=muscle,
                tendon_id=tid,
                force_id=force_id,
                state_id=state_id,
                act_adr=int(model.actuator_actadr[state_id]),
                length_offset=muscle.reference_mtu_length() - float(scratch.ten_length[tid]),
            )
        )
    _DISPATCHER.models[model._address] = attached
    for h in attached:
        _DISPATCHER.by_state[(model._address, h.state_id)] = h
    return attached


def detach(model: mujoco.MjModel) -> None:
    """Removes a model's muscles from the dispatcher."""
    for h in _DISPATCHER.models.pop(model._address, []):
        _DISPATCHER.by_state.pop((model._address, h.state_id), None)


def initialize(model: mujoco.MjModel, data: mujoco.MjData, *, activation: float = 0.0) -> None:
    """Sets every attached muscle to static equilibrium at the data's posture.

    Call after ``mj_resetData`` or after setting ``qpos``; then ``mj_forward``.
    """
    mujoco.mj_kinematics(model, data)
    mujoco.mj_tendon(model, data)
    for h in _DISPATCHER.models.get(model._address, []):
        s = h.muscle.equilibrium(h.mtu_length(data), activation)
        data.act[h.act_adr] = s.activation
        data.act[h.act_adr + 1] = s.cc_length


def muscles_of(model: mujoco.MjModel) -> list[HillActuator]:
    """The muscles attached to a model (empty if none)."""
    return _DISPATCHER.models.get(model._address, [])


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
    a, l_cc = float(data.act[h.act_adr]), float(data.act[h.act_adr + 1])
    l_mtu = h.mtu_length(data)
    kf = curves.secf_stiffness(
        a, p.secf_stiffness_passive, p.secf_stiffness_gain, p.secf_activation_exponent
    )
    f, _, xf, lt = series_force(l_mtu - l_cc, kf, h.muscle.packed)
    return MuscleReading(
        force=float(f),
        activation=a,
        cc_length=l_cc,
        secf_stretch=float(xf),
        tendon_length=float(lt),
        tendon_strain=float(lt / p.tendon_slack_length - 1.0),
        mtu_length=float(l_mtu),
    )


def joint_torques(model: mujoco.MjModel, data: mujoco.MjData, h: HillActuator) -> np.ndarray:
    """Joint torques of one muscle, -F x dL/dq (N m), shape (nv,)."""
    from forearm_sim.models import tendon_jacobian

    return -h.force(data) * tendon_jacobian(model, data)[h.tendon_id]
