"""Suite-wide checks over every registered dm-control task."""

import numpy as np
import pytest

from forearm_sim import tasks


@pytest.mark.parametrize("name", tasks.ALL_TASKS)
def test_task_specs_values_determinism_and_reset(name):
    env = tasks.load(name, task_kwargs={"random": 7})
    spec = env.action_spec()
    assert spec.shape == (1,) and np.all(spec.minimum == 0) and np.all(spec.maximum == 1)
    ts = env.reset()
    first_state = env.physics.data.act.copy()
    obs_spec = env.observation_spec()
    assert set(ts.observation) == set(obs_spec)
    for key, value in ts.observation.items():
        assert value.shape == obs_spec[key].shape and np.all(np.isfinite(value)), key
    rng = np.random.default_rng(0)
    actions = rng.uniform(0, 1, size=(40, 1))
    trace = []
    for a in actions:
        ts = env.step(a)
        assert np.isfinite(ts.reward) and 0 <= ts.reward <= 1
        for key, value in ts.observation.items():
            assert np.all(np.isfinite(value)), key
        trace.append(np.concatenate([v.ravel() for v in ts.observation.values()]))
    moved = env.physics.data.act.copy()
    assert not np.allclose(moved, first_state)
    # Same seed, same actions: the same episode.
    env2 = tasks.load(name, task_kwargs={"random": 7})
    env2.reset()
    again = [
        np.concatenate([v.ravel() for v in env2.step(a).observation.values()]) for a in actions
    ]
    np.testing.assert_array_equal(np.array(trace), np.array(again))
    # A reset after an episode restores a fresh episode exactly: every muscle state
    # (activation and CC length), the joints and the first observation.
    fresh = tasks.load(name, task_kwargs={"random": 7})
    ts_fresh = fresh.reset()
    env.task.random.seed(7)  # the reset's draws come from the task's own random state
    ts_reset = env.reset()
    np.testing.assert_array_equal(env.physics.data.act, fresh.physics.data.act)
    np.testing.assert_array_equal(env.physics.data.act, first_state)
    np.testing.assert_array_equal(env.physics.data.qpos, fresh.physics.data.qpos)
    np.testing.assert_array_equal(env.physics.data.qvel, fresh.physics.data.qvel)
    for key in ts_fresh.observation:
        np.testing.assert_array_equal(ts_reset.observation[key], ts_fresh.observation[key])
    # ... and the episode after it is the fresh one's, step for step.
    again = [np.concatenate([v.ravel() for v in env.step(a).observation.values()]) for a in actions]
    np.testing.assert_array_equal(np.array(trace), np.array(again))


def test_actions_are_stimulations_never_forces():
    env = tasks.load("thumb_inertia_medium")
    env.reset()
    with pytest.raises(ValueError, match=r"action must be finite and within \[0, 1\]"):
        env.step(np.array([2.0]))


def test_unknown_task():
    with pytest.raises(ValueError, match="unknown task 'nope'"):
        tasks.load("nope")


def test_stimulation_is_delayed_by_the_electromechanical_delay():
    env = tasks.load("thumb_inertia_medium", task_kwargs={"random": 1})
    env.reset()
    for _ in range(9):  # 45 ms < 50 ms delay
        ts = env.step(np.array([1.0]))
    assert ts.observation["activation"][0] == 0.0
    for _ in range(3):
        ts = env.step(np.array([1.0]))
    assert ts.observation["activation"][0] > 0.0
