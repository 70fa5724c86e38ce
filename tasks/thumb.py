"""Thumb IP joint tasks: the thesis's inertial loads and torque-motor stretches.

* ``thumb_inertia_small|medium|large``: flex the thumb against 50/100/200 g at 7 cm;
  reward: IP flexion within 5 deg of 60 deg (Gaussian margin of 60 deg), so reaching the
  target fast and staying there pays most.
* ``thumb_stretch``: the torque motor stretches FPL by 10 deg in 30 ms every 0.5 s from
  0.52 rad (Imed load as apparatus inertia); reward: FPL torque within 0.05 N m of
  0.75 N m (margin 0.5 N m).
"""

from __future__ import annotations

import math

import numpy as np

from forearm_sim import models as mjcf
from forearm_sim import registry, thesis
from forearm_sim.coupling.simulation import attach_muscles, model_muscles
from forearm_sim.tasks.common import (
    MusclePhysics,
    MuscleTask,
    add_delay_lines,
    environment,
    register,
    tolerance,
)

TARGET = math.radians(60.0)
MUSCLES = registry.names(registry.Model.THUMB)
"""The thumb's muscles (FPL): the action is one stimulation per muscle."""


class Physics(MusclePhysics):
    """Thumb physics with physically named accessors."""

    def ip_angle(self) -> float:
        """IP flexion, rad."""
        return float(self.named.data.qpos["ip"][0])

    def ip_velocity(self) -> float:
        """IP angular velocity, rad/s."""
        return float(self.named.data.qvel["ip"][0])

    def fpl_torque(self) -> float:
        """FPL flexion torque about the IP axis, N m (force x 8.6 mm)."""
        (name,) = MUSCLES
        return self.muscle_force(name) * registry.muscle(name).moment_arm()

    def motor_torque(self) -> float:
        return float(np.ravel(self.named.data.actuator_force["ip_motor"])[0])


def make_physics(load: str, *, changes=None, muscle_file=None) -> Physics:
    """The thumb physics with a load and its muscles' delay lines; ``changes``: FPL
    parameter name -> value (:func:`forearm_sim.muscle.variation.with_changes`);
    ``muscle_file``: a muscle file whose FPL replaces the registered one, geometry kept
    (:func:`forearm_sim.coupling.simulation.model_muscles`)."""
    muscles = model_muscles("thumb", changes=changes, muscle_file=muscle_file)
    spec = mjcf.thumb_spec(load=load)
    add_delay_lines(spec, muscles)
    physics = Physics.from_xml_string(spec.to_xml())
    attach_muscles(physics.model.ptr, muscles)
    return physics


class Inertia(MuscleTask):
    muscles = MUSCLES
    joints = ("ip",)

    def initialize_episode(self, physics):
        physics.named.data.qpos["ip"] = self.random.uniform(0.0, math.radians(2.0))
        physics.named.data.qvel["ip"] = 0.0
        physics.initialize_muscles(0.0)
        self.reset_delay(physics, 0.0)
        super().initialize_episode(physics)

    def get_reward(self, physics):
        return tolerance(
            physics.ip_angle(),
            bounds=(TARGET - math.radians(5), TARGET + math.radians(5)),
            margin=TARGET,
        )


class Stretch(MuscleTask):
    """Hold 0.75 N m while the motor stretches FPL (10 deg in 30 ms every 0.5 s)."""

    muscles = MUSCLES
    joints = ("ip",)
    hold_torque = 0.75
    period, amplitude, ramp = 0.5, math.radians(10.0), 0.030

    def initialize_episode(self, physics):
        model = physics.model.ptr
        inertia = mjcf.LOADS["medium"] * thesis.LOAD_BAR_RADIUS**2 + thesis.DISTAL_PHALANX_INERTIA
        mjcf.set_servo(model, "ip_motor", kp=100.0, inertia=inertia)
        mjcf.enable_motor(model)
        physics.named.data.qpos["ip"] = thesis.FPL_OPTIMAL_ANGLE
        physics.initialize_muscles(0.5)
        self.reset_delay(physics, 0.5)
        super().initialize_episode(physics)

    def before_step(self, action, physics):
        phase = physics.data.time % self.period
        s = min(max((phase - 0.25) / self.ramp, 0.0), 1.0) if phase >= 0.25 else 0.0
        physics.named.data.ctrl["ip_motor"] = thesis.FPL_OPTIMAL_ANGLE - self.amplitude * s
        super().before_step(action, physics)

    def add_observations(self, physics, readings, obs):
        obs["motor_torque"] = np.array([physics.motor_torque()])

    def get_reward(self, physics):
        return tolerance(
            physics.fpl_torque(),
            bounds=(self.hold_torque - 0.05, self.hold_torque + 0.05),
            margin=0.5,
        )


def _inertia(load):
    def factory(task_kwargs, environment_kwargs, changes=None, muscle_file=None):
        task = Inertia(**task_kwargs)
        physics = make_physics(load, changes=changes, muscle_file=muscle_file)
        return environment(physics, task, environment_kwargs, time_limit=0.5)

    return factory


for _load in ("small", "medium", "large"):
    register(f"thumb_inertia_{_load}")(_inertia(_load))


@register("thumb_stretch")
def stretch(task_kwargs, environment_kwargs, changes=None, muscle_file=None):
    task = Stretch(**task_kwargs)
    physics = make_physics("medium", changes=changes, muscle_file=muscle_file)
    return environment(physics, task, environment_kwargs, time_limit=2.0)
