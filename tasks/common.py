"""Shared parts of the tasks: registry, the muscle Physics, stimulation with delay."""

from __future__ import annotations

import collections

import numpy as np
from dm_control import mujoco
from dm_control.rl import control
from dm_control.suite import base
from dm_env import specs

from forearm_sim import coupling
from forearm_sim.activation import check_stimulation

SUITE: dict = {}
CONTROL_TIMESTEP = 0.005  # s: 10 physics steps of 0.5 ms


def register(name):
    def wrap(factory):
        SUITE[name] = factory
        return factory

    return wrap


class MusclePhysics(mujoco.Physics):
    """A Physics whose model carries Hill muscles (attached by :meth:`attach_muscles`).

    Steps run inside :func:`forearm_sim.coupling.hill_callbacks`.
    """

    _muscle_spec = None  # (muscles, reference_qpos), kept to re-attach after copies

    def attach_muscles(self, muscles, reference_qpos):
        self._muscle_spec = (muscles, reference_qpos)
        coupling.attach(self.model.ptr, muscles, reference_qpos=reference_qpos)

    def _reload_from_data(self, data):
        super()._reload_from_data(data)
        if self._muscle_spec is not None and not coupling.muscles_of(self.model.ptr):
            coupling.attach(
                self.model.ptr, self._muscle_spec[0], reference_qpos=self._muscle_spec[1]
            )

    def step(self, nstep=1):
        with coupling.hill_callbacks():
            # With legacy_step the callback ran at the end of the previous mj_step1, before
            # this action's stimulation was set: recompute so the first substep uses it.
            coupling.refresh(self.model.ptr, self.data.ptr)
            super().step(nstep)

    def forward(self):
        with coupling.hill_callbacks():
            super().forward()

    def muscles(self):
        return coupling.muscles_of(self.model.ptr)

    def muscle_reading(self, name):
        h = next(m for m in self.muscles() if m.name == name)
        return coupling.read(h, self.data.ptr)

    def muscle_force(self, name) -> float:
        return self.muscle_reading(name).force

    def set_stimulation(self, name, u) -> None:
        h = next(m for m in self.muscles() if m.name == name)
        self.data.ctrl[h.state_id] = u

    def initialize_muscles(self, activation=0.0) -> None:
        coupling.initialize(self.model.ptr, self.data.ptr, activation=activation)
        for h in self.muscles():
            self.data.ctrl[h.state_id] = activation


class MuscleTask(base.Task):
    """Actions are stimulations (delayed here); observations include muscle states."""

    muscles: tuple[str, ...] = ()
    joints: tuple[str, ...] = ()

    def __init__(self, *, delay: float = 0.050, random=None):
        super().__init__(random=random)
        self.delay = delay
        self._fifo = collections.deque()

    def action_spec(self, physics):
        n = len(self.muscles)
        return specs.BoundedArray(
            (n,),
            np.float64,
            np.zeros(n),
            np.ones(n),
            name=",".join(f"{m}_stimulation" for m in self.muscles),
        )

    def reset_delay(self, u0=0.0):
        """Fills the delay line with ``u0`` (one entry per control step of the delay)."""
        n = int(round(self.delay / CONTROL_TIMESTEP))
        self._fifo = collections.deque([np.full(len(self.muscles), u0)] * n)

    def before_step(self, action, physics):
        action = check_stimulation(np.asarray(action, dtype=float), name="action")
        self._fifo.append(action)
        delayed = self._fifo.popleft()
        for name, u in zip(self.muscles, delayed):
            physics.set_stimulation(name, float(u))

    def get_observation(self, physics):
        obs = collections.OrderedDict()
        obs["joint_angles"] = np.array([physics.named.data.qpos[j][0] for j in self.joints])
        obs["joint_velocities"] = np.array([physics.named.data.qvel[j][0] for j in self.joints])
        readings = [physics.muscle_reading(m) for m in self.muscles]
        obs["muscle_force"] = np.array([r.force for r in readings])
        obs["activation"] = np.array([r.activation for r in readings])
        obs["cc_length"] = np.array([r.cc_length for r in readings])
        obs["tendon_strain"] = np.array([r.tendon_strain for r in readings])
        return obs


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
