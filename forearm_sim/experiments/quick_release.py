"""The quick-release experiment of chapter 2 §2.3 (fig. 2.2) in the MuJoCo thumb.

The subject holds an isometric contraction against the torque motor (0.25 / 0.75 /
1.25 N m at 10, 30 or 40 deg of IP flexion); the motor's torque is then stepped down
(concentric) or up (eccentric) while the effort, the stimulation here, stays constant.
Torque, angle and angular velocity are recorded; the force at peak velocity is one point
of the force-velocity relation (:mod:`forearm_sim.experiments.estimation` reads it).

The apparatus: the motor drives the phalanx through a shaft whose inertia the thesis does
not print; here it is the thesis's Ismall load bar (50 g at 7 cm, 2.45e-4 kg m^2), on the
motor's side of the torque transducer. The transducer reads the torque between the
phalanx and the shaft, tau = F r - I_phalanx * acceleration: at peak velocity exactly
the muscle's torque. The torque step is a 2 ms ramp (a motor's torque cannot jump).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from forearm_sim import models as mjcf
from forearm_sim import registry, thesis
from forearm_sim.coupling.simulation import Rig, run
from forearm_sim.errors import ParameterError
from forearm_sim.experiments.mujoco_runs import (
    Result,
    _finish,
    _recorder,
    _signed_moment_arm,
    activation_for_torque,
)

APPARATUS_LOAD = "small"  # the shaft's inertia: Ismall, see the module docstring
TIMESTEP = 1e-4  # s: the shaft-loaded phalanx on its SEC rings at about 12 Hz
HOLD_S = 0.05  # s of isometric hold before the step
RAMP_S = 0.002  # s: the torque step's ramp
AFTER_S = 0.15  # s recorded after the step


def quick_release(
    *,
    start_angle_deg: float,
    step_torque_nm: float,
    hold_torque_nm: float | None = None,
    activation: float | None = None,
    muscle: str = "fpl",
    after_s: float = AFTER_S,
    rrd: Path | None = None,
    changes: Mapping[str, float] | None = None,
    muscle_file=None,
) -> Result:
    """A torque step from an isometric hold, stimulation constant (thesis fig. 2.2).

    Args:
        hold_torque_nm: Isometric hold torque, N m, > 0; the steady stimulation that holds
            it at the start angle is found here (as the subject's effort). Or give
        activation: The hold's activation (the effort), in (0, 1].
        start_angle_deg: IP flexion of the hold, deg.
        step_torque_nm: Motor torque after the step, N m, >= 0: below the hold a
            concentric release, above it an eccentric step.
        after_s: Time recorded after the step, s.
        changes, muscle_file: The muscle (see :func:`forearm_sim.coupling.simulation.Rig.of`).

    Returns:
        Columns ``time_s``, ``ip_angle_rad``, ``ip_velocity_rad_s``,
        ``transducer_torque_Nm`` (flexion positive) and the rig's standard series; the
        summary has the hold, the step and the peak velocity's sample.
    """
    entry = registry.muscle(muscle)
    if entry.model is not registry.Model.THUMB:
        raise ParameterError(
            f"quick release is a thumb experiment, got muscle {muscle!r}", "muscle"
        )
    if (hold_torque_nm is None) == (activation is None):
        raise ParameterError(
            "give exactly one of hold_torque_nm or activation", "hold_torque_nm", "activation"
        )
    if activation is not None and not 0 < activation <= 1:
        raise ParameterError(f"activation must be in (0, 1], got {activation!r}", "activation")
    if not (math.isfinite(step_torque_nm) and step_torque_nm >= 0):
        raise ParameterError(
            f"step_torque_nm must be a finite number >= 0, got {step_torque_nm!r}", "step_torque_nm"
        )
    if not (math.isfinite(start_angle_deg) and -10.0 < start_angle_deg < 100.0):
        raise ParameterError(
            f"start_angle_deg must be within the joint's range (-10, 100), got {start_angle_deg!r}",
            "start_angle_deg",
        )
    rig = Rig.of(
        muscle, load=APPARATUS_LOAD, timestep=TIMESTEP, changes=changes, muscle_file=muscle_file
    )
    try:
        h = rig.muscles[muscle]
        theta0 = math.radians(start_angle_deg)
        rig.reset({entry.joint: theta0})
        arm = -_signed_moment_arm(rig, entry, entry.joint)  # > 0: the muscle flexes
        if activation is None:
            activation = activation_for_torque(
                h.muscle, h.mtu_length(rig.data), hold_torque_nm, arm
            )
        rig.reset({entry.joint: theta0}, activation={muscle: activation})
        hold = h.force(rig.data) * arm
        motor = f"{entry.joint}_motor"
        mjcf.set_torque_motor(rig.model, motor)
        mjcf.enable_motor(rig.model)
        i_motor = rig.model.actuator(motor).id
        dof = rig.joint(entry.joint)[1]
        inertia = float(mjcf.mass_matrix(rig.model, rig.data)[dof, dof])
        i_phalanx = inertia - mjcf.LOADS[APPARATUS_LOAD] * thesis.LOAD_BAR_RADIUS**2

        def control(r, t):
            s = min(max((t - HOLD_S) / RAMP_S, 0.0), 1.0)
            r.data.ctrl[i_motor] = -(hold + (step_torque_nm - hold) * s)

        control(rig, 0.0)
        rec = _recorder(rrd, rig)
        cols = run(
            rig,
            HOLD_S + RAMP_S + after_s,
            stimulation={muscle: lambda t: activation},
            control=control,
            recorder=rec,
        )
        _finish(rec)
    finally:
        rig.close()
    joint = entry.joint
    force = cols[f"{muscle}_force_N"]
    acc = cols[f"{joint}_acceleration_rad_s2"]
    cols["transducer_torque_Nm"] = force * arm - i_phalanx * acc
    velocity = cols[f"{joint}_velocity_rad_s"]
    after = cols["time_s"] > HOLD_S
    concentric = step_torque_nm < hold
    k = np.flatnonzero(after)[np.argmax((velocity if concentric else -velocity)[after])]
    summary = {
        "experiment": "quick_release",
        "muscle": muscle,
        "direction": "concentric" if concentric else "eccentric",
        "start_angle_deg": start_angle_deg,
        "hold_torque_Nm": float(hold),
        "step_torque_Nm": step_torque_nm,
        "activation": float(activation),
        "moment_arm_m": arm,
        "release_s": HOLD_S,
        "ramp_s": RAMP_S,
        "apparatus_inertia_kgm2": inertia - i_phalanx,
        "phalanx_inertia_kgm2": i_phalanx,
        "peak_velocity_rad_s": float(velocity[k]),
        "time_of_peak_velocity_s": float(cols["time_s"][k]),
        "angle_at_peak_velocity_rad": float(cols[f"{joint}_angle_rad"][k]),
        "force_at_peak_velocity_N": float(force[k]),
        "max_angle_rad": float(cols[f"{joint}_angle_rad"].max()),
        "min_angle_rad": float(cols[f"{joint}_angle_rad"].min()),
        "dt_s": TIMESTEP,
    }
    return Result("quick_release", summary, cols)
