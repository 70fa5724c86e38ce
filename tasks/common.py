"""Shared parts of the tasks: registry, the muscle Physics, stimulation with delay."""

from __future__ import annotations

import collections
import math
from collections.abc import Mapping
from typing import NamedTuple

import mujoco as mj
import numpy as np
from dm_control import mujoco
from dm_control.rl import control
from dm_control.suite import base
from dm_env import specs

from forearm_sim.coupling import callbacks
from forearm_sim.coupling.simulation import raise_new_warnings
from forearm_sim.errors import MujocoWarningError
from forearm_sim.muscle.activation import DelayLine, Pusher, check_stimulation
from forearm_sim.muscle.musculotendon import Musculotendon

SUITE: dict = {}
CONTROL_TIMESTEP = 0.005  # s: 10 physics steps of 0.5 ms


_GAUSSIAN_SCALE = math.sqrt(-2.0 * math.log(0.1))


def tolerance(x: float, *, bounds: tuple[float, float], margin: float) -> float:
    """``dm_control.utils.rewards.tolerance(x, bounds, margin)`` with its defaults (a
    Gaussian falling to 0.1 at ``margin`` > 0 beyond the bounds), for one float: 1 within
    the bounds. The same numbers (``tests/test_tasks.py``) at a fifth of the cost: dm_control's
    array version cost 8 us a step, 4 % of the wrist's physics."""
    lower, upper = bounds
    if lower <= x <= upper:
        return 1.0
    d = (lower - x if x < lower else x - upper) / margin
    return math.exp(-0.5 * (d * _GAUSSIAN_SCALE) ** 2)


def register(name):
    def wrap(factory):
        SUITE[name] = factory
        return factory

    return wrap


class MusclePhysics(mujoco.Physics):
    """A Physics whose model carries Hill muscles (see :mod:`forearm_sim.coupling.callbacks`).

    The model describes its muscles, so copies (``copy()``, with or without
    ``share_model``), pickles and reloads step them too. :meth:`step` raises on a muscle
    failure, any MuJoCo warning or a reset of the data inside the step (seen as a warning
    counter that changed or a time that did not advance by ``nstep`` steps), naming the
    model and time, inside dm_control's ``suppress_physics_errors`` too (a state that
    cannot be trusted never carries on).
    """

    def attach_muscles(self, muscles, reference_qpos):
        callbacks.attach(self.model.ptr, muscles, reference_qpos=reference_qpos)

    # dm_control's copy() and pickle keep the data only, so a copy of a task's physics
    # (an Environment sets legacy_step False) came back with the class default True and
    # read its muscles one half-step apart from the original. Both carry it here.
    def copy(self, share_model=False):
        new = super().copy(share_model=share_model)
        new.legacy_step = self.legacy_step
        return new

    def __getstate__(self):
        return {"data": super().__getstate__(), "legacy_step": self.legacy_step}

    def __setstate__(self, state):
        if not isinstance(state, dict):  # pickled before legacy_step was kept: data only
            super().__setstate__(state)
            return
        super().__setstate__(state["data"])
        self.legacy_step = state["legacy_step"]

    def step(self, nstep=1):
        if isinstance(nstep, bool) or not isinstance(nstep, (int, np.integer)) or nstep < 1:
            raise ValueError(f"nstep must be a whole number >= 1, got {nstep!r}")
        nstep = int(nstep)
        model, data = self.model.ptr, self.data.ptr
        guard = getattr(self, "_guard", None)
        muscles = callbacks.muscles_of(model)
        if guard is None or guard.key[0] is not muscles or guard.key[1] is not data:
            guard = self._guard = callbacks.StepGuard(model, data)
        if (status := guard.before()) != callbacks.STEP_OK:
            self._refuse(status)
        if self.legacy_step:  # dm_control's stepping order, and its warnings first
            try:
                super().step(nstep)
            except control.PhysicsError as exc:
                callbacks.check_codes(model, data)  # a muscle's own failure first
                raise MujocoWarningError(
                    f"model {callbacks.model_name(model)!r}, step from t={guard.time!r} s "
                    f"(dt={model.opt.timestep!r} s): {exc}"
                ) from exc
        else:
            mj.mj_step(model, data, nstep)
        if (status := guard.after(nstep)) != callbacks.STEP_OK:
            self._refuse(status)

    def _refuse(self, status):
        """Raises for a StepGuard status other than STEP_OK."""
        model, data, guard = self.model.ptr, self.data.ptr, self._guard
        name = callbacks.model_name(model)
        if status == callbacks.STEP_PLUGIN:
            callbacks.check_plugin(model)
        if status == callbacks.STEP_TIMESTEP:
            problem = callbacks.timestep_problem(float(model.opt.timestep))
            raise ValueError(f"model {name!r}: opt.{problem}")
        if status == callbacks.STEP_CODE:
            callbacks.check_codes(model, data)
            raise RuntimeError(f"model {name!r}: a muscle left a failure code (status {status})")
        if status not in (callbacks.STEP_WARNING, callbacks.STEP_RESET):  # checked again above
            raise RuntimeError(f"model {name!r}: the step guard refused it (status {status})")
        raise_new_warnings(model, data, guard.counts, time=guard.time)
        # A reset inside the step (a bad state) sets the time back; its warning counters
        # may even come out as they went in.
        raise MujocoWarningError(
            f"model {name!r}: the step from t={guard.time!r} s cannot be trusted: MuJoCo "
            f"reset the data or changed its warning counters (now t={data.time!r} s; "
            f"counters {guard.counts.tolist()} before, {data.warning.number.tolist()} after)"
        )

    def muscles(self):
        return callbacks.muscles_of(self.model.ptr)

    def muscle_reading(self, name):
        return callbacks.read(callbacks.muscle(self.model.ptr, name), self.data.ptr)

    def muscle_readings(self, names):
        """:meth:`muscle_reading` of several muscles in one compiled call: each field an
        array in the order of ``names``."""
        return callbacks.readings(self.model.ptr, self.data.ptr, tuple(names))

    def muscle_force(self, name) -> float:
        return self.muscle_reading(name).force

    def set_stimulation(self, name, u) -> None:
        self.data.ctrl[callbacks.muscle(self.model.ptr, name).stimulation_id] = u

    def initialize_muscles(self, activation: float | Mapping[str, float] = 0.0) -> None:
        """Every muscle at equilibrium at ``activation`` (one value, or muscle name ->
        value with the others at 0), that stimulation in ``ctrl``."""
        callbacks.initialize(self.model.ptr, self.data.ptr, activation=activation)
        by_muscle = callbacks.activations(self.model.ptr, activation)
        for h in self.muscles():
            self.data.ctrl[h.stimulation_id] = by_muscle[h.name]

    def delay_line(self, name) -> np.ndarray:
        """The stimulations in flight for a muscle, oldest first (a view into ``act``).

        Empty if the task has no delay."""
        adr, num = self.delay_span(name)
        return self.data.act[adr : adr + num]

    def delay_span(self, name) -> tuple[int, int]:
        """(address, length) of a muscle's delay line in ``act``; (0, 0) without one."""
        try:
            i = self.model.actuator(f"{name}_delay").id
        except KeyError:
            return 0, 0
        return int(self.model.actuator_actadr[i]), int(self.model.actuator_actnum[i])


