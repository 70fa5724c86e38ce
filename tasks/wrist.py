"""Wrist tasks with ECRB: the torque-motor quick stretch and the stimulation protocol.

* ``wrist_stretch``: deviation locked at neutral; the flexion motor stretches ECRB by
  10 deg in 100 ms every 0.5 s; reward: ECRB extension torque within 0.03 N m of 0.3 N m
  (margin 0.3 N m).
* ``wrist_stimulation``: both axes locked at neutral (the transducer set-up); reward:
  extension torque at the dorsal transducer within 0.1 N m of 1.0 N m (margin 1 N m).
"""

from __future__ import annotations

import math

import numpy as np
from dm_control.utils import rewards

from forearm_sim import models as mjcf
from forearm_sim.coupling.simulation import WRIST_REFERENCE
from forearm_sim.geometry.modelgen import DEVIATION_TRANSDUCER, EXTENSION_TRANSDUCER
from forearm_sim.muscle import reconstruction as rc
from forearm_sim.muscle.musculotendon import Musculotendon
from forearm_sim.muscle.scaling import ecrb
from forearm_sim.muscle.variation import with_changes
from forearm_sim.tasks.common import (
    MusclePhysics,
    MuscleTask,
    add_delay_lines,
    environment,
    register,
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
                self.extension_torque() / EXTENSION_TRANSDUCER,
                self.deviation_torque() / DEVIATION_TRANSDUCER,
            ]
        )

    def ecrb_extension_torque(self) -> float:
        return self.muscle_force("ecrb") * rc.ECRB_EXTENSION_MOMENT_ARM


def make_physics(*, changes=None) -> Physics:
    """The wrist physics with ECRB's delay line; ``changes``: ECRB parameter name ->
    value (:func:`forearm_sim.muscle.variation.with_changes`)."""
    import mujoco

    muscle = Musculotendon(ecrb(), "isometric")
    if changes:
        muscle = with_changes(muscle, changes)
    spec = mujoco.MjSpec.from_file(str(mjcf.path(mjcf.WRIST)))
    add_delay_lines(spec, {"ecrb": muscle})
    physics = Physics.from_xml_string(spec.to_xml())
    physics.attach_muscles({"ecrb": muscle}, WRIST_REFERENCE)
    return physics


def _lock(physics, name):
    mjcf.set_lock(physics.model.ptr, physics.data.ptr, name, active=True, angle=0.0)


class Stretch(MuscleTask):
    muscles = ("ecrb",)
    joints = ("flexion", "deviation")
    hold_torque = 0.3
    period, amplitude, ramp = 0.5, math.radians(10.0), 0.100

    def initialize_episode(self, physics):
        model = physics.model.ptr
        mjcf.set_servo(model, "flexion_motor", kp=2000.0, inertia=rc.WRIST_HAND_INERTIA)
        mjcf.enable_motor(model)
        _lock(physics, "deviation_lock")
        physics.initialize_muscles(0.13)
        self.reset_delay(physics, 0.13)
        super().initialize_episode(physics)

    def before_step(self, action, physics):
        phase = physics.data.time % self.period
        s = min(max((phase - 0.2) / self.ramp, 0.0), 1.0) if phase >= 0.2 else 0.0
        physics.named.data.ctrl["flexion_motor"] = self.amplitude * s
        super().before_step(action, physics)

    def get_reward(self, physics):
        return rewards.tolerance(
            physics.ecrb_extension_torque(),
            bounds=(self.hold_torque - 0.03, self.hold_torque + 0.03),
            margin=0.3,
        )


class Stimulation(MuscleTask):
    muscles = ("ecrb",)
    joints = ("flexion", "deviation")
    target = 1.0

    def initialize_episode(self, physics):
        _lock(physics, "flexion_lock")
        _lock(physics, "deviation_lock")
        physics.initialize_muscles(0.0)
        self.reset_delay(physics, 0.0)
        super().initialize_episode(physics)

    def get_observation(self, physics):
        obs = super().get_observation(physics)
        obs["transducer_forces"] = physics.transducer_forces()
        return obs

    def get_reward(self, physics):
        return rewards.tolerance(
            physics.extension_torque(), bounds=(self.target - 0.1, self.target + 0.1), margin=1.0
        )


@register("wrist_stretch")
def stretch(task_kwargs, environment_kwargs, changes=None):
    task = Stretch(**task_kwargs)
    physics = make_physics(changes=changes)
    return environment(physics, task, environment_kwargs, time_limit=2.0)


@register("wrist_stimulation")
def stimulation(task_kwargs, environment_kwargs, changes=None):
    task = Stimulation(**task_kwargs)
    physics = make_physics(changes=changes)
    return environment(physics, task, environment_kwargs, time_limit=1.5)
