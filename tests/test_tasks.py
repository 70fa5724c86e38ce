"""Suite-wide checks over every registered dm-control task."""

import math
import os
import re
import subprocess
import sys
import tempfile

import mujoco
import numpy as np
import pytest

import forearm_sim as fs
from forearm_sim import tasks
from forearm_sim.tasks import wrist


@pytest.mark.parametrize("name", tasks.ALL_TASKS)
def test_task_specs_values_determinism_and_reset(name):
    env = tasks.load(name, task_kwargs={"random": 7})
    spec = env.action_spec()
    n = len(env.task.muscles)  # one stimulation per muscle: 1 thumb, 5 wrist
    assert spec.shape == (n,) and np.all(spec.minimum == 0) and np.all(spec.maximum == 1)
    ts = env.reset()
    first_state = env.physics.data.act.copy()
    obs_spec = env.observation_spec()
    assert set(ts.observation) == set(obs_spec)
    for key, value in ts.observation.items():
        assert value.shape == obs_spec[key].shape and np.all(np.isfinite(value)), key
    rng = np.random.default_rng(0)
    actions = rng.uniform(0, 1, size=(40, n))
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


@pytest.mark.parametrize("name", tasks.ALL_TASKS)
def test_specs_before_the_first_reset_are_the_specs_after_it(name):
    """As dm_control's suite checks: a wrapper (shimmy, our gymnasium adapter) reads the
    specs before any reset (wrist_posture raised AttributeError: no 'target')."""
    env = tasks.load(name, task_kwargs={"random": 7})
    obs, action = env.observation_spec(), env.action_spec()
    env.reset()
    after = env.observation_spec()
    assert list(obs) == list(after)
    for key, spec in obs.items():
        assert (spec.shape, spec.dtype, spec.name) == (after[key].shape, after[key].dtype, key)
    assert action == env.action_spec()


def test_actions_are_stimulations_never_forces():
    env = tasks.load("thumb_inertia_medium")
    env.reset()
    with pytest.raises(ValueError, match=r"action must be finite and within \[0, 1\]"):
        env.step(np.array([2.0]))


@pytest.mark.parametrize("action", [[0.9, 0.9], [0.1] * 7, 0.5, [[0.1] * 5]])
def test_an_action_of_the_wrong_shape_is_refused_naming_the_shape(action):
    """Five wrist muscles take five stimulations: a short action would leave three muscles
    at their old stimulation, a long one be cut (zip)."""
    env = tasks.load("wrist_posture")
    env.reset()
    shape = re.escape(str(np.shape(action)))
    with pytest.raises(ValueError, match=rf"action: expected shape \(5,\).*got shape {shape}"):
        env.step(action)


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


def test_the_task_delay_is_the_muscles_own():
    # The delay line belongs to the muscle's activation parameters: change the delay and
    # the task's line follows (30 ms = 6 control steps).
    env = tasks.load("thumb_inertia_medium", task_kwargs={"random": 1}, changes={"delay": 0.03})
    env.reset()
    assert env.physics.delay_line("fpl").size == 6
    for _ in range(5):  # 25 ms < 30 ms
        ts = env.step(np.array([1.0]))
    assert ts.observation["activation"][0] == 0.0
    ts = env.step(np.array([1.0]))
    ts = env.step(np.array([1.0]))
    assert ts.observation["activation"][0] > 0.0
    with pytest.raises(ValueError, match=r"delay 0.032 s is not a whole number of control"):
        tasks.load("thumb_inertia_medium", changes={"delay": 0.032})


def test_importing_the_tasks_keeps_the_users_mujoco_gl_and_leaves_a_display_to_glfw():
    # Without either the import chooses one (tests/test_gym.py).
    code = "import os, forearm_sim.tasks; print(os.environ.get('MUJOCO_GL', '<unset>'))"
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "DISPLAY")}
    for extra, expected in (({"DISPLAY": ":0"}, "<unset>"), ({"MUJOCO_GL": "glfw"}, "glfw")):
        run_env = {**env, **extra}
        out = subprocess.run(
            [sys.executable, "-c", code], env=run_env, capture_output=True, text=True,
            cwd=tempfile.gettempdir(),  # the installed package, not the source tree
        )  # fmt: skip
        assert out.returncode == 0, out.stderr
        assert out.stdout.strip() == expected


RENDER = """
from forearm_sim import tasks
env = tasks.load("thumb_inertia_medium")
env.reset()
image = env.physics.render(height=48, width=64, camera_id="side")
print(image.shape, int(image.max()))
"""