def add_delay_lines(spec, muscles: Mapping[str, Musculotendon]) -> None:
    """Adds to a spec, per muscle, an actuator ``<name>_delay`` without force whose
    ``act`` (one entry per control step, constant between them) holds the stimulations
    in flight: the muscle's own delay line (:class:`~forearm_sim.muscle.activation.DelayLine`
    of its ``activation.delay``), kept in the physics state so that copies and
    checkpoints carry it.

    Raises:
        ValueError: a muscle's delay is not a whole number of control steps.
    """
    for name, muscle in muscles.items():
        n = muscle.delay_line.entries(CONTROL_TIMESTEP)
        if n == 0:
            continue
        a = spec.add_actuator()
        a.name = f"{name}_delay"
        a.target = name
        a.trntype = mj.mjtTrn.mjTRN_TENDON
        a.gainprm = [0] * 10
        a.dynprm = [callbacks.MARK, callbacks.ROLE_DELAY] + [0] * 8
        a.actdim = n
        # A plugin instance: its rates are the plugin's (zero), whatever a global
        # mjcb_act_dyn of another library writes.
        callbacks.make_plugin_instance(spec, a)


class _Plan(NamedTuple):
    muscles: list  # the registry's list of the attached muscles: the plan's key
    stimulation: np.ndarray  # ctrl index of each muscle's stimulation, action order
    push: Pusher  # their delay lines in act
    read: callbacks.Reader  # their readings
    qpos: np.ndarray  # qpos and dof address of each of the task's joints
    dof: np.ndarray


