"""Each reconstruction of a lost thesis value against the stated facts it must satisfy."""

import math

import numpy as np
from numpy.testing import assert_allclose

from forearm_sim import reconstruction as rc
from forearm_sim import thesis
from forearm_sim.experiments.muscle import mvc_torque_angle
from forearm_sim.musculotendon import Musculotendon
from forearm_sim.parameters import TendonModel, fpl
from forearm_sim.scaling import ecrb


def test_tendon_stiffness_scaling_is_0_7026():
    assert_allclose(rc.TENDON_STIFFNESS_SCALE, 0.7026, atol=1e-4)


def test_tendon_exponent_gives_linear_modulus_1_2_gpa():
    # Fact: linear-region modulus ~1.2 GPa (line fit over 30 N..Po), within 2 %.
    assert_allclose(rc.tendon_line_fit().modulus, 1.2e9, rtol=0.02)


def test_tendon_strain_at_po_is_2_1_percent():
    strain = rc.thesis_strain(thesis.FPL_MAX_ISOMETRIC_FORCE / thesis.FPL_TENDON_CSA)[0]
    assert_allclose(strain * 100, 2.1, atol=0.05)


def test_line_fit_coefficients_match_digest():
    fit = rc.tendon_line_fit()
    assert_allclose(fit.slope_mpa_per_percent, 12.1, atol=0.1)
    assert_allclose(fit.intercept_mpa, -6.7, atol=0.1)


def test_rack_ross_modulus_is_the_scaled_stiffness():
    # E L/A of the MRI tendon at 100 N equals 0.7026 x Rack & Ross k(100 N) x L/A.
    f = 100.0
    k = 0.70256 * 39.06e3 * (f**0.30 - 1)
    assert_allclose(rc.tendon_modulus(f / 8.42e-6), k * 0.1317 / 8.42e-6, rtol=1e-4)


def test_force_length_points_from_sec_laws():
    (xs, fs), (xl, fl_) = rc.force_length_points()
    assert_allclose([xs, xl], [0.93, 1.27], atol=0.005)
    assert (fs, fl_) == (0.65, 0.64)


def test_sec_stretch_at_po_is_7_8_mm():
    m = Musculotendon(fpl())
    stretch = m.reference_mtu_length() - m.params.optimal_fiber_length - 0.1317
    assert_allclose(stretch, 7.8e-3, atol=0.05e-3)


def test_mvc_torque_angle_peaks_at_0_52_rad_with_stated_ends():
    ta = mvc_torque_angle()
    assert abs(ta.angle[np.argmax(ta.torque)] - 0.52) < 0.005
    assert abs(ta.at(0.0) - 0.64) < 0.02
    assert abs(ta.at(math.radians(60)) - 0.65) < 0.02
    assert_allclose(ta.torque.max(), 1.39, rtol=0.01)  # 161.3 N x 8.6 mm


def test_mvc_torque_angle_with_curve_tendon_is_close():
    # The widths are computed with the thesis's line tendon. The integrated curve is more
    # compliant at low force, so with it the end points move (0.662 at 0 deg measured);
    # they stay within 0.03 of the stated values.
    ta = mvc_torque_angle(Musculotendon(fpl(tendon_model=TendonModel.CURVE)))
    assert abs(ta.angle[np.argmax(ta.torque)] - 0.52) < 0.005
    assert abs(ta.at(0.0) - 0.64) < 0.03
    assert abs(ta.at(math.radians(60)) - 0.65) < 0.03


def test_ecrb_moment_arm_ratio():
    assert_allclose(rc.ECRB_EXTENSION_MOMENT_ARM / rc.ECRB_RADIAL_MOMENT_ARM, 1.28, rtol=0.005)


def test_ecrb_neutral_length_anchors_cc_at_lo_under_mvc():
    m = Musculotendon(ecrb())
    assert_allclose(m.reference_mtu_length(), 0.296, rtol=1e-12)
    state = m.equilibrium(0.296, 1.0)
    assert_allclose(state.cc_length, ecrb().optimal_fiber_length, rtol=1e-6)
