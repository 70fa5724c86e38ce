"""Measures the coupling's step limits and accuracy that docs/mujoco.md's coupling section quotes.

The thesis's maximal contraction (0 -> 1 in 50 ms, FPL's "methods" activation) on the
thumb from full extension with each inertial load, and on the free wrist (ECRB and ECRL
maximal, the other prime movers at 0.3 of it), at steps from 0.5 to 16 ms against a
0.05 ms run. Errors are compared until the reference reaches a range limit (the thumb:
90 deg for the force, 99 deg for the angle; the wrist: within 1 deg of a limit): how a
run bounces off a hard stop depends on the step.

    python scripts/coupling_accuracy.py                     # about a minute
    python scripts/coupling_accuracy.py --integrator euler  # the force coupled explicitly

Under ``euler`` MuJoCo treats no actuator velocity derivative implicitly, so the
muscle's force enters each step explicitly: the coupling an actuator plugin would get
without a gain MuJoCo can differentiate (docs/mujoco.md, "why a plugin").
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from forearm_sim.coupling.simulation import Rig, run, stimulation_schedule
from forearm_sim.errors import MujocoWarningError, MuscleStateError
from forearm_sim.experiments import mujoco_runs

DURATION = 0.35
STEPS = (5e-4, 1e-3, 2e-3, 4e-3, 8e-3, 16e-3)
REFERENCE_STEP = 5e-5
INTEGRATORS = {"implicitfast": 3, "euler": 0}  # mjtIntegrator
_integrator = INTEGRATORS["implicitfast"]


def _run(rig: Rig, levels: dict[str, float], reset) -> dict[str, np.ndarray]:
    time, stim = mujoco_runs.maximal_stimulation(DURATION)
    try:
        rig.model.opt.integrator = _integrator
        reset(rig)
        schedules = {
            name: stimulation_schedule(
                time, level * stim, rig.muscles[name].muscle.activation.delay
            )
            for name, level in levels.items()
        }
        return run(rig, DURATION, stimulation=schedules)
    finally:
        rig.close()


def thumb(load: str, dt: float):
    rig = Rig.thumb(load=load, activation="methods", timestep=dt)
    return _run(rig, {"fpl": 1.0}, lambda r: r.reset({"ip": 0.0}))


def wrist(dt: float):
    rig = Rig.wrist(activation="methods", timestep=dt)
    levels = {name: 1.0 if name in ("ecrb", "ecrl") else 0.3 for name in rig.muscles}
    return _run(rig, levels, lambda r: r.reset({}))


def _errors(cols, ref, until_force, until_angle, muscles, joints):
    t, t_ref = cols["time_s"], ref["time_s"]
    sel = t <= until_force
    force = max(
        np.max(np.abs(cols[f"{m}_force_N"][sel] - np.interp(t[sel], t_ref, ref[f"{m}_force_N"])))
        / ref[f"{m}_force_N"].max()
        for m in muscles
    )
    sel = t < until_angle
    angle = max(
        np.max(
            np.abs(cols[f"{j}_angle_rad"][sel] - np.interp(t[sel], t_ref, ref[f"{j}_angle_rad"]))
        )
        for j in joints
    )
    return force, angle


def report(name, simulate, until, muscles, joints):
    ref = simulate(REFERENCE_STEP)
    until_force, until_angle = until(ref)
    rows = []
    for dt in STEPS:
        try:
            cols = simulate(dt)
        except (MujocoWarningError, MuscleStateError) as e:
            rows.append(f"{dt * 1e3:g} ms: {type(e).__name__}")
            continue
        force, angle = _errors(cols, ref, until_force, until_angle, muscles, joints)
        rows.append(f"{dt * 1e3:g} ms: force {100 * force:.2f} %, angle {angle:.4f} rad")
    print(f"{name} (force until {until_force:.3f} s, angle until {until_angle:.3f} s)")
    for row in rows:
        print("   ", row)


def main() -> None:
    global _integrator
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--integrator", choices=sorted(INTEGRATORS), default="implicitfast")
    _integrator = INTEGRATORS[parser.parse_args().integrator]

    def thumb_until(ref):
        a = ref["ip_angle_rad"]
        t = ref["time_s"]
        return t[np.argmax(a >= math.radians(90.0))], t[np.argmax(a >= math.radians(99.0))]

    for load in ("none", "small", "medium", "large"):
        report(
            f"thumb, load {load}",
            lambda dt, load=load: thumb(load, dt),
            thumb_until,
            ["fpl"],
            ["ip"],
        )

    probe = Rig.wrist()
    joints = [probe.model.joint(j).name for j in range(probe.model.njnt)]
    limits = {j: probe.model.jnt_range[probe.model.joint(j).id] for j in joints}
    muscles = list(probe.muscles)
    probe.close()

    def wrist_until(ref):
        near = np.zeros(ref["time_s"].shape, dtype=bool)
        for j, (lo, hi) in limits.items():
            a = ref[f"{j}_angle_rad"]
            near |= (a <= lo + math.radians(1.0)) | (a >= hi - math.radians(1.0))
        t = ref["time_s"][np.argmax(near)] if near.any() else ref["time_s"][-1]
        return t, t

    report("wrist, five muscles", wrist, wrist_until, muscles, joints)


if __name__ == "__main__":
    main()
