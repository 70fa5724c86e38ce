"""PPO baseline on ``wrist_posture``: reach and hold a target wrist posture with the five
Hill muscles (``pip install ".[rl]"``).

    python scripts/train_baseline.py --out runs/baseline            # compliant, 50 ms delay
    python scripts/train_baseline.py --out runs/stiff --variant stiff
    python scripts/train_baseline.py --out runs/smoke --smoke        # CI: a few thousand steps

PPO is skrl's JAX agent (CPU; no torch). The policy sees the task's flattened
observation and decides every 20 ms (MyoSuite's control step): each of its stimulations
is held for four of the task's 5 ms control steps. It trains until its deterministic
policy (the Gaussian's mean) holds the wrist within 10 deg of the target in at least
80 % of the evaluation episodes, or until the time or step budget is spent.

An evaluation episode is one 2 s episode of the task from a seed of its own, never
trained on; it **succeeds** if the angular distance to the target
(:meth:`~forearm_sim.tasks.wrist.Posture.error`) stays within 10 deg at every control
step of the last 0.5 s (t = 1.5 to 2 s). The evaluations during training (seeds
1_000_000 + k) choose the policy kept and when to stop; the policy kept is then
evaluated afresh on other episodes (seeds 2_000_000 + k), the figure reported. Reported
with it, over the hold window: effort, the mean activation of the five muscles;
co-contraction, the mean of min(extensors', flexors' mean activation), the extensors
ECRB, ECRL, ECU against the flexors FCR, FCU (0 when only one side works).

``--variant stiff`` trains the same task with every muscle's tendon 100x stiffer (line
modulus x 100) and no electromechanical delay (``changes=`` for each muscle).

Writes into ``--out`` (refused if it exists; built in ``<out>.partial`` and renamed when
complete, so an interrupted run leaves no complete-looking folder):
``learning_curve.csv`` and ``.png`` (per update: task steps, wall time, mean training
episode return; per evaluation: success and median hold error), ``policy.pickle``
(skrl's ``agent.save`` of the policy of the best evaluation) and ``summary.json`` (that
evaluation, the budget, timings, the machine and its load).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

SUCCESS_DEG = 10.0
HOLD_S = 0.5
REPEAT = 4  # task control steps (5 ms) per policy decision
ROLLOUTS = 128  # decisions per environment between PPO updates
SELECTION_SEED, REPORT_SEED = 1_000_000, 2_000_000
EXTENSORS, FLEXORS = ("ecrb", "ecrl", "ecu"), ("fcr", "fcu")


def variant_changes(variant: str):
    """``changes=`` of the task for a variant: None, or each muscle's stiff tendon and no
    delay."""
    if variant == "compliant":
        return None
    import forearm_sim as fs
    from forearm_sim.tasks import wrist

    return {
        m: {"tendon_line_modulus": 100.0 * fs.muscle(m).params.tendon_line_modulus, "delay": 0.0}
        for m in wrist.MUSCLES
    }


def make_env(changes):
    """The task as the policy sees it: flat observation, actions in [-1, 1] held for
    REPEAT control steps."""
    import gymnasium
    from gymnasium.wrappers import ClipAction, FlattenObservation, RescaleAction

    import forearm_sim.tasks  # noqa: F401  (registers the ids)

    class Repeat(gymnasium.Wrapper):
        """Holds each action for REPEAT task steps; the reward is their mean. ``info``:
        the angular error after each (``error``, rad) and the activations (``activation``,
        shape (REPEAT, muscles))."""

        def step(self, action):
            rewards, errors, activations = [], [], []
            for _ in range(REPEAT):
                obs, reward, terminated, truncated, _ = self.env.step(action)
                rewards.append(reward)
                errors.append(
                    self.env.unwrapped.dm_env.task.error(self.env.unwrapped.dm_env.physics)
                )
                activations.append(obs["activation"])
                if terminated or truncated:
                    break
            info = {"error": np.array(errors), "activation": np.array(activations)}
            return obs, float(np.mean(rewards)), terminated, truncated, info

    env = gymnasium.make("forearm_sim/WristPosture-v0", changes=changes)
    env = FlattenObservation(Repeat(env))
    return ClipAction(RescaleAction(env, -1.0, 1.0))


def make_agent(observation_space, action_space, num_envs: int, seed: int):
    import flax  # noqa: F401  (skrl's JAX models)
    from skrl.agents.jax.ppo import PPO, PPO_CFG
    from skrl.memories.jax import RandomMemory
    from skrl.resources.preprocessors.jax import RunningStandardScaler
    from skrl.utils import set_seed
    from skrl.utils.model_instantiators.jax import deterministic_model, gaussian_model

    set_seed(seed)
    net = [{"name": "net", "input": "OBSERVATIONS", "layers": [64, 64], "activations": "tanh"}]
    policy = gaussian_model(
        observation_space=observation_space, action_space=action_space, network=net,
        output="tanh(ACTIONS)", initial_log_std=-0.5,
    )  # fmt: skip
    value = deterministic_model(
        observation_space=observation_space, action_space=action_space, network=net,
        output="ONE",
    )  # fmt: skip
    policy.init_state_dict(role="policy")
    value.init_state_dict(role="value")
    cfg = PPO_CFG()
    cfg.rollouts = ROLLOUTS
    cfg.learning_epochs = 8
    cfg.mini_batches = 4
    cfg.discount_factor = 0.98
    cfg.gae_lambda = 0.95
    cfg.learning_rate = 3e-4
    cfg.value_loss_scale = 0.5
    cfg.time_limit_bootstrap = True  # the episodes end by time, not by failure
    cfg.observation_preprocessor = RunningStandardScaler
    cfg.observation_preprocessor_kwargs = {"size": observation_space}
    cfg.experiment.write_interval = 0
    cfg.experiment.checkpoint_interval = 0
    memory = RandomMemory(memory_size=ROLLOUTS, num_envs=num_envs)
    agent = PPO(
        models={"policy": policy, "value": value}, memory=memory,
        observation_space=observation_space, action_space=action_space, cfg=cfg,
    )  # fmt: skip
    agent.init()
    return agent


def policy_action(agent, obs):
    """The deterministic policy: the Gaussian's mean."""
    import jax.numpy as jnp

    _, outputs = agent.act(jnp.asarray(obs, dtype=jnp.float32), None, timestep=0, timesteps=1)
    return np.asarray(outputs["mean_actions"], dtype=float)


