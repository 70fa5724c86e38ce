"""Each reconstruction of a lost thesis value against the stated facts it must satisfy."""

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from forearm_sim import thesis
from forearm_sim.experiments.mujoco_runs import activation_for_torque
from forearm_sim.experiments.muscle import mvc_torque_angle
from forearm_sim.muscle import reconstruction as rc
from forearm_sim.muscle.musculotendon import Musculotendon, fl_argument, series_force
from forearm_sim.muscle.parameters import ForceLengthAxis, TendonModel, fpl
from forearm_sim.muscle.scaling import ecrb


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


KINEMATIC, CC = ForceLengthAxis.KINEMATIC, ForceLengthAxis.CC


def test_kinematic_force_length_points_are_stated_values():
    # Fact: F-L is measured on L = 1.01 Lo + r (0.52 rad - θ) (E = r θ, 8.6 mm, Lo 27.0 mm),
    # so 0° and 60° sit at 1.01 + 8.6 x 0.52 / 27.0 and 1.01 - 8.6 x (1.047 - 0.52) / 27.0.
    (xs, fs), (xl, fl_) = rc.force_length_points("kinematic")
    lo = rc.FPL_OPTIMAL_FIBER_LENGTH
    assert_allclose(xl, 1.01 + 8.6e-3 * 0.52 / lo, rtol=1e-12)
    assert_allclose(xs, 1.01 - 8.6e-3 * (math.radians(60) - 0.52) / lo, rtol=1e-12)
    assert_allclose([xs, xl], [0.842, 1.176], atol=5e-4)
    assert (fs, fl_) == (0.65, 0.64)


def test_cc_force_length_points_from_sec_laws():
    (xs, fs), (xl, fl_) = rc.force_length_points("cc")
    assert_allclose([xs, xl], [0.93, 1.27], atol=0.005)
    assert (fs, fl_) == (0.65, 0.64)


def test_unknown_force_length_axis_is_named():
    with pytest.raises(ValueError, match="unknown force-length axis 'fibre'"):
        rc.force_length_points("fibre")


def test_rest_is_1_01_lo_at_0_52_rad_on_the_kinematic_axis():
    m = Musculotendon(fpl())
    x, dx, dx_dmtu = fl_argument(0.0, m.reference_mtu_length(), m.packed)
    assert_allclose(x, 1.01, rtol=1e-12)
    assert dx == 0.0  # independent of the CC length (and so of the SEC stretch)
    # One radian of flexion shortens the muscle by 8.6 mm: x falls by 8.6 / 27.0.
    x1 = fl_argument(0.0, m.reference_mtu_length() - 8.6e-3, m.packed)[0]
    assert_allclose(x - x1, 8.6e-3 / rc.FPL_OPTIMAL_FIBER_LENGTH, rtol=1e-12)
    assert_allclose(dx_dmtu, 1.0 / rc.FPL_OPTIMAL_FIBER_LENGTH, rtol=1e-12)  # what the step's
    # sensitivities use


@pytest.mark.parametrize(("torque", "activation"), [(0.25, 0.18), (0.75, 0.54), (1.25, 0.90)])
def test_hold_activations_are_the_stated_ones(torque, activation):
    # Fact (ch.2 §2.3): 0.25 / 0.75 / 1.25 N m at 0.52 rad "corresponded to 0.18, 0.54 and
    # 0.90 activation".
    m = Musculotendon(fpl())
    a = activation_for_torque(m, m.reference_mtu_length(), torque, thesis.FPL_IP_MOMENT_ARM)
    assert abs(a - activation) <= 0.005


def test_cc_axis_contradicts_the_hold_activations():
    # The comparison option: the SEC stretch moves the CC across a narrow F-L curve.
    m = Musculotendon(fpl(force_length_axis=CC))
    a = [
        activation_for_torque(m, m.reference_mtu_length(), t, thesis.FPL_IP_MOMENT_ARM)
        for t in (0.25, 0.75, 1.25)
    ]
    assert_allclose(a, [0.238, 0.581, 0.904], atol=0.001)


def test_sec_stretch_at_po_is_7_8_mm():
    m = Musculotendon(fpl())
    stretch = m.reference_mtu_length() - m.params.optimal_fiber_length - 0.1317
    assert_allclose(stretch, 7.8e-3, atol=0.05e-3)


def test_mvc_torque_angle_has_the_stated_ends_and_peak():
    ta = mvc_torque_angle()
    assert abs(ta.at(0.0) - 0.64) <= 0.005 * 0.64
    assert abs(ta.at(math.radians(60)) - 0.65) <= 0.005 * 0.65
    assert_allclose(ta.torque.max(), 1.39, rtol=0.005)  # 161.3 N x 8.6 mm
    # The peak is where the kinematic length is Lo: 0.01 Lo / r past 0.52 rad (0.551 rad).
    peak = 0.52 + 0.01 * rc.FPL_OPTIMAL_FIBER_LENGTH / thesis.FPL_IP_MOMENT_ARM
    assert abs(ta.angle[np.argmax(ta.torque)] - peak) < 0.002


