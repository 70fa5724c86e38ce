"""The thesis's series-stiffness protocol (ch.2 §2.4): torque-motor rotations of 3, 5 and
10 deg in 9, 15 and 30 ms, stretch and release, from holds of 0.25, 0.75 and 1.25 N m.

The thesis made 5 repeats of each (45 trials); a deterministic model gives the same
numbers every repeat, so each condition runs once. The fibre stiffness is recovered as
the thesis did, springs in series: kf = kt kT / (kt - kT), with kT the measured static
stiffness and kt the tendon's stiffness at the initial force.
"""

from __future__ import annotations

import numpy as np

from forearm_sim.experiments.mujoco_runs import stretch

ROTATIONS = ((3.0, 9.0), (5.0, 15.0), (10.0, 30.0))  # deg, ms
TORQUES = (0.25, 0.75, 1.25)  # N m
DIRECTIONS = ("stretch", "release")
COLUMNS = (
    "torque_Nm",
    "activation",
    "initial_force_N",
    "amplitude_deg",
    "duration_ms",
    "direction",
    "static_stiffness_Nm_per_rad",
    "static_stiffness_N_per_mm",
    "ramp_end_stiffness_N_per_mm",
    "model_series_stiffness_N_per_mm",
    "tendon_stiffness_N_per_mm",
    "secf_stiffness_N_per_mm",
    "recovered_secf_stiffness_N_per_mm",
)


def recovered_fibre_stiffness(k_total, k_tendon):
    """kf = kt kT / (kt - kT), springs in series (any consistent units)."""
    return k_tendon * k_total / (k_tendon - k_total)


def protocol(*, progress=None, rotations=ROTATIONS, torques=TORQUES) -> list[dict]:
    """Runs every condition; returns one row (dict) per trial, keys :data:`COLUMNS`."""
    rows = []
    conditions = [(r, t, d) for t in torques for r in rotations for d in DIRECTIONS]
    for k, ((amp, ms), torque, direction) in enumerate(conditions):
        s = stretch(
            muscle="fpl", amplitude_deg=amp, duration_ms=ms, torque_nm=torque, direction=direction
        ).summary
        row = {c: s[c] for c in COLUMNS if c in s}
        row["recovered_secf_stiffness_N_per_mm"] = recovered_fibre_stiffness(
            s["static_stiffness_N_per_mm"], s["tendon_stiffness_N_per_mm"]
        )
        rows.append(row)
        if progress is not None:
            progress(k + 1, len(conditions))
    return rows


def table_columns(rows) -> dict[str, np.ndarray | list]:
    return {c: [r[c] for r in rows] for c in COLUMNS}
