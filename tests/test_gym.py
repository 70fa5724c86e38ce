"""The tasks as Gymnasium environments: ids, checker, vector envs, seeding, rendering."""

import os
import re
import subprocess
import sys
import tempfile
import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from forearm_sim import tasks
from forearm_sim.tasks import gym as fgym


def test_every_task_has_an_id():
    assert sorted(fgym.IDS.values()) == sorted(tasks.ALL_TASKS)
    assert fgym.IDS["forearm_sim/WristPosture-v0"] == "wrist_posture"
    for gym_id in fgym.IDS:
        assert gym_id in gymnasium.registry


@pytest.mark.parametrize("gym_id", sorted(fgym.IDS))
def test_gymnasium_env_checker_passes(gym_id):
    env = gymnasium.make(gym_id)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        # The observations are physical quantities without finite bounds (dm_control's
        # specs are unbounded too); the checker says so for every key.
        warnings.filterwarnings("ignore", message=".*Box observation space m(in|ax)imum")
        check_env(env.unwrapped, skip_render_check=True)
    env.close()


def _episode(env, actions, seed):
    obs, _ = env.reset(seed=seed)
    out = [np.concatenate([v.ravel() for v in obs.values()])]
    for a in actions:
        obs, reward, terminated, truncated, _ = env.step(a)
        out.append(np.concatenate([[reward], *(v.ravel() for v in obs.values())]))
    return np.concatenate(out)


def test_a_gymnasium_episode_is_the_dm_control_episode():
    actions = np.random.default_rng(0).uniform(0, 1, size=(30, 5))
    env = gymnasium.make("forearm_sim/WristPosture-v0")
    got = _episode(env, actions, seed=11)
    dm = tasks.load("wrist_posture", task_kwargs={"random": 11})
    ts = dm.reset()
    want = [np.concatenate([v.ravel() for v in ts.observation.values()])]
    for a in actions:
        ts = dm.step(a)
        want.append(np.concatenate([[ts.reward], *(v.ravel() for v in ts.observation.values())]))
    np.testing.assert_array_equal(got, np.concatenate(want))
    # The seed draws the target: the same seed, the same target; another, another.
    first = env.reset(seed=3)[0]["target"]
    assert np.array_equal(env.reset(seed=3)[0]["target"], first)
    assert not np.array_equal(env.reset(seed=4)[0]["target"], first)


def test_the_time_limit_truncates_and_nothing_terminates():
    env = gymnasium.make("forearm_sim/ThumbInertiaSmall-v0")
    env.reset(seed=0)
    n, terminated, truncated = 0, False, False
    while not (terminated or truncated):
        _, _, terminated, truncated, _ = env.step(np.array([0.5]))
        n += 1
    assert truncated and not terminated
    assert n == 100  # the task's 0.5 s of 5 ms control steps


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_vector_envs_step_each_env_as_it_steps_alone(mode):
    actions = np.random.default_rng(1).uniform(0, 1, size=(12, 2, 5))
    vec = gymnasium.make_vec("forearm_sim/WristPosture-v0", num_envs=2, vectorization_mode=mode)
    try:
        obs, _ = vec.reset(seed=[5, 6])
        rows = [[np.concatenate([obs[k][i] for k in obs]) for i in range(2)]]
        for a in actions:
            obs, reward, *_ = vec.step(a)
            rows.append(
                [np.concatenate([[reward[i]], *(obs[k][i] for k in obs)]) for i in range(2)]
            )
    finally:
        vec.close()
    for i, seed in enumerate((5, 6)):
        alone = _episode(gymnasium.make("forearm_sim/WristPosture-v0"), actions[:, i], seed)
        np.testing.assert_array_equal(np.concatenate([r[i] for r in rows]), alone)


def test_an_unknown_camera_or_render_mode_is_refused():
    with pytest.raises(ValueError, match=r"no camera 'top' \(it has \['dorsal', 'radial'\]\)"):
        fgym.TaskEnv("wrist_posture", camera="top")
    with pytest.raises(ValueError, match="render_mode must be None or 'rgb_array'"):
        fgym.TaskEnv("wrist_posture", render_mode="human")


RENDER = """
import gymnasium
import forearm_sim.tasks
from gymnasium.utils.env_checker import check_env
import warnings
warnings.simplefilter("ignore")
for gym_id, camera in (("forearm_sim/ThumbInertiaMedium-v0", "side"),
                       ("forearm_sim/WristPosture-v0", "dorsal"),
                       ("forearm_sim/WristPosture-v0", "radial")):
    env = gymnasium.make(gym_id, render_mode="rgb_array", camera=camera, width=64, height=48)
    check_env(env.unwrapped)
    env.reset(seed=0)
    image = env.render()
    print(gym_id, camera, image.shape, int(image.max()))
"""


def test_every_camera_renders_headless_where_egl_or_osmesa_is_available(gl_backend):
    out = subprocess.run(
        [sys.executable, "-c", RENDER], env={**os.environ, "MUJOCO_GL": gl_backend},
        capture_output=True, text=True, cwd=tempfile.gettempdir(),
    )  # fmt: skip
    assert out.returncode == 0, out.stderr  # a GL context works here: any failure is ours
    lines = out.stdout.strip().splitlines()
    assert len(lines) == 3
    for line in lines:
        assert "(48, 64, 3)" in line and int(line.rsplit(" ", 1)[1]) > 0, line  # not black


