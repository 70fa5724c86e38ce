"""Wrist tasks with the wrist's muscles (ECRB): the torque-motor quick stretch and the
stimulation protocol. The action is one stimulation per wrist muscle of the registry.

* ``wrist_stretch``: deviation locked at neutral; the flexion motor stretches ECRB by
  10 deg in 100 ms every 0.5 s; reward: ECRB extension torque within 0.03 N m of 0.3 N m
  (margin 0.3 N m).
* ``wrist_stimulation``: both axes locked at neutral (the transducer set-up); reward:
  extension torque at the dorsal transducer within 0.1 N m of 1.0 N m (margin 1 N m).
* ``wrist_posture``: the free wrist, every muscle relaxed at neutral; each episode draws
  a target posture uniformly within flexion ±40 deg and deviation -15 (radial) to 25
  (ulnar) deg, to reach and hold. Reward: dm_control's ``rewards.tolerance`` of the
  angular distance to the target (the norm of the flexion and deviation errors), 1 within
  5 deg, falling with a Gaussian to 0.1 at 30 deg beyond. Observations add the target
  and every muscle's musculotendon length.
"""

from __future__ import annotations

import math

import numpy as np

from forearm_sim import models as mjcf
from forearm_sim import registry, thesis
from forearm_sim.coupling.simulation import attach_muscles, model_muscles
from forearm_sim.muscle import reconstruction
from forearm_sim.tasks.common import (
    MusclePhysics,
    MuscleTask,
    add_delay_lines,
    environment,
    register,
    tolerance,
)


class Physics(MusclePhysics):
    """Wrist physics with physically named accessors."""

    def flexion_angle(self) -> float:
        return float(self.named.data.qpos["flexion"][0])

    def deviation_angle(self) -> float:
        return float(self.named.data.qpos["deviation"][0])

    def extension_torque(self) -> float:
        """Extension torque held by the flexion lock or motor, N m."""
        return float(self.named.data.qfrc_constraint["flexion"][0])

    def deviation_torque(self) -> float:
        """Radial-deviation torque held by the deviation lock, N m."""
        return float(self.named.data.qfrc_constraint["deviation"][0])

    def transducer_forces(self) -> np.ndarray:
        """Forces on the dorsal (5.5 cm) and radial (6.7 cm) transducers, N."""
        return np.array(
            [
                self.extension_torque() / thesis.EXTENSION_TRANSDUCER_DISTANCE,
                self.deviation_torque() / thesis.DEVIATION_TRANSDUCER_DISTANCE,
            ]
        )

    def muscle_extension_torque(self, name: str) -> float:
        """Extension torque of one muscle's force, N m (force x its moment arm about
        flexion; an extensor's is positive)."""
        # -F dL/dθ about flexion: the path's radius, the sign the tendon Jacobian's.
        arm = mjcf.moment_arms(self.model.ptr, self.data.ptr, name)["flexion"]
        return self.muscle_force(name) * math.copysign(registry.muscle(name).moment_arm(), arm)


MUSCLES = registry.names(registry.Model.WRIST)
"""The wrist's muscles: every task's action is one stimulation per muscle."""


def make_physics(*, changes=None, muscle_file=None) -> Physics:
    """The wrist physics with its muscles' delay lines; ``changes``: parameter name ->
    value (:func:`forearm_sim.muscle.variation.with_changes`) for ECRB, or muscle name ->
    such a mapping (:func:`~forearm_sim.coupling.simulation.model_muscles`); ``muscle_file``:
    a muscle file whose muscle replaces the wrist muscle of its name, geometry kept
    (:func:`forearm_sim.coupling.simulation.model_muscles`)."""
    import mujoco

    muscles = model_muscles(
        registry.Model.WRIST, changes=changes, changed="ecrb", muscle_file=muscle_file
    )
    spec = mujoco.MjSpec.from_file(str(mjcf.path(mjcf.WRIST)))
    add_delay_lines(spec, muscles)
    physics = Physics.from_xml_string(spec.to_xml())
    attach_muscles(physics.model.ptr, muscles)
    return physics


