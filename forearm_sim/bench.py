"""Benchmarks (never run as tests). ``forearm-sim bench --json`` prints the figures."""

from __future__ import annotations

import platform
import time

import numpy as np

from forearm_sim.muscle.musculotendon import N_OUT, OUT_ACT, OUT_LCC, Musculotendon, step_kernel
from forearm_sim.muscle.parameters import fpl


def muscle_step_us(steps: int = 200_000, batch: int = 1000) -> dict:
    """Median wall time of one implicit muscle step called from Python, µs.

    The FPL musculotendon is stimulated (u = 0.5 + 0.4 sin 2π·3t) and moved
    (±2 mm at 5 Hz) with dt = 0.5 ms; each step is one call of the compiled kernel from a
    Python loop, as a MuJoCo control callback makes it. Timed in batches of ``batch``
    steps; the median over batches is reported.
    """
    muscle = Musculotendon(fpl())
    p = muscle.packed
    dt = 5e-4
    l0 = muscle.reference_mtu_length()
    state = muscle.equilibrium(l0, 0.0)
    out = np.zeros(N_OUT)
    a, lcc = state.activation, state.cc_length
    t = np.arange(steps) * dt
    u = 0.5 + 0.4 * np.sin(2 * np.pi * 3 * t)
    lm = l0 + 2e-3 * np.sin(2 * np.pi * 5 * t)
    step_kernel(p, a, lcc, 0.5, l0, dt, out)  # compile / load from cache
    per_batch = []
    iters = 0
    for start in range(0, steps, batch):
        t0 = time.perf_counter_ns()
        for i in range(start, min(start + batch, steps)):
            step_kernel(p, a, lcc, u[i], lm[i], dt, out)
            a = out[OUT_ACT]
            lcc = out[OUT_LCC]
        per_batch.append((time.perf_counter_ns() - t0) / 1e3 / batch)
        iters += int(out[6])
    return {
        "muscle_step_us": float(np.median(per_batch)),
        "muscle_step_us_p90": float(np.percentile(per_batch, 90)),
        "steps": steps,
    }


def _ms_per_sim_s(model, data, setup, *, seconds: float = 1.0, repeats: int = 5) -> float:
    import mujoco

    n = int(round(seconds / model.opt.timestep))
    times = []
    for _ in range(repeats):
        setup()
        t0 = time.perf_counter()
        for _ in range(n):
            mujoco.mj_step(model, data)
        times.append((time.perf_counter() - t0) * 1e3 / seconds)
    return float(np.median(times))


def _without_hill(spec):
    """Removes the FPL Hill muscle (actuators, force sensor, numeric) from a thumb spec."""
    from forearm_sim.coupling import callbacks

    callbacks.remove_muscle(spec, "fpl")
    return spec


def mujoco_coupling(seconds: float = 1.0, repeats: int = 5) -> dict:
    """Wall ms per simulated second of the Imed thumb (the thumb flexes freely under
    u = 0.6 from 0.3 rad) at 0.5 ms steps with: our Hill actuator, MuJoCo's native
    <muscle> on the same tendon (the Hill muscle removed), and a do-nothing Python control
    callback on the thumb without muscles (the cost floor of any Python actuator)."""
    import mujoco

    from forearm_sim import models as mjcf
    from forearm_sim.coupling.simulation import Rig

    out = {}
    rig = Rig.thumb(load="medium", activation="methods")
    rig.model.opt.timestep = 5e-4
    stim = rig.muscles["fpl"].stimulation_id

    def hill_setup():
        rig.reset({"ip": 0.3})
        rig.data.ctrl[stim] = 0.6

    out["hill_ms_per_sim_s"] = _ms_per_sim_s(
        rig.model, rig.data, hill_setup, seconds=seconds, repeats=repeats
    )
    rig.close()

    spec = _without_hill(mjcf.thumb_spec(load="medium"))
    muscle = spec.add_actuator()
    muscle.name = "fpl_native"
    muscle.target = "fpl"
    muscle.trntype = mujoco.mjtTrn.mjTRN_TENDON
    muscle.set_to_muscle(tausmooth=0.0, force=fpl().max_isometric_force, range=[0.75, 1.05])
    muscle.lengthrange = [0.27, 0.30]  # m: the FPL path over the IP range (no compile-time search)
    native = spec.compile()
    native.opt.timestep = 5e-4
    nd = mujoco.MjData(native)
    nid = native.actuator("fpl_native").id

    def native_setup():
        mujoco.mj_resetData(native, nd)
        nd.qpos[0] = 0.3
        nd.ctrl[nid] = 0.6

    out["native_ms_per_sim_s"] = _ms_per_sim_s(
        native, nd, native_setup, seconds=seconds, repeats=repeats
    )
    plain = _without_hill(mjcf.thumb_spec(load="medium")).compile()
    plain.opt.timestep = 5e-4
    pd = mujoco.MjData(plain)
    previous = mujoco.get_mjcb_control()
    mujoco.set_mjcb_control(lambda m, d: None)
    try:
        out["noop_ms_per_sim_s"] = _ms_per_sim_s(
            plain, pd, lambda: mujoco.mj_resetData(plain, pd), seconds=seconds, repeats=repeats
        )
    finally:
        mujoco.set_mjcb_control(previous)
    out["hill_over_native"] = out["hill_ms_per_sim_s"] / out["native_ms_per_sim_s"]
    return out