def test_a_task_renders_its_named_camera_headless(gl_backend):
    out = subprocess.run(
        [sys.executable, "-c", RENDER], env={**os.environ, "MUJOCO_GL": gl_backend},
        capture_output=True, text=True,
        cwd=tempfile.gettempdir(),  # the installed package, not the source tree
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    shape, peak = out.stdout.strip().rsplit(" ", 1)
    assert shape == "(48, 64, 3)" and int(peak) > 0  # not a black image


@pytest.mark.parametrize("name", ["thumb_inertia_medium", "wrist_stretch"])
def test_a_checkpoint_restores_the_stimulation_in_flight(name):
    env = tasks.load(name, task_kwargs={"random": 3})
    env.reset()
    actions = np.random.default_rng(1).uniform(0, 1, size=(30, len(env.task.muscles)))
    for a in actions[:6]:  # 30 ms of stimulation in flight (the delay is 50 ms)
        env.step(a)
    state, time = env.physics.get_state(), env.physics.data.time
    line = env.physics.delay_line(env.task.muscles[0]).copy()
    np.testing.assert_array_equal(line[-6:], actions[:6, 0])
    first = [env.step(a).observation["activation"].copy() for a in actions[6:]]
    env.physics.set_state(state)
    env.physics.data.time = time
    env.physics.forward()
    again = [env.step(a).observation["activation"].copy() for a in actions[6:]]
    np.testing.assert_array_equal(np.array(again), np.array(first))
    assert np.array(first).max() > 0.1


def test_tasks_take_muscle_parameter_changes():
    base = tasks.load("wrist_stimulation")
    changed = tasks.load("wrist_stimulation", changes={"max_isometric_force": 250.0})
    for env in (base, changed):
        env.reset()
    h, *others = changed.physics.muscles()  # changes apply to the first (ECRB)
    assert h.name == "ecrb" and h.muscle.params.max_isometric_force == 250.0
    assert others and all(o.muscle.params.max_isometric_force != 250.0 for o in others)
    assert base.physics.muscles()[0].muscle.params.max_isometric_force == pytest.approx(199.4)
    # The stepping (native callbacks reading the model) uses the changed muscle: with the
    # same stimulation the force scales with Po.
    for _ in range(300):
        ecrb_only = np.eye(1, base.action_spec().shape[0]).ravel()  # stimulate ECRB alone
        f_base = base.step(ecrb_only).observation["muscle_force"][0]
        f_changed = changed.step(ecrb_only).observation["muscle_force"][0]
    assert f_base > 50.0
    np.testing.assert_allclose(f_changed / f_base, 250.0 / 199.4, rtol=0.02)
    with pytest.raises(ValueError, match="unknown parameter 'po'"):
        tasks.load("thumb_stretch", changes={"po": 1.0})


def test_the_tasks_reward_is_dm_controls_tolerance():
    from dm_control.utils import rewards

    from forearm_sim.tasks.common import tolerance

    # Every task's bounds and margin (rad or N m), over and beyond them.
    for bounds, margin in [((0.96, 1.13), 1.05), ((0.7, 0.8), 0.5), ((0.0, 0.087), 0.52),
                           ((0.27, 0.33), 0.3), ((0.9, 1.1), 1.0)]:  # fmt: skip
        xs = np.linspace(bounds[0] - 3 * margin, bounds[1] + 3 * margin, 997)
        for x in [*xs, *bounds, np.nextafter(bounds[0], -1), np.nextafter(bounds[1], 2)]:
            expected = rewards.tolerance(x, bounds=bounds, margin=margin)
            got = tolerance(x, bounds=bounds, margin=margin)
            assert got == pytest.approx(expected, rel=1e-13, abs=0)


def test_tasks_take_changes_for_each_muscle_named():
    # The RL baseline's variant: every wrist muscle's tendon 100x stiffer, no delay.
    stiff = {
        m: {"tendon_line_modulus": 100 * fs.muscle(m).params.tendon_line_modulus, "delay": 0.0}
        for m in wrist.MUSCLES
    }
    # Locked at neutral (wrist_stimulation): isometric, so only the tendon differs.
    env = tasks.load("wrist_stimulation", changes=stiff)
    base = tasks.load("wrist_stimulation")
    for h in env.physics.muscles():
        assert h.muscle.params.tendon_line_modulus == stiff[h.name]["tendon_line_modulus"]
        assert h.muscle.activation.delay == 0.0 and env.physics.delay_line(h.name).size == 0
    env.reset(), base.reset()
    u = np.full(len(wrist.MUSCLES), 0.5)
    for _ in range(200):  # 1 s at half stimulation: steady
        ts, ts_base = env.step(u), base.step(u)
    # Same forces within 1 %, each tendon stretched 1/100 as far (F = k strain, k x100).
    force, force_base = ts.observation["muscle_force"], ts_base.observation["muscle_force"]
    assert force_base.min() > 5.0
    np.testing.assert_allclose(force, force_base, rtol=0.01)
    np.testing.assert_allclose(
        ts.observation["tendon_strain"] * 100, ts_base.observation["tendon_strain"], rtol=0.05
    )
    with pytest.raises(ValueError, match=r"changes: 'fpl' is not a muscle of the wrist model"):
        tasks.load("wrist_posture", changes={"fpl": {"delay": 0.0}})
    with pytest.raises(ValueError, match="not both"):
        tasks.load("wrist_posture", changes={"ecu": {"delay": 0.0}, "hill_a": 1.0})


FORMS = (
    "a mapping, parameter name -> value (e.g. {'delay': 0.0}) for ecrb, "
    "or muscle name -> such a mapping (e.g. {'ecrb': {'delay': 0.0}})"
)


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ("delay=0", f"changes: expected {FORMS}, got str 'delay=0'"),
        ([("delay", 0.0)], f"changes: expected {FORMS}, got list [('delay', 0.0)]"),
        (0.0, f"changes: expected {FORMS}, got float 0.0"),
        ("", f"changes: expected {FORMS}, got str ''"),  # was taken as no change
        ({"ecu": "delay=0"}, "changes['ecu']: expected a mapping parameter name -> value "
                             "(e.g. {'delay': 0.0}), got str 'delay=0'"),
        ({"ecu": [("delay", 0.0)]}, "changes['ecu']: expected a mapping parameter name"),
    ],
)  # fmt: skip
def test_changes_that_are_no_mapping_are_refused_naming_the_forms(changes, message):
    from forearm_sim.tasks import gym as fgym  # the test extra has gymnasium

    with pytest.raises(TypeError, match=re.escape(message)):
        tasks.load("wrist_posture", changes=changes)
    with pytest.raises(TypeError, match=re.escape(message)):  # what gymnasium.make passes on
        fgym.TaskEnv("wrist_posture", changes=changes)


