"""The tasks as Gymnasium environments (``pip install "forearm-sim[gym]"``).

Importing :mod:`forearm_sim.tasks` with Gymnasium installed registers one id per task,
``forearm_sim/<TaskName>-v0`` (:data:`IDS`), so::

    import gymnasium
    import forearm_sim.tasks  # registers the ids

    env = gymnasium.make("forearm_sim/WristPosture-v0")
    vec = gymnasium.make_vec("forearm_sim/WristPosture-v0", num_envs=4,
                             vectorization_mode="async")

(``gymnasium.make("forearm_sim.tasks:forearm_sim/WristPosture-v0")`` imports the module
itself.) A thin adapter of the dm_control environment rather than shimmy's bridge:
the same dm_control ``Environment`` steps underneath, so the observation is the task's
own ordered dict of float64 arrays (a :class:`gymnasium.spaces.Dict`; wrap it in
:class:`gymnasium.wrappers.FlattenObservation` for a flat vector), the action is one
stimulation in [0, 1] per muscle, and the episode ends by the task's time limit
(``truncated``; no task terminates). ``reset(seed=...)`` seeds the task's own random
state (the target posture of ``wrist_posture``). ``render_mode="rgb_array"`` renders the
model's named cameras (``camera=``; MuJoCo needs a GL backend: without a display and
without ``MUJOCO_GL`` the import of :mod:`forearm_sim.tasks` chooses ``egl`` or ``osmesa``).
"""

from __future__ import annotations

import gymnasium
import numpy as np
from gymnasium import spaces

from forearm_sim.tasks.common import CONTROL_TIMESTEP, SUITE


def env_id(task_name: str) -> str:
    """``thumb_inertia_medium`` -> ``forearm_sim/ThumbInertiaMedium-v0``."""
    return "forearm_sim/" + "".join(w.capitalize() for w in task_name.split("_")) + "-v0"


IDS = {env_id(name): name for name in sorted(SUITE)}
"""Gymnasium id -> task name."""


def _space(spec) -> spaces.Box:
    low = getattr(spec, "minimum", -np.inf)
    high = getattr(spec, "maximum", np.inf)
    return spaces.Box(
        low=np.broadcast_to(low, spec.shape).astype(spec.dtype),
        high=np.broadcast_to(high, spec.shape).astype(spec.dtype),
        shape=spec.shape,
        dtype=spec.dtype,
    )


class TaskEnv(gymnasium.Env):
    """One forearm-sim task as a :class:`gymnasium.Env`.

    Args:
        task_name: A name of :data:`forearm_sim.tasks.ALL_TASKS`.
        render_mode: None or ``"rgb_array"``.
        camera: Name of the model camera to render (default: the model's first).
        width, height: Image size, pixels.
        task_kwargs, environment_kwargs, changes, muscle_file: As
            :func:`forearm_sim.tasks.load`.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": round(1.0 / CONTROL_TIMESTEP)}

    def __init__(
        self,
        task_name: str,
        render_mode: str | None = None,
        *,
        camera: str | None = None,
        width: int = 320,
        height: int = 240,
        task_kwargs=None,
        environment_kwargs=None,
        changes=None,
        muscle_file=None,
    ):
        from forearm_sim import tasks

        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self._env = tasks.load(
            task_name, task_kwargs, environment_kwargs, changes=changes, muscle_file=muscle_file
        )
        self.task_name = task_name
        self.render_mode = render_mode
        model = self._env.physics.model
        cameras = [model.id2name(i, "camera") for i in range(model.ncam)]
        if camera is not None and camera not in cameras:
            raise ValueError(f"camera: the model has no camera {camera!r} (it has {cameras})")
        self._camera = camera if camera is not None else (0 if model.ncam else -1)
        self._size = (int(height), int(width))
        self.observation_space = spaces.Dict(  # in the task's order, as its observations
            {key: _space(spec) for key, spec in self._env.observation_spec().items()},
            sort_keys=False,
        )
        self.action_space = _space(self._env.action_spec())

    @property
    def dm_env(self):
        """The dm_control environment underneath."""
        return self._env

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        if seed is not None:
            # A seed below 2**32 seeds the task as tasks.load(..., task_kwargs={"random":
            # seed}) does; a larger one (Gymnasium allows any) through a SeedSequence.
            self._env.task.random.seed(
                seed if seed < 2**32 else np.random.SeedSequence(seed).generate_state(4)
            )
        ts = self._env.reset()
        self._ended = False
        return self._observation(ts), {}

    def step(self, action):
        if getattr(self, "_ended", True):
            raise RuntimeError(
                f"{self.task_name}: call reset() before step() "
                + ("(the episode ended)" if hasattr(self, "_ended") else "(no episode yet)")
            )
        ts = self._env.step(action)
        self._ended = ts.last()
        truncated = ts.last() and ts.discount != 0.0
        terminated = ts.last() and ts.discount == 0.0
        return self._observation(ts), float(ts.reward), terminated, truncated, {}

    def render(self):
        if self.render_mode is None:
            return None
        height, width = self._size
        return render(self._env.physics, height=height, width=width, camera_id=self._camera)

    def close(self):
        self._env.close()

    @staticmethod
    def _observation(ts):
        return {key: np.asarray(value) for key, value in ts.observation.items()}


_GL_FAILURE: list[str] = []  # the first failed GL context's message, for every later try


def render(physics, **kwargs) -> np.ndarray:
    """``physics.render(**kwargs)``, with a missing GL backend raised as a RuntimeError
    that says how to choose one, at every try: MuJoCo aborts the process
    (``__cxa_guard_acquire detected recursive initialization``) when it is asked for a
    context again after one failed, so a failure is not tried again.

    Raises:
        RuntimeError: MuJoCo could not make a GL context (no display and no working
            ``MUJOCO_GL=egl``/``osmesa``).
    """
    import os

    import mujoco

    from forearm_sim import tasks

    if _GL_FAILURE:
        raise RuntimeError(_GL_FAILURE[0])
    try:
        return physics.render(**kwargs)
    except Exception as exc:
        # MuJoCo's own (no context), PyOpenGL's (a backend whose library is missing) or
        # dm_control's with MUJOCO_GL=disable.
        if not (
            isinstance(exc, mujoco.FatalError)
            or type(exc).__module__.startswith("OpenGL")
            or str(exc).startswith("No OpenGL rendering backend")
        ):
            raise
        gl = os.environ.get("MUJOCO_GL", "<unset>")
        choice = f" ({tasks._GL_CHOICE})" if tasks._GL_CHOICE else ""
        _GL_FAILURE.append(
            f"rendering needs an OpenGL backend: MUJOCO_GL={gl}{choice} gave "
            f"{str(exc).rstrip('.')}. Without "
            "a display set MUJOCO_GL=egl (a GPU's EGL, or Mesa's on the CPU) or "
            "MUJOCO_GL=osmesa (software) before importing dm_control or forearm_sim.tasks; "
            "this process cannot render (MuJoCo aborts at a second try)"
        )
        raise RuntimeError(_GL_FAILURE[0]) from exc


def register() -> None:
    """Registers every task's id with Gymnasium (idempotent)."""
    for gym_id, name in IDS.items():
        if gym_id not in gymnasium.registry:
            gymnasium.register(
                gym_id,
                entry_point="forearm_sim.tasks.gym:TaskEnv",
                kwargs={"task_name": name},
            )