def episode_metrics(errors, activations, muscles) -> dict:
    """One evaluation episode's figures over its hold window (module docstring).

    Args:
        errors: The angular error after each control step of the episode, rad (n,).
        activations: Each muscle's activation after each control step (n, muscles).
        muscles: The muscles' names, in the columns' order.
    """
    from forearm_sim.tasks.common import CONTROL_TIMESTEP

    hold = int(round(HOLD_S / CONTROL_TIMESTEP)) + 1  # control steps from 1.5 s to 2 s
    if len(errors) < hold or len(activations) != len(errors):
        raise ValueError(f"an episode of {len(errors)} control steps has no hold window")
    err = np.degrees(np.asarray(errors)[-hold:])
    act = np.asarray(activations)[-hold:]
    extensors = act[:, [muscles.index(m) for m in EXTENSORS]].mean(axis=1)
    flexors = act[:, [muscles.index(m) for m in FLEXORS]].mean(axis=1)
    return {
        "hold_error_deg": float(err.max()),  # the worst over the window
        "success": bool(err.max() <= SUCCESS_DEG),
        "effort": float(act.mean()),
        "cocontraction": float(np.minimum(extensors, flexors).mean()),
    }


def evaluate(agent, changes, episodes: int, seed: int, batch: int = 10) -> dict:
    """``episodes`` evaluation episodes (module docstring) from seeds ``seed + k``,
    ``batch`` at a time."""
    agent.enable_training_mode(False)
    envs = [make_env(changes) for _ in range(min(batch, episodes))]
    muscles = list(envs[0].unwrapped.dm_env.task.muscles)
    per_episode = []
    for start in range(0, episodes, len(envs)):
        group = envs[: min(len(envs), episodes - start)]
        obs = np.array([e.reset(seed=seed + start + k)[0] for k, e in enumerate(group)])
        errors = [[] for _ in group]
        acts = [[] for _ in group]
        ended = [False] * len(group)
        while not all(ended):
            actions = policy_action(agent, obs)
            for k, (e, a) in enumerate(zip(group, actions)):
                obs[k], _, terminated, truncated, info = e.step(a)
                errors[k].extend(info["error"])
                acts[k].extend(info["activation"])
                ended[k] = terminated or truncated
            if any(ended) and not all(ended):
                raise RuntimeError("evaluation episodes of different lengths")
        per_episode += [episode_metrics(e, a, muscles) for e, a in zip(errors, acts)]
    for e in envs:
        e.close()
    worst = [m["hold_error_deg"] for m in per_episode]
    return {
        "episodes": episodes,
        "success_fraction": float(np.mean([m["success"] for m in per_episode])),
        "hold_error_deg_median": float(np.median(worst)),
        "hold_error_deg_p90": float(np.percentile(worst, 90)),
        "effort_mean_activation": float(np.mean([m["effort"] for m in per_episode])),
        "cocontraction_mean": float(np.mean([m["cocontraction"] for m in per_episode])),
    }


