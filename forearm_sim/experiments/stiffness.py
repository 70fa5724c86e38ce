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
    "trial",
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


RECORDED = ((10.0, 30.0), 0.75, "stretch")  # the trial written to run.rrd


def protocol(*, progress=None, rotations=ROTATIONS, torques=TORQUES, rrd=None):
    """Runs every condition.

    Args:
        rrd: Optional path: the trial :data:`RECORDED` (or the first) is recorded there.

    Returns:
        (rows, series): one dict per trial with keys :data:`COLUMNS`, and every trial's
        time series stacked, with a ``trial`` index column.
    """
    rows, series = [], []
    conditions = [(r, t, d) for t in torques for r in rotations for d in DIRECTIONS]
    recorded = RECORDED if RECORDED in conditions else conditions[0]
    for k, ((amp, ms), torque, direction) in enumerate(conditions):
        this = ((amp, ms), torque, direction)
        result = stretch(
            muscle="fpl",
            amplitude_deg=amp,
            duration_ms=ms,
            torque_nm=torque,
            direction=direction,
            rrd=rrd if this == recorded else None,
        )
        s = result.summary
        cols = {"trial": np.full(len(result.columns["time_s"]), float(k))}
        for c in (
            "time_s",
            "ip_angle_rad",
            "ip_motor_torque_Nm",
            "fpl_force_N",
            "fpl_mtu_length_m",
            "fpl_cc_length_m",
        ):
            cols[c] = result.columns[c]
        series.append(cols)
        row = {c: s[c] for c in COLUMNS if c in s}
        row["recovered_secf_stiffness_N_per_mm"] = recovered_fibre_stiffness(
            s["static_stiffness_N_per_mm"], s["tendon_stiffness_N_per_mm"]
        )
        row["trial"] = k
        rows.append(row)
        if progress is not None:
            progress(k + 1, len(conditions))
    stacked = {c: np.concatenate([s[c] for s in series]) for c in series[0]}
    return rows, stacked


def table_columns(rows) -> dict[str, np.ndarray | list]:
    return {c: [r[c] for r in rows] for c in COLUMNS}