def test_without_a_gl_backend_render_raises_naming_mujoco_gl():
    code = """
import gymnasium, forearm_sim.tasks
env = gymnasium.make("forearm_sim/ThumbInertiaMedium-v0", render_mode="rgb_array")
env.reset(seed=0)
try:
    env.render()
except RuntimeError as exc:
    print("refused:", exc)
"""
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "DISPLAY")}
    out = subprocess.run(
        [sys.executable, "-c", code], env={**env, "MUJOCO_GL": "glfw"},
        capture_output=True, text=True, cwd=tempfile.gettempdir(),
    )  # fmt: skip
    assert out.returncode == 0, out.stderr  # a Python error, not an abort
    assert "refused: rendering needs an OpenGL backend: MUJOCO_GL=glfw" in out.stdout
    assert "MUJOCO_GL=egl" in out.stdout


def _headless(**extra):
    """The environment of a machine without a display or MUJOCO_GL, with ``extra``."""
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "DISPLAY")}
    return {**env, **extra}


def _python(code, env):
    return subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True,
        cwd=tempfile.gettempdir(), timeout=300,
    )  # fmt: skip


def test_importing_the_tasks_without_a_display_is_quiet():
    # dm_control chose GLFW, which printed "GLFWError: (65550) b'X11: The DISPLAY
    # environment variable is missing'" at every import.
    out = _python("import forearm_sim.tasks", _headless())
    assert out.returncode == 0, out.stderr
    assert "GLFW" not in out.stderr and out.stderr == "", out.stderr


CHECK_AND_RENDER = """
import os, warnings
import gymnasium, forearm_sim.tasks
from gymnasium.utils.env_checker import check_env
warnings.simplefilter("ignore")
env = gymnasium.make("forearm_sim/WristPosture-v0", render_mode="rgb_array", width=64, height=48)
check_env(env.unwrapped)  # renders, twice
env.reset(seed=0)
print(os.environ["MUJOCO_GL"], env.render().shape, env.render().shape)
"""


def test_without_mujoco_gl_or_a_display_a_working_backend_is_chosen(gl_backend):
    """check_env renders twice: without MUJOCO_GL MuJoCo aborted the process (exit 134,
    ``__cxa_guard_acquire detected recursive initialization``) at the second."""
    out = _python(CHECK_AND_RENDER, _headless())
    assert out.returncode == 0, out.stderr  # EGL or OSMesa works here (gl_backend)
    assert out.stdout.split()[0] in ("egl", "osmesa")
    assert out.stdout.strip().endswith("(48, 64, 3) (48, 64, 3)"), out.stdout


RENDER_TWICE = """
import gymnasium, forearm_sim.tasks
from gymnasium.utils.env_checker import check_env
env = gymnasium.make("forearm_sim/ThumbInertiaMedium-v0", render_mode="rgb_array")
env.reset(seed=0)
for _ in range(2):
    try:
        env.render()
    except RuntimeError as exc:
        print("refused:", exc)
try:
    check_env(env.unwrapped)
except RuntimeError as exc:
    print("check_env refused:", exc)
"""


@pytest.mark.parametrize(
    ("env", "gave"),
    [
        ({"MUJOCO_GL": "glfw"}, "MUJOCO_GL=glfw gave "),  # the user's choice: no display
        (
            {"MUJOCO_EGL_DEVICE_ID": "99"},
            "MUJOCO_GL=disable (chosen by forearm_sim.tasks "
            "without a display; egl failed: MUJOCO_EGL_DEVICE_ID must be an integer",
        ),
    ],
)
def test_a_failed_render_raises_every_time_and_never_aborts(env, gave):
    out = _python(RENDER_TWICE, _headless(**env))
    assert out.returncode == 0, out.stderr  # not 134: MuJoCo's abort at the second try
    lines = out.stdout.strip().splitlines()
    assert len(lines) == 3, out.stdout
    assert all("rendering needs an OpenGL backend: " + gave in line for line in lines), lines
    assert lines[0].startswith("refused:") and lines[2].startswith("check_env refused:")


def test_seeds_beyond_32_bits_and_steps_out_of_an_episode():
    env = gymnasium.make("forearm_sim/WristPosture-v0").unwrapped
    with pytest.raises(RuntimeError, match=r"wrist_posture: call reset\(\) before step\(\)"):
        env.step(np.zeros(5))
    big = env.reset(seed=2**40)[0]["target"]  # Gymnasium allows any non-negative seed
    assert np.array_equal(env.reset(seed=2**40)[0]["target"], big)
    env.reset(seed=0)
    truncated = False
    while not truncated:
        truncated = env.step(np.zeros(5))[3]
    with pytest.raises(RuntimeError, match=r"\(the episode ended\)"):
        env.step(np.zeros(5))  # dm_env would start a new episode with reward None
    env.reset(seed=0)
    env.step(np.zeros(5))


@pytest.mark.parametrize(
    ("action", "dtype"),
    [
        (np.array([0.5 + 0.5j]), "complex128"),  # float() would drop the imaginary part
        (np.array(["0.5"]), "<U3"),  # float() would parse it
        (np.array([True]), "bool"),
        (np.array([0.5], dtype=object), "object"),
    ],
)
def test_an_action_of_no_real_numbers_is_refused_naming_its_dtype(action, dtype):
    env = gymnasium.make("forearm_sim/ThumbInertiaMedium-v0")
    env.reset(seed=0)
    message = f"action: stimulations must be real numbers (float or int), got dtype {dtype}"
    with pytest.raises(TypeError, match=re.escape(message)):
        env.step(action)
    dm = tasks.load("thumb_inertia_medium")
    dm.reset()
    with pytest.raises(TypeError, match=re.escape(message)):  # the dm_control task too
        dm.step(action)
    env.step(np.array([1]))  # whole numbers are real numbers