def machine() -> dict:
    return {
        "cpu_count": os.cpu_count(),
        "platform": platform.platform(),
        "load_1_5_15": list(os.getloadavg()),
    }


def train(args) -> dict:
    import gymnasium
    import jax.numpy as jnp

    changes = variant_changes(args.variant)
    vec = gymnasium.vector.SyncVectorEnv(
        [lambda: make_env(changes) for _ in range(args.envs)],
        autoreset_mode=gymnasium.vector.AutoresetMode.SAME_STEP,
    )
    agent = make_agent(vec.single_observation_space, vec.single_action_space, args.envs, args.seed)
    rows = []
    t0 = time.perf_counter()
    obs, _ = vec.reset(seed=args.seed)
    returns, finished = np.zeros(args.envs), []
    step = decisions = 0
    next_eval = args.eval_every
    best = None
    while True:
        agent.enable_training_mode(True)
        agent.pre_interaction(timestep=decisions, timesteps=args.max_decisions)
        actions, _ = agent.act(jnp.asarray(obs, jnp.float32), None, timestep=decisions,
                               timesteps=args.max_decisions)  # fmt: skip
        next_obs, rewards, terminated, truncated, infos = vec.step(np.asarray(actions))
        returns += rewards
        ended = terminated | truncated
        final = next_obs.copy()  # the observation each episode ended in, for bootstrapping
        for k in np.flatnonzero(ended):
            final[k] = infos["final_obs"][k]
            finished.append(returns[k])
            returns[k] = 0.0
        agent.record_transition(
            observations=jnp.asarray(obs, jnp.float32), states=None, actions=actions,
            rewards=jnp.asarray(rewards, jnp.float32).reshape(-1, 1),
            next_observations=jnp.asarray(final, jnp.float32), next_states=None,
            terminated=jnp.asarray(terminated).reshape(-1, 1),
            truncated=jnp.asarray(truncated).reshape(-1, 1),
            infos=infos, timestep=decisions, timesteps=args.max_decisions,
        )  # fmt: skip
        agent.post_interaction(timestep=decisions, timesteps=args.max_decisions)
        obs = next_obs
        decisions += 1
        step += args.envs * REPEAT
        wall = time.perf_counter() - t0
        if decisions % agent.cfg.rollouts == 0:  # an update happened
            row = {"env_steps": step, "wall_s": round(wall, 2),
                   "episode_return_mean": float(np.mean(finished)) if finished else math.nan,
                   "success_fraction": math.nan, "hold_error_deg_median": math.nan}  # fmt: skip
            finished = []
            out_of_budget = step >= args.max_steps or wall >= args.minutes * 60
            if step >= next_eval or out_of_budget:
                next_eval += args.eval_every
                result = evaluate(agent, changes, args.eval_episodes, SELECTION_SEED)
                row.update({k: result[k] for k in ("success_fraction", "hold_error_deg_median")})
                score = (result["success_fraction"], -result["hold_error_deg_median"])
                if best is None or score >= best[0]:
                    best = (score, result, step, time.perf_counter() - t0)
                    agent.save(str(args.partial / "policy.pickle"))
                print(
                    f"{step:>9} steps {wall:7.0f} s: success {result['success_fraction']:.2f}, "
                    f"median hold error {result['hold_error_deg_median']:.1f} deg",
                    flush=True,
                )
                if result["success_fraction"] >= args.goal:
                    rows.append(row)
                    break
            rows.append(row)
            if out_of_budget:
                break
    vec.close()
    _, selected, at_step, at_wall = best
    agent.load(str(args.partial / "policy.pickle"))
    result = evaluate(agent, changes, args.eval_episodes, REPORT_SEED)
    return {
        "rows": rows,
        "evaluation": {**result, "seeds": f"{REPORT_SEED} + k"},
        "selection_evaluation": {**selected, "seeds": f"{SELECTION_SEED} + k"},
        "policy_env_steps": at_step,
        "policy_wall_s": round(at_wall, 1),
        "goal_reached": result["success_fraction"] >= args.goal,
    }


