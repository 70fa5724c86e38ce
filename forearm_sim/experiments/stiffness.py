"""The thesis's series-stiffness protocol (ch.2 §2.4): torque-motor rotations of 3, 5 and
10 deg in 9, 15 and 30 ms, stretch and release, from holds of 0.25, 0.75 and 1.25 N m.

The thesis made 5 repeats of each (45 trials); a deterministic model gives the same
numbers every repeat, so each condition runs once. The fibre stiffness is recovered as
the thesis did, springs in series: kf = kt kT / (kt - kT), with kT the measured static
stiffness and kt the tendon's stiffness at the initial force, and set beside the thesis's
fig. 2.6 lines (its recovered SECf stiffness against force, per rotation) and the model's
SECf law at the hold activation (fig. 2.9).

Where the recovered stiffness differs from the law (measured, see the report): the CC
yields. Under the stretch the CC force rises above its isometric value and the eccentric
F-V branch lets the CC lengthen, so part of the imposed length change is taken up by the
CC, not by the springs; the recovered kf is therefore below the SECf law, by more the
later it is read and the larger the rotation. ``recovered_secf_stiffness_*`` are given
at the ramp's end, in the static window and in the late window (10-20 ms), with the CC's
share of the stretch.
"""

from __future__ import annotations

import numpy as np

from forearm_sim import thesis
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
    "static_window_start_ms",
    "static_window_end_ms",
    "motor_settle_ms",
    "static_stiffness_Nm_per_rad",
    "static_stiffness_N_per_mm",
    "ramp_end_stiffness_N_per_mm",
    "late_stiffness_N_per_mm",
    "model_series_stiffness_N_per_mm",
    "tendon_stiffness_N_per_mm",
    "secf_stiffness_N_per_mm",
    "fl_slope_N_per_mm",
    "recovered_secf_stiffness_N_per_mm",
    "recovered_secf_stiffness_ramp_end_N_per_mm",
    "recovered_secf_stiffness_late_N_per_mm",
    "thesis_fig2_6_secf_stiffness_N_per_mm",
    "cc_share_of_stretch_ramp_end",
    "cc_share_of_stretch_static",
    "cc_share_of_stretch_late",
)


def fig2_6_secf_stiffness(amplitude_deg: float, force: float) -> float:
    """The thesis's fig. 2.6 line for a rotation at an initial force, N/mm."""
    slope, intercept = thesis.FIG2_6_SECF_LINES[amplitude_deg]
    return slope * force + intercept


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
        row["static_window_start_ms"], row["static_window_end_ms"] = s["static_window_ms"]
        for suffix, key in (
            ("", "static_stiffness_N_per_mm"),
            ("_ramp_end", "ramp_end_stiffness_N_per_mm"),
            ("_late", "late_stiffness_N_per_mm"),
        ):
            row[f"recovered_secf_stiffness{suffix}_N_per_mm"] = recovered_fibre_stiffness(
                s[key], s["tendon_stiffness_N_per_mm"]
            )
        row["thesis_fig2_6_secf_stiffness_N_per_mm"] = fig2_6_secf_stiffness(
            amp, s["initial_force_N"]
        )
        row["trial"] = k
        rows.append(row)
        if progress is not None:
            progress(k + 1, len(conditions))
    stacked = {c: np.concatenate([s[c] for s in series]) for c in series[0]}
    return rows, stacked


def table_columns(rows) -> dict[str, np.ndarray | list]:
    return {c: [r[c] for r in rows] for c in COLUMNS}