def run_over_bare_loop(seconds: float = 1.0, repeats: int = 7) -> dict:
    """``simulation.run`` (samples every step, warning and muscle checks) against a bare
    ``mj_step`` loop on the same rig: the Imed thumb at 0.5 ms steps flexing from
    0.3 rad under the maximal contraction's stimulation (a delayed schedule, as the
    experiments run it). Measured in one process, the two interleaved, so that load from
    other processes falls on both alike; the figure is the median of the per-pair ratios.
    """
    import mujoco

    from forearm_sim.coupling.simulation import Rig, run, stimulation_schedule
    from forearm_sim.experiments.mujoco_runs import maximal_stimulation

    rig = Rig.thumb(load="medium", activation="methods", timestep=5e-4)
    stim = rig.muscles["fpl"].stimulation_id
    n = int(round(seconds / rig.model.opt.timestep))
    u = stimulation_schedule(
        *maximal_stimulation(seconds), rig.muscles["fpl"].muscle.activation.delay
    )

    def bare():
        rig.reset({"ip": 0.3})
        rig.data.ctrl[stim] = 0.6
        t0 = time.perf_counter()
        for _ in range(n):
            mujoco.mj_step(rig.model, rig.data)
        return (time.perf_counter() - t0) * 1e3 / seconds

    def loop():
        rig.reset({"ip": 0.3})
        t0 = time.perf_counter()
        run(rig, seconds, stimulation={"fpl": u})
        return (time.perf_counter() - t0) * 1e3 / seconds

    bare(), loop()  # warm up (compilation, caches)
    pairs = [(bare(), loop()) for _ in range(repeats)]
    rig.close()
    b, r = np.array(pairs).T
    return {
        "bare_loop_ms_per_sim_s": float(np.median(b)),
        "run_ms_per_sim_s": float(np.median(r)),
        "run_over_bare_loop": float(np.median(r / b)),
    }


def env_over_physics(steps: int = 200, repeats: int = 7) -> dict:
    """The ``wrist_posture`` task's env step (action check, delay lines, 10 physics steps
    with the muscle checks, observation, reward) against a raw loop of the same physics
    steps: the same physics, reset, stepped with plain ``mj_step`` with the same
    stimulations written straight into ``ctrl`` (no delay line). The two interleaved in
    one process; the figure is the median of the per-pair ratios. Also the wall µs of one
    env step and of its raw physics.
    """
    import mujoco

    from forearm_sim import tasks

    env = tasks.load("wrist_posture", task_kwargs={"random": 0})
    n_sub = int(round(env.control_timestep() / env.physics.model.opt.timestep))
    actions = np.random.default_rng(0).uniform(0, 1, size=(steps, len(env.task.muscles)))
    stim = [env.physics.model.actuator(f"{m}_stimulation").id for m in env.task.muscles]

    def stepped():
        env.reset()
        t0 = time.perf_counter()
        for a in actions:
            env.step(a)
        return (time.perf_counter() - t0) / steps

    def raw():
        env.reset()
        m, d = env.physics.model.ptr, env.physics.data.ptr
        t0 = time.perf_counter()
        for a in actions:
            d.ctrl[stim] = a
            for _ in range(n_sub):
                mujoco.mj_step(m, d)
        return (time.perf_counter() - t0) / steps

    stepped(), raw()  # warm up
    pairs = [(stepped(), raw()) for _ in range(repeats)]
    e, r = np.array(pairs).T
    return {
        "env_step_us": float(np.median(e)) * 1e6,
        "env_raw_physics_us": float(np.median(r)) * 1e6,
        "env_over_physics": float(np.median(e / r)),
    }


