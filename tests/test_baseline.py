"""scripts/train_baseline.py, the PPO baseline: a smoke run of a few thousand steps.

It needs the rl extra (skrl on JAX), which the test extra leaves out to stay lean:
``.ci/run`` installs it after the README's test command and runs this file again.
"""

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip(
    "skrl", reason='the rl extra (pip install ".[rl]"); .ci/run installs it and runs this file'
)

SCRIPT = Path(__file__).parent.parent / "scripts" / "train_baseline.py"


def _train(*args, **kwargs):
    return subprocess.run(
        [sys.executable, str(SCRIPT), *args], capture_output=True, text=True, **kwargs
    )


@pytest.mark.parametrize("variant", ["compliant", "stiff"])
def test_the_baseline_trains_evaluates_and_writes_its_results(tmp_path, variant):
    out = tmp_path / "run"
    done = _train("--out", str(out), "--smoke", "--variant", variant)
    assert done.returncode == 0, done.stderr[-3000:]
    assert not (tmp_path / "run.partial").exists()
    assert {p.name for p in out.iterdir()} == {
        "learning_curve.csv", "learning_curve.png", "policy.pickle", "summary.json",
    }  # fmt: skip
    with open(out / "learning_curve.csv") as f:
        rows = list(csv.DictReader(f))
    steps = [int(r["env_steps"]) for r in rows]
    assert steps == sorted(steps) and steps[-1] >= 4096  # the smoke budget, all trained
    # Each update is 8 envs... here 2 envs x 128 decisions x 4 task steps.
    assert steps[0] == 2 * 128 * 4
    summary = json.loads((out / "summary.json").read_text())
    ev = summary["evaluation"]
    assert summary["variant"] == variant and summary["smoke"] is True
    assert ev["episodes"] == 2 and 0.0 <= ev["success_fraction"] <= 1.0
    assert 0.0 <= ev["cocontraction_mean"] <= ev["effort_mean_activation"] <= 1.0
    assert ev["hold_error_deg_median"] > 0.0
    assert ev["seeds"] == "2000000 + k"  # reported on episodes the selection never saw
    assert summary["selection_evaluation"]["seeds"] == "1000000 + k"
    assert (out / "learning_curve.png").stat().st_size > 10_000
    assert (out / "policy.pickle").stat().st_size > 10_000


def test_an_existing_folder_is_refused_and_bad_budgets_are_named(tmp_path):
    done = _train("--out", str(tmp_path), "--smoke")
    assert done.returncode == 2 and "exists; choose a new folder" in done.stderr
    (tmp_path / "y.partial").mkdir()
    done = _train("--out", str(tmp_path / "y"), "--smoke")
    assert done.returncode == 2 and "(an unfinished run) exists; remove it" in done.stderr
    done = _train("--out", str(tmp_path / "x"), "--minutes", "0")
    assert done.returncode == 2 and "--minutes must be > 0" in done.stderr
    assert not (tmp_path / "x").exists()


def test_an_interrupted_run_leaves_no_results(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, str(SCRIPT), "--out", str(out), "--smoke"],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    deadline = time.monotonic() + 120
    while not (tmp_path / "run.partial").exists() and time.monotonic() < deadline:
        time.sleep(0.2)
    time.sleep(2.0)  # into the training
    os.kill(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err[-2000:]
    assert "interrupted: no results" in err
    assert not out.exists() and (tmp_path / "run.partial").is_dir()


def _script():
    import importlib.util

    spec = importlib.util.spec_from_file_location("train_baseline", SCRIPT)
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    return script


def test_an_episode_succeeds_only_if_every_step_of_its_last_half_second_is_within_10_deg():
    script = _script()
    muscles = ["ecrb", "ecrl", "ecu", "fcr", "fcu"]
    errors = np.full(400, np.radians(3.0))  # 2 s of 5 ms control steps
    act = np.tile([0.6, 0.6, 0.6, 0.2, 0.4], (400, 1))
    m = script.episode_metrics(errors, act, muscles)
    assert m["success"] and m["hold_error_deg"] == pytest.approx(3.0)
    assert m["effort"] == pytest.approx(0.48)
    assert m["cocontraction"] == pytest.approx(0.3)  # min(0.6, mean(0.2, 0.4))
    late = errors.copy()
    late[-101] = np.radians(10.5)  # t = 1.5 s: inside the window
    assert not script.episode_metrics(late, act, muscles)["success"]
    early = errors.copy()
    early[-102] = np.radians(40.0)  # t = 1.495 s: before it
    assert script.episode_metrics(early, act, muscles)["success"]
    act_late = act.copy()
    act_late[-101:, 3:] = 0.0  # the flexors off over the window: no co-contraction
    assert script.episode_metrics(errors, act_late, muscles)["cocontraction"] == 0.0
    with pytest.raises(ValueError, match="no hold window"):
        script.episode_metrics(errors[:100], act[:100], muscles)


def test_the_stiff_variant_is_every_tendon_100x_stiffer_without_delay():
    import forearm_sim as fs

    script = _script()
    for variant in ("compliant", "stiff"):
        env = script.make_env(script.variant_changes(variant))
        physics = env.unwrapped.dm_env.physics
        for h in physics.muscles():
            base = fs.muscle(h.name)
            k = 100.0 if variant == "stiff" else 1.0
            assert h.muscle.params.tendon_line_modulus == k * base.params.tendon_line_modulus
            entries = 0 if variant == "stiff" else 10  # 50 ms in 5 ms control steps
            assert physics.delay_line(h.name).size == entries
        # The policy's action in [-1, 1] is the stimulation in [0, 1], held 4 steps
        # (clipped beyond); without a delay it reaches ctrl at once.
        env.reset(seed=0)
        stimulation = [physics.model.actuator(f"{m}_stimulation").id for m in script.EXTENSORS]
        for action, u in ((1.0, 1.0), (-1.0, 0.0), (0.0, 0.5), (3.0, 1.0)):
            env.step(np.full(5, action))
            if variant == "stiff":
                np.testing.assert_array_equal(physics.data.ctrl[stimulation], u)
        assert physics.data.time == pytest.approx(4 * 4 * 0.005)
        env.close()