def _lock(physics, name):
    mjcf.set_lock(physics.model.ptr, physics.data.ptr, name, active=True, angle=0.0)


class Stretch(MuscleTask):
    muscles = MUSCLES
    joints = ("flexion", "deviation")
    hold_torque = 0.3
    period, amplitude, ramp = 0.5, math.radians(10.0), 0.100

    def initialize_episode(self, physics):
        model = physics.model.ptr
        mjcf.set_servo(model, "flexion_motor", kp=2000.0, inertia=reconstruction.WRIST_HAND_INERTIA)
        mjcf.enable_motor(model)
        _lock(physics, "deviation_lock")
        # ECRB holds (the thesis's stretch); the other muscles start relaxed.
        hold = {"ecrb": 0.13}
        physics.initialize_muscles(hold)
        self.reset_delay(physics, hold)
        super().initialize_episode(physics)

    def before_step(self, action, physics):
        phase = physics.data.time % self.period
        s = min(max((phase - 0.2) / self.ramp, 0.0), 1.0) if phase >= 0.2 else 0.0
        physics.named.data.ctrl["flexion_motor"] = self.amplitude * s
        super().before_step(action, physics)

    def get_reward(self, physics):
        return tolerance(
            physics.muscle_extension_torque("ecrb"),
            bounds=(self.hold_torque - 0.03, self.hold_torque + 0.03),
            margin=0.3,
        )


class Stimulation(MuscleTask):
    muscles = MUSCLES
    joints = ("flexion", "deviation")
    target = 1.0

    def initialize_episode(self, physics):
        _lock(physics, "flexion_lock")
        _lock(physics, "deviation_lock")
        physics.initialize_muscles(0.0)
        self.reset_delay(physics, 0.0)
        super().initialize_episode(physics)

    def add_observations(self, physics, readings, obs):
        obs["transducer_forces"] = physics.transducer_forces()

    def get_reward(self, physics):
        return tolerance(
            physics.extension_torque(), bounds=(self.target - 0.1, self.target + 0.1), margin=1.0
        )


class Posture(MuscleTask):
    muscles = MUSCLES
    joints = ("flexion", "deviation")
    flexion_range = (math.radians(-40.0), math.radians(40.0))
    deviation_range = (math.radians(-15.0), math.radians(25.0))
    within = math.radians(5.0)
    margin = math.radians(30.0)

    def __init__(self, random=None):
        super().__init__(random=random)
        self.target = np.zeros(2)  # neutral until the first episode draws one (specs)

    def initialize_episode(self, physics):
        self.target = np.array(
            [self.random.uniform(*self.flexion_range), self.random.uniform(*self.deviation_range)]
        )
        physics.initialize_muscles(0.0)
        self.reset_delay(physics, 0.0)
        super().initialize_episode(physics)

    def error(self, physics) -> float:
        """Angular distance from the target posture, rad."""
        flexion, deviation = self.joint_angles(physics) - self.target
        return math.hypot(flexion, deviation)

    def add_observations(self, physics, readings, obs):
        obs["target"] = self.target.copy()
        obs["mtu_length"] = readings.mtu_length

    def get_reward(self, physics):
        return tolerance(self.error(physics), bounds=(0.0, self.within), margin=self.margin)


@register("wrist_posture")
def posture(task_kwargs, environment_kwargs, changes=None, muscle_file=None):
    task = Posture(**task_kwargs)
    physics = make_physics(changes=changes, muscle_file=muscle_file)
    return environment(physics, task, environment_kwargs, time_limit=2.0)


@register("wrist_stretch")
def stretch(task_kwargs, environment_kwargs, changes=None, muscle_file=None):
    task = Stretch(**task_kwargs)
    physics = make_physics(changes=changes, muscle_file=muscle_file)
    return environment(physics, task, environment_kwargs, time_limit=2.0)


@register("wrist_stimulation")
def stimulation(task_kwargs, environment_kwargs, changes=None, muscle_file=None):
    task = Stimulation(**task_kwargs)
    physics = make_physics(changes=changes, muscle_file=muscle_file)
    return environment(physics, task, environment_kwargs, time_limit=1.5)