def plot(rows, path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = np.array([r["env_steps"] for r in rows]) / 1e6
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4.2), sharex=True, constrained_layout=True)
    a.plot(steps, [r["episode_return_mean"] for r in rows], lw=1)
    a.set(xlabel="task steps (millions of 5 ms steps)", ylabel="training episode return",
          ylim=(0, 100), title="return per episode (100 decisions, reward in [0, 1])")  # fmt: skip
    ev = [(s, r["success_fraction"], r["hold_error_deg_median"])
          for s, r in zip(steps, rows) if not math.isnan(r["success_fraction"])]  # fmt: skip
    if ev:
        s, frac, err = np.array(ev).T
        b.plot(s, 100 * frac, "o-", clip_on=False, label="success (%)")
        b.plot(s, np.minimum(err, 100), "s--", clip_on=False, label="median hold error (deg)")
    b.axhline(80, color="grey", lw=0.8, ls=":", label="goal: 80 % success")
    b.set(xlabel="task steps (millions of 5 ms steps)", ylim=(0, 100),
          title="deterministic policy, evaluation episodes")  # fmt: skip
    b.legend(loc="upper center", bbox_to_anchor=(0.5, -0.2), ncol=3, fontsize=8)
    fig.suptitle(title)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, required=True, help="output folder (must not exist)")
    parser.add_argument("--variant", choices=("compliant", "stiff"), default="compliant")
    parser.add_argument("--minutes", type=float, default=30.0, help="wall-time budget")
    parser.add_argument("--max-steps", type=int, default=10_000_000, help="task-step budget")
    parser.add_argument("--envs", type=int, default=8, help="environments stepped together")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--eval-every", type=int, default=200_000, help="task steps")
    parser.add_argument("--eval-episodes", type=int, default=100)
    parser.add_argument("--goal", type=float, default=0.8, help="success fraction to stop at")
    parser.add_argument("--smoke", action="store_true",
                        help="a few thousand steps and a short evaluation (CI)")  # fmt: skip
    args = parser.parse_args(argv)
    for name in ("minutes", "envs", "max_steps", "eval_every", "eval_episodes"):
        if not getattr(args, name) > 0:
            parser.error(f"--{name.replace('_', '-')} must be > 0")
    if not 0 < args.goal <= 1:
        parser.error("--goal must be in (0, 1]")
    if args.smoke:  # overrides the budget options
        args.envs, args.max_steps, args.eval_every, args.eval_episodes = 2, 4096, 4096, 2
    if args.max_steps < args.envs * REPEAT * ROLLOUTS:
        parser.error(f"--max-steps: at least one update, {args.envs * REPEAT * ROLLOUTS}")
    if not args.out.resolve().name:
        parser.error(f"--out {args.out}: name a new folder")
    args.out = args.out.resolve()
    args.partial = args.out.with_name(args.out.name + ".partial")
    if args.out.exists():
        parser.error(f"--out {args.out}: exists; choose a new folder")
    if args.partial.exists():
        parser.error(f"--out {args.out}: {args.partial} (an unfinished run) exists; remove it")
    args.max_decisions = args.max_steps // (args.envs * REPEAT)
    args.partial.mkdir(parents=True)
    load_before = os.getloadavg()
    t0 = time.perf_counter()
    try:
        return _train_and_write(args, t0, load_before)
    except KeyboardInterrupt:
        print(f"interrupted: no results; what was written is in {args.partial}", file=sys.stderr)
        return 130


def _train_and_write(args, t0, load_before) -> int:
    trained = train(args)
    rows = trained.pop("rows")
    with open(args.partial / "learning_curve.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    label = {"compliant": "compliant tendons, 50 ms delay",
             "stiff": "tendons x100 stiffer, no delay"}[args.variant]  # fmt: skip
    plot(rows, args.partial / "learning_curve.png", f"PPO on wrist_posture: {label}")
    summary = {
        "variant": args.variant,
        "changes": "none"
        if args.variant == "compliant"
        else "every muscle: tendon_line_modulus x 100, delay 0",
        **trained,
        "success_definition": f"error <= {SUCCESS_DEG} deg at every control step of the "
        f"last {HOLD_S} s of 2 s",
        "env_steps_total": rows[-1]["env_steps"],
        "wall_s_total": round(time.perf_counter() - t0, 1),
        "budget": {"minutes": args.minutes, "max_steps": args.max_steps, "goal": args.goal},
        "envs": args.envs,
        "seed": args.seed,
        "smoke": args.smoke,
        "machine": {**machine(), "load_1_5_15_at_start": list(load_before)},
    }
    (args.partial / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    args.partial.rename(args.out)
    print(json.dumps(summary["evaluation"]), f"-> {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
