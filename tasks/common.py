"""Shared parts of the tasks: registry, the muscle Physics, stimulation with delay."""

from __future__ import annotations

import collections
from collections.abc import Mapping

import mujoco as mj
import numpy as np
from dm_control import mujoco
from dm_control.rl import control
from dm_control.suite import base
from dm_env import specs

from forearm_sim.coupling import callbacks
from forearm_sim.errors import MujocoWarningError
from forearm_sim.muscle.activation import DelayLine, check_stimulation
from forearm_sim.muscle.musculotendon import Musculotendon

SUITE: dict = {}
CONTROL_TIMESTEP = 0.005  # s: 10 physics steps of 0.5 ms


def register(name):
    def wrap(factory):
        SUITE[name] = factory
        return factory

    return wrap


class MusclePhysics(mujoco.Physics):
    """A Physics whose model carries Hill muscles (see :mod:`forearm_sim.coupling.callbacks`).

    The model describes its muscles, so copies (``copy()``, with or without
    ``share_model``), pickles and reloads step them too. :meth:`step` raises on a muscle
    failure or any MuJoCo warning, naming the model and time.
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
        callbacks.check_plugin(self.model.ptr)
        if problem := callbacks.timestep_problem(float(self.model.opt.timestep)):
            raise ValueError(f"model {callbacks.model_name(self.model.ptr)!r}: opt.{problem}")
        t0 = float(self.data.time)
        try:
            super().step(nstep)
        except control.PhysicsError as exc:
            callbacks.check_codes(self.model.ptr, self.data.ptr)  # a muscle's own failure first
            raise MujocoWarningError(
                f"model {callbacks.model_name(self.model.ptr)!r}, step from t={t0!r} s "
                f"(dt={self.model.opt.timestep!r} s): {exc}"
            ) from exc
        callbacks.check_codes(self.model.ptr, self.data.ptr)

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
        action = np.asarray(action, dtype=float)
        if action.shape != (len(self.muscles),):  # zip() would drop or keep stimulations
            raise ValueError(
                f"action: expected shape ({len(self.muscles)},), one stimulation per muscle "
                f"({', '.join(self.muscles)}), got shape {action.shape}"
            )
        action = check_stimulation(action, name="action")
        stimulation, lines = self._inputs(physics)
        physics.data.ctrl[stimulation] = [DelayLine.push(q, u) for q, u in zip(lines, action)]

    def _inputs(self, physics):
        """The muscles' stimulation ids and delay lines (views into this step's ``act``).

        The ids and ``act`` addresses are found, and each line's size checked against its
        muscle's delay, once per attached set of muscles (``attach`` makes a new one); the
        views are taken afresh every step, so a copy or pickle of the task never writes to
        another physics' arrays."""
        muscles = callbacks.muscles_of(physics.model.ptr)
        cached = getattr(self, "_inputs_of", None)
        if cached is None or cached[0] is not muscles:
            ids = [callbacks.muscle(physics.model.ptr, m).stimulation_id for m in self.muscles]
            for m in self.muscles:
                self._line(physics, m)  # checks its size against the muscle's delay
            spans = [physics.delay_span(m) for m in self.muscles]
            cached = self._inputs_of = (muscles, np.array(ids), spans)
        act = physics.data.act
        return cached[1], [act[a : a + n] for a, n in cached[2]]

    def __getstate__(self):
        state = self.__dict__.copy()
        state.pop("_inputs_of", None)  # found again from the physics it steps
        return state

    def get_observation(self, physics):
        obs = collections.OrderedDict()
        ids = [physics.model.name2id(j, "joint") for j in self.joints]
        obs["joint_angles"] = physics.data.qpos[physics.model.jnt_qposadr[ids]]
        obs["joint_velocities"] = physics.data.qvel[physics.model.jnt_dofadr[ids]]
        readings = physics.muscle_readings(self.muscles)  # every muscle read once
        obs["muscle_force"] = readings.force
        obs["activation"] = readings.activation
        obs["cc_length"] = readings.cc_length
        obs["tendon_strain"] = readings.tendon_strain
        self.add_observations(physics, readings, obs)
        return obs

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
