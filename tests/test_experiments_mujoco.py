"""The chapter 2-3 experiments in MuJoCo against the physics they must show."""

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from forearm_sim.experiments import mujoco_runs as X
from forearm_sim.experiments import muscle as mx
from forearm_sim.experiments import stiffness
from forearm_sim.muscle import signals


@pytest.fixture(scope="module")
def loads():
    return [X.inertia(load) for load in X.LOAD_NAMES]


def test_inertia_peak_velocity_falls_and_comes_later_with_load(loads):
    inertia = [r.summary["inertia_kgm2"] for r in loads]
    velocity = [r.summary["peak_velocity_rad_s"] for r in loads]
    when = [r.summary["time_of_peak_velocity_s"] for r in loads]
    assert np.all(np.diff(inertia) > 0)
    assert np.all(np.diff(velocity) < 0)
    assert np.all(np.diff(when) > 0)


def test_impulse_momentum_agrees_with_mujoco(loads):
    # Same muscle, same stimulation; the joint integrated two ways (semi-implicit MuJoCo vs
    # the thesis's impulse-momentum update), both second order: within 2e-3 rad (0.1 deg)
    # up to 90 deg (measured 0.59 / 0.44 / 0.29 mrad for Ismall / Imed / Ilarge).
    for r in loads:
        assert r.summary["impulse_momentum_max_angle_diff_rad"] < 2e-3
        # Compared over the whole flexion to 90 deg (reached at 0.19-0.22 s).
        until = r.summary["impulse_momentum_compared_until_s"]
        i = int(np.argmin(np.abs(r.columns["time_s"] - until)))
        assert r.columns["ip_angle_rad"][i] > np.radians(88.0)


def test_inertia_runs_stop_at_the_range_limit(loads):
    # The 100 deg range limit is a hard stop: overshoot at most 1 deg in every run.
    for r in loads:
        assert np.degrees(r.summary["max_angle_rad"]) <= 101.0
        assert np.degrees(r.columns["ip_angle_rad"].max()) > 99.0  # it did reach the stop


def test_mujoco_isometric_matches_muscle_alone():
    t, u = signals.isometric_stimulation("fast")
    mj = X.isometric(t, u).summary
    alone = mx.preset_isometric("fast").summary()
    assert_allclose(mj["peak_force_N"], alone["peak_force_N"], rtol=2e-3)
    assert_allclose(mj["peak_torque_Nm"], mj["peak_force_N"] * 8.6e-3, rtol=2e-3)


def test_small_quick_stretch_stiffness_matches_series_stiffness():
    """3 deg in 9 ms from 1.25 N m: at the ramp's end the measured stiffness is within 15 %
    of kt and kf in series; it is lower because the CC lengthens during the ramp (F-V), and
    lower still 1-3 ms later (static window) and 10-20 ms later (late window) as the CC
    keeps yielding: late < static < ramp-end < series."""
    s = X.stretch(muscle="fpl", amplitude_deg=3, duration_ms=9, torque_nm=1.25).summary
    series = s["model_series_stiffness_N_per_mm"]
    assert_allclose(s["ramp_end_stiffness_N_per_mm"], series, rtol=0.15)
    assert (
        s["late_stiffness_N_per_mm"]
        < s["static_stiffness_N_per_mm"]
        < s["ramp_end_stiffness_N_per_mm"]
        < series
    )
    assert s["static_window_ms"] == [1.0, 3.0]
    # The CC's share of the stretch grows through the windows.
    shares = [s[f"cc_share_of_stretch_{w}"] for w in ("ramp_end", "static", "late")]
    assert 0 < shares[0] < shares[1] < shares[2] < 1
    assert_allclose(s["initial_force_N"], 1.25 / 8.6e-3, rtol=1e-6)


def test_release_and_stretch_are_both_measured():
    for direction, sign in (("stretch", -1), ("release", 1)):
        s = X.stretch(
            muscle="fpl", amplitude_deg=5, duration_ms=15, activation=0.5, direction=direction
        ).summary
        assert np.sign(s["angle_change_rad"]) == sign  # FPL stretches on extension
        assert s["static_stiffness_N_per_mm"] > 0


def test_ecrb_stretch_total_torque_includes_passive_and_inertia():
    s = X.stretch(muscle="ecrb", amplitude_deg=10, duration_ms=100, torque_nm=0.3).summary
    assert s["angle_change_rad"] > 0  # flexion stretches ECRB
    # The motor's torque change exceeds the muscle's by about the passive stiffness.
    muscle_part = s["static_stiffness_N_per_mm"] * 1e3 * 0.015**2
    assert_allclose(s["static_stiffness_Nm_per_rad"] - muscle_part, 0.5, rtol=0.1)


def test_extension_to_radial_deviation_torque_ratio_is_moment_arm_ratio():
    s = X.stimulate().summary
    assert_allclose(s["torque_ratio"], 15.0 / 11.7, rtol=0.02)
    assert_allclose(s["peak_extension_transducer_force_N"], s["peak_extension_torque_Nm"] / 0.055)


def test_recovered_fibre_stiffness_identity():
    # kf = kt kT / (kt - kT) inverts springs in series exactly.
    kt, kf = 77.0, 23.0
    k_total = 1 / (1 / kt + 1 / kf)
    assert_allclose(stiffness.recovered_fibre_stiffness(k_total, kt), kf, rtol=1e-12)


def test_stretch_rejects_bad_arguments():
    with pytest.raises(ValueError, match="give exactly one of torque_nm or activation"):
        X.stretch(muscle="fpl", amplitude_deg=3, duration_ms=9)
    with pytest.raises(ValueError, match=r"torque_nm 5.0 N m exceeds what the muscle holds"):
        X.stretch(muscle="fpl", amplitude_deg=3, duration_ms=9, torque_nm=5.0)
    with pytest.raises(ValueError, match="unknown muscle 'pl'"):
        X.stretch(muscle="pl", amplitude_deg=3, duration_ms=9, activation=0.5)
    with pytest.raises(ValueError, match=r"amplitude_deg must be in \[0.001, 30\]"):
        X.stretch(muscle="fpl", amplitude_deg=-3, duration_ms=9, activation=0.5)


def test_pulse_train_is_the_thesis_protocol():
    t, v = X.pulse_train()
    positive = (v > 0).astype(float)
    edges = t[1:][np.diff(positive) > 0]  # each pulse's first (positive) phase
    assert len(edges) == 48  # 60 pps for 800 ms
    assert_allclose(np.diff(edges), 1 / 60, atol=1e-4)
    assert_allclose(np.abs(v).sum() / X.TRAIN["fs"], 48 * 0.2e-3, rtol=0.05)  # 0.2 ms each
    assert math.isclose(edges[0], 0.2, abs_tol=1e-4)


def test_stimulation_train_is_silent_before_and_after():
    # The surface-recorded train is biphasic (zero mean), so the EMG pipeline's mean
    # removal leaves no baseline: the muscle starts at rest and relaxes after the train.
    t, raw = X.pulse_train()
    assert abs(raw.mean()) < 1e-3 * np.abs(raw).max()
    u = signals.stimulation_from_emg(raw, fs=X.TRAIN["fs"])
    # (The zero-phase 3 Hz filter spreads the envelope ~0.15 s either side of the train.)
    before = t < X.TRAIN["start"] - 0.15
    after = t > X.TRAIN["start"] + X.TRAIN["duration"] + 0.3
    assert u[0] < 1e-3 and u[before].max() < 0.02 and u[after].max() < 0.02
    assert u.max() == 1.0