@pytest.mark.parametrize("value", [True, np.bool_(False)])
def test_a_change_to_a_bool_or_by_no_mapping_is_refused(value):
    # True was a delay of 1 s; numpy's whole numbers are numbers, though.
    with pytest.raises(ValueError, match=rf"parameter delay: .*finite number, got {value!r}"):
        tasks.load("wrist_posture", changes={"ecu": {"delay": value}})
    with pytest.raises(TypeError, match=r"changes: expected a mapping parameter name -> value"):
        fs.muscle("fpl", changes="delay=0")  # AttributeError: 'str' has no 'items'
    env = tasks.load("wrist_posture", changes={"ecu": {"delay": np.int64(0)}})
    assert env.physics.delay_line("ecu").size == 0


def test_wrist_posture_rewards_the_target_and_the_muscles_move_the_wrist_their_way():
    """The posture task: reward 1 at the target (within 5 deg), ~0.1 at 35 deg off;
    flexors alone flex the wrist to its stop and extensors extend it, without a MuJoCo
    warning (the steps raise on one), five muscles in the action and observations."""
    env = tasks.load("wrist_posture", task_kwargs={"random": 11})
    ts = env.reset()
    assert env.action_spec().shape == (5,) and ts.observation["mtu_length"].shape == (5,)
    target = ts.observation["target"]
    assert -0.7 <= target[0] <= 0.7 and -0.27 <= target[1] <= 0.44
    physics, task = env.physics, env.task
    with physics.reset_context():
        physics.named.data.qpos["flexion"], physics.named.data.qpos["deviation"] = target
    assert task.get_reward(physics) == 1.0
    with physics.reset_context():
        physics.named.data.qpos["flexion"] = target[0] + np.radians(35.0)
        physics.named.data.qpos["deviation"] = target[1]
    assert task.get_reward(physics) == pytest.approx(0.1, abs=1e-6)
    names = list(task.muscles)
    for group, sign in ((("fcr", "fcu"), +1), (("ecrb", "ecrl", "ecu"), -1)):
        env.reset()
        action = np.array([1.0 if m in group else 0.0 for m in names])
        for _ in range(400):  # 0.4 s
            ts = env.step(action)
        flexion = env.physics.flexion_angle()
        assert sign * flexion > np.radians(60.0), (group, flexion)
        assert np.all(np.isfinite(ts.observation["muscle_force"]))