def test_mvc_torque_angle_on_the_cc_axis_peaks_at_0_52_rad():
    ta = mvc_torque_angle(Musculotendon(fpl(force_length_axis=CC)))
    assert abs(ta.angle[np.argmax(ta.torque)] - 0.52) < 0.005
    assert abs(ta.at(0.0) - 0.64) < 0.005
    assert abs(ta.at(math.radians(60)) - 0.65) < 0.005
    assert_allclose(ta.torque.max(), 1.39, rtol=0.005)


def test_mvc_torque_angle_does_not_depend_on_the_tendon_law_on_the_kinematic_axis():
    # F-L sees the joint angle alone, so the integrated Rack & Ross tendon leaves the MVC
    # curve as it is (on the cc axis it moved the 0 deg end to 0.662).
    line = mvc_torque_angle()
    curve = mvc_torque_angle(Musculotendon(fpl(tendon_model=TendonModel.CURVE)))
    assert_allclose(curve.torque, line.torque, rtol=1e-6)


def test_mvc_torque_angle_with_curve_tendon_is_close_on_the_cc_axis():
    # The cc widths are computed with the thesis's line tendon. The integrated curve is
    # more compliant at low force, so with it the end points move (0.662 at 0 deg
    # measured); they stay within 0.03 of the stated values.
    ta = mvc_torque_angle(Musculotendon(fpl(tendon_model=TendonModel.CURVE, force_length_axis=CC)))
    assert abs(ta.angle[np.argmax(ta.torque)] - 0.52) < 0.005
    assert abs(ta.at(0.0) - 0.64) < 0.03
    assert abs(ta.at(math.radians(60)) - 0.65) < 0.03


def test_ecrb_moment_arm_ratio():
    assert_allclose(rc.ECRB_EXTENSION_MOMENT_ARM / rc.ECRB_RADIAL_MOMENT_ARM, 1.28, rtol=0.005)


def test_ecrb_neutral_length_anchors_cc_at_lo_carrying_po():
    # Anchoring (kept from session 1, both axes): at the neutral wrist's 0.296 m the CC at
    # Lo with the SEC at activation 1 carries Po.
    m = Musculotendon(ecrb())
    assert_allclose(m.reference_mtu_length(), 0.296, rtol=1e-12)
    p = m.params
    f = series_force(0.296 - p.optimal_fiber_length, p.secf_stiffness_max, m.packed)[0]
    assert_allclose(f, p.max_isometric_force, rtol=1e-9)
    # On the cc axis that is the MVC equilibrium; on the kinematic axis F-L reads 1.01 Lo.
    cc = Musculotendon(ecrb(fpl(force_length_axis=CC)))
    assert_allclose(cc.equilibrium(0.296, 1.0).cc_length, p.optimal_fiber_length, rtol=1e-6)
    assert_allclose(fl_argument(0.0, 0.296, m.packed)[0], 1.01, rtol=1e-12)


def test_ecrb_element_lengths_at_neutral_are_on_fig_4_7_axes():
    # Fig. 4.7 (b, c) axes: tendon 0.196-0.206 m, fibre about 0.09-0.10 m, at rest.
    m = Musculotendon(ecrb())
    tr = m.simulate(np.arange(0, 0.2, 5e-4), np.full(400, 0.05), 0.296)
    assert 0.196 <= tr.tendon_length[-1] <= 0.206
    assert 0.085 <= tr.fiber_length[-1] <= 0.105


def test_the_stored_tendon_curve_is_the_reconstructions_and_curves_import_nothing_above():
    # curves (the lowest layer) reads the Rack & Ross nodes from a file instead of
    # importing reconstruction; the file must be what reconstruction computes now
    # (regenerate it with scripts/generate_tendon_curve.py).
    import subprocess
    import sys
    import tempfile

    from forearm_sim.muscle import curves

    np.testing.assert_array_equal(np.load(curves.TENDON_CURVE_FILE), rc.tendon_curve_table())
    code = (
        "import sys, forearm_sim.muscle.curves; "
        "print(sorted(m for m in sys.modules if m.startswith('forearm_sim.')))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True,
        cwd=tempfile.gettempdir(),  # the installed package, not the source tree
    )  # fmt: skip
    assert (
        out.stdout.strip()
        == "['forearm_sim._numba_cache', 'forearm_sim.muscle', 'forearm_sim.muscle.curves']"
    )
