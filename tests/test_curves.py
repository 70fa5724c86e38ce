"""The characteristic curves: F-L, F-V (both branches and inverse), SECf, tendon."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from forearm_sim.muscle import curves
from forearm_sim.muscle.parameters import fpl

P = fpl()
A, B, R, PO = P.hill_a, P.hill_b, P.eccentric_saturation, P.max_isometric_force


def fl(x):
    return curves.force_length(x, P.fl_width_short, P.fl_width_long)[0]


def test_force_length_maximum_is_one_at_lo():
    x = np.linspace(0.3, 2.0, 2001)
    f = np.array([fl(v) for v in x])
    assert fl(1.0) == 1.0
    assert_allclose(x[np.argmax(f)], 1.0, atol=1e-3)
    assert np.all(f >= 0) and np.all(f <= 1)
    left, right = f[x < 1], f[x > 1]
    assert np.all(np.diff(left) >= 0) and np.all(np.diff(right) <= 0)


def test_force_length_slope_matches_finite_difference():
    for x in (0.8, 0.97, 1.03, 1.3):
        h = 1e-7
        fd = (fl(x + h) - fl(x - h)) / (2 * h)
        assert_allclose(curves.force_length(x, P.fl_width_short, P.fl_width_long)[1], fd, rtol=1e-6)


def test_hill_vmax_at_full_activation():
    # Zero force at the shortening speed b Po / a.
    vmax = B * PO / A
    assert_allclose(curves.force_velocity(-vmax, PO, A, B, R)[0], 0.0, atol=1e-10)
    assert_allclose(curves.velocity_from_force(0.0, PO, A, B, R), -vmax, rtol=1e-12)


def test_force_velocity_continuous_in_value_and_slope_at_zero():
    eps = 1e-9
    f_c, s_c, _ = curves.force_velocity(-eps, PO, A, B, R)
    f_e, s_e, _ = curves.force_velocity(eps, PO, A, B, R)
    assert_allclose([f_c, f_e], PO, rtol=1e-8)
    assert_allclose(s_c, s_e, rtol=1e-6)
    assert_allclose(s_e, (PO + A) / B, rtol=1e-6)  # Hill's slope at V = 0


def test_eccentric_force_tends_to_saturation():
    for v in (1.0, 10.0, 1e3, 1e6):
        f = curves.force_velocity(v, PO, A, B, R)[0]
        assert PO < f < R * PO
    assert_allclose(curves.force_velocity(1e6, PO, A, B, R)[0], R * PO, rtol=1e-5)
    assert curves.velocity_from_force(R * PO, PO, A, B, R) == math.inf


def test_force_potential_scales_curve_with_a_and_b_constant():
    # "scaled by Po alone": at activation 0.5 the unloaded speed is b (0.5 Po)/a.
    po = 0.5 * PO
    assert_allclose(curves.velocity_from_force(0.0, po, A, B, R), -B * po / A, rtol=1e-12)


@given(act=st.floats(0.01, 1.0), frac=st.floats(0.0, 0.999))
@settings(max_examples=300, deadline=None)
def test_force_velocity_round_trip(act, frac):
    po = act * PO
    force = frac * R * po
    v = curves.velocity_from_force(force, po, A, B, R)
    assert_allclose(curves.force_velocity(v, po, A, B, R)[0], force, rtol=1e-9, atol=1e-9)


@given(v=st.floats(-0.3, 5.0), act=st.floats(0.0, 1.0))
@settings(max_examples=200, deadline=None)
def test_force_velocity_derivatives(v, act):
    po = act * PO
    _, dv, dpo = curves.force_velocity(v, po, A, B, R)
    h = 1e-4 * abs(v)  # relative step: the eccentric branch bends on the scale of v near 0
    if abs(v) > 1e-6:
        fd_v = (
            curves.force_velocity(v + h, po, A, B, R)[0]
            - curves.force_velocity(v - h, po, A, B, R)[0]
        ) / (2 * h)
        assert_allclose(dv, fd_v, rtol=1e-4, atol=1e-3)
    h = 1e-7
    if po > 1.0:
        fd_p = (
            curves.force_velocity(v, po + h, A, B, R)[0]
            - curves.force_velocity(v, po - h, A, B, R)[0]
        ) / (2 * h)
        assert_allclose(dpo, fd_p, rtol=1e-4, atol=1e-6)


def test_secf_has_no_compression_and_grows_with_activation():
    k = [
        curves.secf_stiffness(
            a, P.secf_stiffness_passive, P.secf_stiffness_gain, P.secf_activation_exponent
        )
        for a in np.linspace(0, 1, 11)
    ]
    assert np.all(np.diff(k) > 0)
    assert_allclose(k[0], 17.32 * 161.3, rtol=1e-12)
    assert_allclose(k[-1], (17.32 + 157.82) * 161.3, rtol=1e-12)


@pytest.mark.parametrize("model", [0, 1])
def test_tendon_law_inverse_and_slack(model):
    e_line = P.tendon_line_modulus
    assert curves.tendon_stress(-0.01, model, e_line) == (0.0, 0.0)
    assert curves.tendon_stress(0.0, model, e_line)[0] == 0.0
    for stress in (1e5, 1e6, 5e6, 19.16e6, 40e6, 300e6):
        e = curves.tendon_strain(stress, model, e_line)
        assert_allclose(curves.tendon_stress(e, model, e_line)[0], stress, rtol=1e-9)


def test_tendon_curve_modulus_matches_finite_difference():
    for e in (0.001, 0.01, 0.02, 0.05):
        h = 1e-8
        fd = (curves.tendon_stress(e + h, 1, 0.0)[0] - curves.tendon_stress(e - h, 1, 0.0)[0]) / (
            2 * h
        )
        assert_allclose(curves.tendon_stress(e, 1, 0.0)[1], fd, rtol=1e-4)


def test_compiled_and_reference_curves_agree():
    args = (0.01, PO, A, B, R)
    assert curves.force_velocity(*args) == pytest.approx(curves.force_velocity.py_func(*args))
    assert curves.tendon_stress(0.013, 1, 1e9) == pytest.approx(
        curves.tendon_stress.py_func(0.013, 1, 1e9)
    )