def _stepped(physics, muscles, steps=50):
    """State and every muscle reading after ``steps`` control steps at fixed stimulations."""
    for k in range(steps):
        for i, m in enumerate(muscles):
            physics.set_stimulation(m, 0.2 + 0.6 * ((k + i) % 5) / 4)
        physics.step(10)
    readings = [physics.muscle_reading(m) for m in muscles]
    return np.concatenate([
        physics.data.qpos, physics.data.qvel, physics.data.act,
        [r.force for r in readings], [r.cc_length for r in readings],
        [r.activation for r in readings],
    ])  # fmt: skip


STEP_PICKLED = """
import pickle, sys
import mujoco
import numpy as np
sys.path.insert(0, sys.argv[2])
from test_tasks import _stepped
physics, muscles = pickle.loads(open(sys.argv[1], "rb").read())
np.save(sys.stdout.buffer, _stepped(physics, muscles))
"""


@pytest.mark.parametrize("name", tasks.ALL_TASKS)
def test_copies_and_pickles_step_bitwise_like_the_original(name, tmp_path):
    """In each dm_control mode: a copy (sharing the model or not) and a pickle stepped in
    another process give bitwise the original's state and muscle readings; the copy
    keeps the task's legacy_step (False), where dm_control's copy would reset it."""
    import io
    import pickle

    env = tasks.load(name, task_kwargs={"random": 5})
    env.reset()
    muscles = env.task.muscles
    for _ in range(3):
        env.step(np.full(len(muscles), 0.4))
    physics = env.physics
    assert physics.legacy_step is False
    copies = [physics.copy(), physics.copy(share_model=True), pickle.loads(pickle.dumps(physics))]
    assert [c.legacy_step for c in copies] == [False] * 3
    path = tmp_path / "physics.pkl"
    path.write_bytes(pickle.dumps((physics, muscles)))
    out = subprocess.run(
        [sys.executable, "-c", STEP_PICKLED, str(path), os.path.dirname(__file__)],
        capture_output=True,
    )
    assert out.returncode == 0, out.stderr.decode()[-2000:]
    elsewhere = np.load(io.BytesIO(out.stdout))
    reference = _stepped(physics, muscles)
    for c in copies:
        np.testing.assert_array_equal(_stepped(c, muscles), reference)
    np.testing.assert_array_equal(elsewhere, reference)


@pytest.mark.parametrize("dt", [0.032, 0.0, -1e-3, float("nan")])
def test_a_timestep_the_muscles_cannot_follow_is_refused_at_the_next_step(dt):
    """Set on a task's physics after loading (at 32 ms the wrist ran to 108° against its
    100° stop), or on a rig's model after it was made."""
    from forearm_sim.coupling.simulation import Rig, run

    env = tasks.load("wrist_posture")
    env.reset()
    env.physics.model.opt.timestep = dt
    with pytest.raises(ValueError, match=r"opt.timestep must be > 0 and at most 0.016 s"):
        env.step(np.full(5, 0.5))
    rig = Rig.thumb(load="medium")
    try:
        rig.model.opt.timestep = dt
        with pytest.raises(ValueError, match=r"model.opt.timestep must be > 0 and at most"):
            run(rig, 0.1, stimulation={"fpl": lambda t: 0.5})
    finally:
        rig.close()


def test_a_deep_copy_of_a_task_steps_its_own_delay_lines():
    """The task cached views of the delay lines into its physics' act: a deep copy (or
    pickle) of the environment pushed stimulations into detached arrays, its physics'
    delay line frozen."""
    import copy

    env = tasks.load("wrist_posture", task_kwargs={"random": 1})
    env.reset()
    actions = np.random.default_rng(2).uniform(0, 1, size=(8, 5))
    for a in actions[:3]:
        env.step(a)
    clone = copy.deepcopy(env)
    for a in actions[3:]:
        ts, tc = env.step(a), clone.step(a)
    for key in ts.observation:
        np.testing.assert_array_equal(ts.observation[key], tc.observation[key])
    for m in env.task.muscles:
        np.testing.assert_array_equal(clone.physics.delay_line(m), env.physics.delay_line(m))
        assert clone.physics.delay_line(m)[-1] == actions[-1][env.task.muscles.index(m)]