def rollout_speedup(trials: int = 64, seconds: float = 1.0, repeats: int = 3) -> dict:
    """``mujoco.rollout`` of ``trials`` maximal FPL contractions (u = 1 for ``seconds`` s
    at 0.5 ms steps on the Imed thumb, starting angles 0-0.5 rad) on one and on two
    threads: the native Hill callbacks hold no GIL, so threads step trials in parallel.
    Also checks that the rollouts are bitwise equal to a serial ``mj_step`` loop.
    """
    import mujoco
    from mujoco import rollout

    from forearm_sim.coupling.simulation import Rig

    rig = Rig.thumb(load="medium", activation="methods", timestep=5e-4)
    model = rig.model
    n = int(round(seconds / model.opt.timestep))
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    states = []
    for q in np.linspace(0.0, 0.5, trials):
        rig.reset({"ip": float(q)})
        s = np.empty(mujoco.mj_stateSize(model, spec))
        mujoco.mj_getState(model, rig.data, s, spec)
        states.append(s)
    states = np.array(states)
    control = np.zeros((1, n, model.nu))
    control[..., rig.muscles["fpl"].stimulation_id] = 1.0

    timings = {}
    results = {}
    for threads in (1, 2):
        with rollout.Rollout(nthread=threads) as r:
            datas = [mujoco.MjData(model) for _ in range(threads)]
            r.rollout(model, datas, states, control)  # warm up the pool
            times = []
            for _ in range(repeats):
                t0 = time.perf_counter()
                out_states, _ = r.rollout(model, datas, states, control)
                times.append(time.perf_counter() - t0)
        timings[threads] = float(np.median(times))
        results[threads] = out_states
    serial = np.empty_like(results[1][:, -1])
    d = rig.data
    for k, s in enumerate(states):
        mujoco.mj_setState(model, d, s, spec)
        for _ in range(n):
            d.ctrl[:] = control[0, 0]
            mujoco.mj_step(model, d)
        mujoco.mj_getState(model, d, serial[k], spec)
    rig.close()
    return {
        "rollout_s_1_thread": timings[1],
        "rollout_s_2_threads": timings[2],
        "rollout_speedup_2_threads": timings[1] / timings[2],
        "rollout_bitwise_equal_to_serial": bool(
            np.array_equal(results[1][:, -1], serial) and np.array_equal(results[2], results[1])
        ),
        "rollout_trials": trials,
    }


def _bench_stroke():
    """A 2 s synthetic stroke at 143 Hz (both wrist axes moving, EMG varying)."""
    from forearm_sim.experiments import backhand

    t = np.arange(0.0, 2.0 + 1e-9, 1 / 143)
    return backhand.Stroke(
        kin_time=t,
        flexion=np.radians(-20 + 25 * np.sin(2 * np.pi * t)),
        deviation=np.radians(5 + 15 * np.sin(np.pi * t)),
        emg_time=t,
        emg=0.3 + 0.2 * np.sin(3 * t),
        impact=1.0,
    )


def replay_ms_per_stroke(repeats: int = 5) -> dict:
    """Median wall ms to replay a 2 s stroke (dynamic variant) at 0.5 ms steps: kinematic
    posing of the wrist model at every step, then the muscle integration."""
    from forearm_sim.experiments import backhand

    stroke = _bench_stroke()
    kin = backhand.WristKinematics()
    backhand.replay(stroke, [backhand.Variant.DYNAMIC], kinematics=kin)  # warm up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        backhand.replay(stroke, [backhand.Variant.DYNAMIC], kinematics=kin)
        times.append((time.perf_counter() - t0) * 1e3)
    return {"replay_ms_per_stroke": float(np.median(times))}


def machine() -> dict:
    return {
        "machine": platform.machine(),
        "processor": platform.processor() or "",
        "python": platform.python_version(),
        "system": platform.system(),
    }


