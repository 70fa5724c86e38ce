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
and copies restore them. On Linux without a display and without ``MUJOCO_GL``, importing
the tasks (before dm_control) sets ``MUJOCO_GL`` to ``egl``, else ``osmesa``, else
``disable`` (see :func:`_choose_gl_backend`); a ``MUJOCO_GL`` of the user's is kept.
"""

from __future__ import annotations

import os
import sys


def _choose_gl_backend() -> str:
    """Sets ``MUJOCO_GL`` where it is unset and no display can be had, before dm_control
    reads it (at the import of its render module); returns a note on the choice for the
    render error's message ("" where nothing was chosen).

    Without it dm_control picks GLFW, which prints a GLFWError at import and cannot make
    a context, and MuJoCo aborts the process at the second failed try. EGL comes first:
    Mesa's runs on the CPU, no GPU needed; its display is made at the import, so one that
    fails is seen here. OSMesa's import succeeds without its library, hence the look-up.
    """
    env = os.environ
    if (
        "MUJOCO_GL" in env
        or "dm_control._render" in sys.modules  # chosen already
        or not sys.platform.startswith("linux")
        or env.get("DISPLAY")
        or env.get("WAYLAND_DISPLAY")
    ):
        return ""
    from ctypes.util import find_library

    platform = env.get("PYOPENGL_PLATFORM")  # EGL's and OSMesa's imports set it
    failed = []
    for gl in ("egl", "osmesa"):
        # PyOpenGL keeps the platform of its first import: OSMesa only where EGL failed
        # before it imported PyOpenGL.
        if gl == "osmesa" and ("OpenGL" in sys.modules or not find_library("OSMesa")):
            break
        env["MUJOCO_GL"] = gl
        try:
            import dm_control._render  # noqa: F401

            return "; ".join(["chosen by forearm_sim.tasks without a display", *failed])
        except Exception as exc:  # a missing library, no EGL device, ...
            failed.append(f"{gl} failed: {str(exc).rstrip('.')}")
            if platform is None:
                env.pop("PYOPENGL_PLATFORM", None)
            else:
                env["PYOPENGL_PLATFORM"] = platform
    env["MUJOCO_GL"] = "disable"  # render() raises, saying why
    import dm_control._render  # noqa: F401, F811

    return "; ".join(["chosen by forearm_sim.tasks without a display", *failed])


_GL_CHOICE = _choose_gl_backend()

from forearm_sim.tasks import thumb, wrist  # noqa: E402 (after the GL backend's choice)
from forearm_sim.tasks.common import SUITE  # noqa: E402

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
