"""dm-control tasks of forearm-sim (installed as ``forearm_sim.tasks``).

Suite-style registry, as ``dm_control.suite``::

    from forearm_sim import tasks
    env = tasks.load("thumb_inertia_medium")

Every task's action is the neural stimulation in [0, 1] of each muscle (never the force
controls); the electromechanical delay is applied by the task. Observations are joint
angles and velocities and, per muscle, force, activation, CC length and tendon strain.
The environments step with ``legacy_step=False`` (the muscle step is taken inside
``mj_fwdActuation`` in any case, so a new stimulation reaches the first substep either
way; see :mod:`forearm_sim.coupling.callbacks`). The stimulations in flight (the delay line) are
part of the physics state (``act`` of ``<muscle>_delay``), so ``get_state``/``set_state``
and copies restore them. Importing the tasks leaves ``MUJOCO_GL`` alone.
"""

from __future__ import annotations

from forearm_sim.tasks import thumb, wrist
from forearm_sim.tasks.common import SUITE

ALL_TASKS = tuple(sorted(SUITE))

try:  # the gymnasium ids (forearm_sim/<TaskName>-v0), where the gym extra is installed
    import gymnasium  # noqa: F401
except ModuleNotFoundError:
    pass
else:
    from forearm_sim.tasks import gym as _gym

    _gym.register()


def load(
    task_name: str, task_kwargs=None, environment_kwargs=None, *, changes=None, muscle_file=None
):
    """Returns a dm_control Environment for a registered task.

    Args:
        changes: Muscle parameter name -> value (SI), applied to the task's muscle (the
            thumb's FPL, the wrist's ECRB) by
            :func:`forearm_sim.muscle.variation.with_changes`; or muscle name -> such a
            mapping, for each muscle named (e.g. ``{"ecu": {"delay": 0.0}}``).
        muscle_file: A muscle file (:mod:`forearm_sim.io.muscle_file`, e.g. a subject's
            estimated muscle) whose muscle replaces the task model's muscle of its name,
            geometry kept; ``changes`` apply on top.

    Raises:
        TypeError: ``changes`` (or a muscle's changes) is no mapping.
        ValueError: unknown task name, or an unknown or impossible parameter change
            or muscle name;
            a malformed ``muscle_file`` (InputFileError) or one whose muscle is not in
            the task's model (ParameterError).
    """
    if task_name not in SUITE:
        raise ValueError(f"unknown task {task_name!r}; choose one of {', '.join(ALL_TASKS)}")
    return SUITE[task_name](
        task_kwargs=task_kwargs or {}, environment_kwargs=environment_kwargs or {},
        changes=changes, muscle_file=muscle_file,
    )  # fmt: skip


__all__ = ["ALL_TASKS", "SUITE", "load", "thumb", "wrist"]