def sweep_figures(repeats: int = 50) -> dict:
    """One muscle-only isometric run (appendix A's 1 s contraction), one 2 s backhand
    replay on prepared kinematics (what a sweep sample costs), and the sweep's rate on a
    warm local cluster of 1 and 2 worker processes."""
    from forearm_sim.experiments import backhand, sweeps
    from forearm_sim.experiments import sensitivity as sa
    from forearm_sim.experiments.muscle import isometric_contraction
    from forearm_sim.muscle.scaling import ecrb

    t, u = sa.base_stimulation()
    m = sa.base_muscle()
    isometric_contraction(t, u, muscle=m)
    iso = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        isometric_contraction(t, u, muscle=m)
        iso.append((time.perf_counter() - t0) * 1e3)
    motions = backhand.prepare(_bench_stroke(), [backhand.Variant.DYNAMIC])
    ecrb_muscle = Musculotendon(ecrb(), "methods")
    backhand.replay_prepared(motions, ecrb_muscle)
    replay = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        backhand.replay_prepared(motions, ecrb_muscle)
        replay.append((time.perf_counter() - t0) * 1e3)
    spec = sweeps.load_spec("isometric-fpl")
    rate1 = sweeps.throughput(spec, workers=1)
    rate2 = sweeps.throughput(spec, workers=2)
    return {
        "isometric_run_ms": float(np.median(iso)),
        "backhand_run_ms": float(np.median(replay)),
        "sweep_samples_per_s_1w": rate1,
        "sweep_samples_per_s_2w": rate2,
        "sweep_efficiency_2w": rate2 / (2.0 * rate1),
    }


def wrist_muscles(seconds: float = 1.0, repeats: int = 5) -> dict:
    """Wall ms per simulated second of the free wrist (0.5 ms steps) with every registered
    wrist muscle stimulated at u = 0.6, against the same wrist with ECRB alone (the others
    deleted from its spec), and their ratio (issue 13's goal: <= 2.5 for five muscles);
    and µs per step of the wrist with no muscle at all (its tendons kept)."""
    import mujoco

    from forearm_sim import models as mjcf
    from forearm_sim import registry
    from forearm_sim.coupling import callbacks

    def wrist(keep):
        spec = mujoco.MjSpec.from_file(str(mjcf.path(mjcf.WRIST)))
        for name in registry.names(registry.Model.WRIST):
            if name not in keep:
                callbacks.remove_muscle(spec, name)
        model = spec.compile()  # self-describing: its muscles attach from the numerics
        model.opt.timestep = 5e-4
        return model

    out = {}
    every = registry.names(registry.Model.WRIST)
    for key, keep in (("wrist_all", every), ("wrist_ecrb", ("ecrb",)), ("wrist_bare", ())):
        model = wrist(keep)
        data = mujoco.MjData(model)
        hs = callbacks.muscles_of(model)

        def setup(model=model, data=data, hs=hs):
            mujoco.mj_resetData(model, data)
            callbacks.initialize(model, data)
            for h in hs:
                data.ctrl[h.stimulation_id] = 0.6

        out[f"{key}_ms_per_sim_s"] = _ms_per_sim_s(
            model, data, setup, seconds=seconds, repeats=repeats
        )
        out[f"{key}_muscles"] = len(hs)
    out["wrist_all_over_ecrb"] = out["wrist_all_ms_per_sim_s"] / out["wrist_ecrb_ms_per_sim_s"]
    # Without any muscle: the geometry (five spatial tendons through the MRI centroid
    # sites and the wrapping capstans) and the two joints, at rest; µs per 0.5 ms step.
    out["wrist_bare_us_per_step"] = out.pop("wrist_bare_ms_per_sim_s") / 2.0
    del out["wrist_bare_muscles"]
    return out


def estimation_s() -> dict:
    """Wall time of the virtual subject's full session (11 MVCs, 72 quick releases, 120
    stretches) recorded into files, and of its estimation from them (with the 200-sample
    bootstrap), s."""
    import tempfile
    from pathlib import Path

    from forearm_sim.experiments import estimation, subject
    from forearm_sim.io.session import read_session

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        subject.write_session(Path(tmp))
        t1 = time.perf_counter()
        estimation.estimate(read_session(tmp))
        t2 = time.perf_counter()
    return {"subject_session_s": t1 - t0, "estimate_session_s": t2 - t1}


def cli_startup_s(repeats: int = 7) -> dict:
    """Wall time of ``forearm-sim --version`` in a new process (the interpreter's start
    included), median of ``repeats``, s: what every command costs before it does anything."""
    import subprocess
    import sys

    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        subprocess.run(
            [sys.executable, "-m", "forearm_sim.cli", "--version"], check=True, capture_output=True
        )
        times.append(time.perf_counter() - t0)
    return {"cli_startup_s": float(np.median(times))}


def run() -> dict:
    result = cli_startup_s()
    result.update(muscle_step_us())
    result.update(mujoco_coupling())
    result.update(wrist_muscles())
    result.update(run_over_bare_loop())
    result.update(env_over_physics())
    result.update(rollout_speedup())
    result.update(replay_ms_per_stroke())
    result.update(sweep_figures())
    result.update(estimation_s())
    result["machine"] = machine()
    return result