def test_a_muscle_of_another_delay_attached_mid_episode_is_refused_at_the_next_step():
    from forearm_sim import registry
    from forearm_sim.coupling import callbacks
    from forearm_sim.muscle.variation import with_changes

    env = tasks.load("thumb_inertia_medium")
    env.reset()
    env.step([0.5])
    faster = with_changes(registry.muscle("fpl").musculotendon(), {"delay": 0.03})
    callbacks.attach(env.physics.model.ptr, {"fpl": faster}, reference_qpos={"ip": 0.0})
    with pytest.raises(ValueError, match="holds 10 delayed stimulations of fpl"):
        env.step([0.5])


@pytest.mark.parametrize("legacy_step", [False, True])
def test_a_task_step_raises_what_cannot_be_trusted(legacy_step):
    """The physics' step checks by address around mj_step (legacy_step False, as the
    tasks run) or around dm_control's step; both raise the same failures."""
    from forearm_sim.coupling import callbacks
    from forearm_sim.errors import MujocoWarningError

    env = tasks.load("wrist_posture", task_kwargs={"random": 0})
    env.reset()
    physics = env.physics
    physics.legacy_step = legacy_step
    for _ in range(3):
        env.step(np.full(5, 0.5))
    # A MuJoCo warning mid-step.
    physics.data.qvel[0] = math.inf
    with pytest.raises(MujocoWarningError, match=r"mjWARN_BADQ(VEL|POS)") as raised:
        physics.step(10)
    assert "model 'wrist'" in str(raised.value)
    # The same warning again after one already counted: MuJoCo's reset leaves the counter
    # at 1 as it went in (the sum and dm_control's counter-by-counter test saw nothing).
    env.reset()
    for _ in range(3):
        env.step(np.full(5, 0.5))
    physics.data.warning.number[:] = 0
    fired = "mjWARN_BADQPOS" if legacy_step else "mjWARN_BADQVEL"  # (dm_control's order)
    physics.data.warning.number[mujoco.mjtWarning.__members__[fired]] = 1
    physics.data.qvel[0] = math.inf
    with pytest.raises(MujocoWarningError, match="cannot be trusted: MuJoCo reset the data"):
        physics.step(10)
    # Inside dm_control's suppress_physics_errors too.
    env.reset()
    physics.data.qvel[0] = math.inf
    with physics.suppress_physics_errors(), pytest.raises(MujocoWarningError):
        physics.step(10)
    # A muscle's own failure, named (a NaN written past the task's action check).
    env.reset()
    physics.data.ctrl[physics.model.actuator("fcu_stimulation").id] = math.nan
    with pytest.raises(ValueError, match=r"stimulation of fcu must be finite"):
        physics.step()
    # A model pointing at another plugin slot: refused before it steps.
    env.reset()
    t = physics.data.time
    instance = physics.model.actuator_plugin[physics.model.actuator("ecu_activation").id]
    physics.model.plugin[instance] = callbacks.PLUGIN_SLOT - 1
    try:
        with pytest.raises(RuntimeError, match=r"'ecu_activation' is an instance of the plugin"):
            env.step(np.full(5, 0.5))
    finally:
        physics.model.plugin[instance] = callbacks.PLUGIN_SLOT
    assert physics.data.time == t
    env.step(np.full(5, 0.5))
    assert physics.data.time > t


def test_a_step_count_below_one_is_refused():
    # dm_control's legacy step takes a real step for nstep 0 (mj_step2 then mj_step1).
    env = tasks.load("wrist_posture", task_kwargs={"random": 0})
    env.reset()
    for legacy in (False, True):
        env.physics.legacy_step = legacy
        for nstep in (0, -1, 1.5, True):
            with pytest.raises(ValueError, match="nstep must be a whole number >= 1"):
                env.physics.step(nstep)
    assert env.physics.data.time == 0.0
    env.physics.step(np.int64(2))
    assert env.physics.data.time == pytest.approx(0.001)


def test_a_failed_attach_leaves_no_stale_muscle_view():
    """The muscles written before a failing one are the model's now: the registry's view
    of them follows (it kept the old parameters)."""
    from forearm_sim.coupling import callbacks

    env = tasks.load("wrist_posture", task_kwargs={"random": 0})
    model = env.physics.model.ptr
    assert callbacks.muscle(model, "ecrb").muscle.params.max_isometric_force != 250.0
    stronger = fs.with_changes(fs.muscle("ecrb"), {"max_isometric_force": 250.0})
    with pytest.raises(ValueError):
        callbacks.attach(model, {"ecrb": stronger, "no_such_tendon": stronger})
    assert callbacks.muscle(model, "ecrb").muscle.params.max_isometric_force == 250.0