class MuscleTask(base.Task):
    """Actions are stimulations, delayed here by each muscle's delay line (the physics
    holds it: :func:`add_delay_lines`); observations include muscle states."""

    muscles: tuple[str, ...] = ()
    joints: tuple[str, ...] = ()

    def action_spec(self, physics):
        n = len(self.muscles)
        return specs.BoundedArray(
            (n,),
            np.float64,
            np.zeros(n),
            np.ones(n),
            name=",".join(f"{m}_stimulation" for m in self.muscles),
        )

    def reset_delay(self, physics, u0: float | Mapping[str, float] = 0.0):
        """Fills the delay lines with ``u0`` (one entry per control step of the delay; one
        value, or muscle name -> value with the others at 0)."""
        by_muscle = callbacks.activations(physics.model.ptr, u0)  # names and range checked
        for name in self.muscles:
            self._line(physics, name)[:] = by_muscle[name]

    def _line(self, physics, name):
        line = physics.delay_line(name)
        muscle = callbacks.muscle(physics.model.ptr, name).muscle
        if muscle is not None and line.size != muscle.delay_line.entries(CONTROL_TIMESTEP):
            raise ValueError(
                f"the physics holds {line.size} delayed stimulations of {name}, the muscle's "
                f"delay of {muscle.delay_line.delay!r} s needs "
                f"{muscle.delay_line.entries(CONTROL_TIMESTEP)}: build the physics with "
                "add_delay_lines(spec, muscles)"
            )
        return line

    def before_step(self, action, physics):
        action = np.asarray(action)
        # float() would drop a complex action's imaginary part and parse a string; a
        # bool or object array is no stimulation either.
        if action.dtype.kind not in "fiu":
            raise TypeError(
                "action: stimulations must be real numbers (float or int), got dtype "
                f"{action.dtype}: {action!r}"
            )
        action = action.astype(float, copy=False)
        if action.shape != (len(self.muscles),):  # zip() would drop or keep stimulations
            raise ValueError(
                f"action: expected shape ({len(self.muscles)},), one stimulation per muscle "
                f"({', '.join(self.muscles)}), got shape {action.shape}"
            )
        action = check_stimulation(action, name="action")
        plan = self._plan(physics)
        physics.data.ctrl[plan.stimulation] = plan.push(physics.data.act, action)

    def _plan(self, physics) -> _Plan:
        """What a step reads and writes, by index: found once per attached set of muscles
        (``attach`` makes a new one), each delay line's size checked against its muscle's
        delay then. Indices only, no views: a copy or pickle of the task never writes to
        another physics' arrays."""
        muscles = callbacks.muscles_of(physics.model.ptr)
        plan = getattr(self, "_plan_of", None)
        if plan is None or plan.muscles is not muscles:
            for m in self.muscles:
                self._line(physics, m)  # checks its size against the muscle's delay
            model = physics.model
            hs = [callbacks.muscle(model.ptr, m) for m in self.muscles]
            joints = [model.name2id(j, "joint") for j in self.joints]
            plan = self._plan_of = _Plan(
                muscles=muscles,
                stimulation=np.array([h.stimulation_id for h in hs]),
                push=DelayLine.pusher([physics.delay_span(m) for m in self.muscles]),
                read=callbacks.Reader(hs),
                qpos=model.jnt_qposadr[joints].copy(),
                dof=model.jnt_dofadr[joints].copy(),
            )
        return plan

    def __getstate__(self):
        state = self.__dict__.copy()
        state.pop("_plan_of", None)  # found again from the physics it steps
        return state

    def get_observation(self, physics):
        plan = self._plan(physics)
        readings = plan.read(physics.data.ptr)  # every muscle read once, one compiled call
        obs = collections.OrderedDict(
            joint_angles=physics.data.qpos[plan.qpos],
            joint_velocities=physics.data.qvel[plan.dof],
            muscle_force=readings.force,
            activation=readings.activation,
            cc_length=readings.cc_length,
            tendon_strain=readings.tendon_strain,
        )
        self.add_observations(physics, readings, obs)
        return obs

    def joint_angles(self, physics) -> np.ndarray:
        """The task's joint angles, rad (``joints`` order)."""
        return physics.data.qpos[self._plan(physics).qpos]

    def add_observations(self, physics, readings, obs) -> None:
        """A task's own observations, added to ``obs`` after the common ones;
        ``readings``: every muscle's (:meth:`MusclePhysics.muscle_readings`)."""


def environment(physics, task, environment_kwargs, *, time_limit):
    """A dm_control Environment stepping every CONTROL_TIMESTEP (the delay line's unit)."""
    if "control_timestep" in environment_kwargs or "n_sub_steps" in environment_kwargs:
        raise ValueError(
            "the tasks' control timestep is fixed at "
            f"{CONTROL_TIMESTEP} s (the unit of the stimulation delay line)"
        )
    kwargs = dict(time_limit=time_limit, control_timestep=CONTROL_TIMESTEP, legacy_step=False)
    kwargs.update(environment_kwargs)
    return control.Environment(physics, task, **kwargs)
