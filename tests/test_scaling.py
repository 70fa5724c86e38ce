"""Scaling FPL to other muscles by morphometry (ch.3 §2.4); ECRB comes out of it."""

import pytest
from numpy.testing import assert_allclose

from forearm_sim import thesis
from forearm_sim.muscle.scaling import scale_muscle
from forearm_sim.registry import muscle


def test_ecrb_stated_values(ecrb_params, fpl_params):
    e = ecrb_params
    assert_allclose(e.max_isometric_force, 199.4, rtol=1e-9)
    # a = 140 N x PCSA ratio; the thesis rounds the ratio to 1.24 (173.6 N), the stated
    # forces give 1.236 (173.1 N): within 0.5 %.
    assert_allclose(e.hill_a, 173.6, rtol=5e-3)
    assert_allclose(e.hill_b, 0.873, rtol=1e-3)
    assert_allclose(e.optimal_fiber_length, 0.0786, rtol=1e-12)
    assert_allclose(e.secf_stiffness_max / fpl_params.secf_stiffness_max, 1.24 / 2.91, rtol=5e-3)
    assert_allclose(e.max_shortening_velocity, 2.91 * fpl_params.max_shortening_velocity, rtol=1e-3)
    assert_allclose(e.max_shortening_velocity, 1.003, rtol=5e-3)
    assert e.tendon_line_modulus == fpl_params.tendon_line_modulus  # same material


def test_pcsa_and_fibre_ratios(ecrb_params, fpl_params):
    # Stated: PCSA ratio 1.24 (rounded; 199.4 / 161.3 = 1.236) and fibre ratio 2.91.
    assert_allclose(ecrb_params.pcsa / fpl_params.pcsa, 1.24, rtol=5e-3)
    assert_allclose(
        ecrb_params.optimal_fiber_length / fpl_params.optimal_fiber_length, 2.91, rtol=1e-3
    )


def test_ratios_are_preserved(ecrb_params, fpl_params):
    # a/Po and b/Vmax stay those of FPL.
    assert_allclose(
        ecrb_params.hill_a / ecrb_params.max_isometric_force,
        fpl_params.hill_a / fpl_params.max_isometric_force,
        rtol=1e-12,
    )
    assert_allclose(
        ecrb_params.hill_b / ecrb_params.max_shortening_velocity,
        fpl_params.hill_b / fpl_params.max_shortening_velocity,
        rtol=1e-12,
    )
    assert ecrb_params.fl_width_short == fpl_params.fl_width_short
    assert ecrb_params.eccentric_saturation == fpl_params.eccentric_saturation


def test_scaling_by_own_morphometry_is_identity(fpl_params):
    same = scale_muscle(
        fpl_params,
        name="fpl",
        pcsa=fpl_params.pcsa,
        optimal_fiber_length=fpl_params.optimal_fiber_length,
        tendon_slack_length=fpl_params.tendon_slack_length,
        tendon_csa=fpl_params.tendon_csa,
        pennation_angle=fpl_params.pennation_angle,
    )
    assert same == fpl_params


def test_double_pcsa_doubles_force_and_stiffness(fpl_params):
    big = scale_muscle(
        fpl_params,
        name="x",
        pcsa=2 * fpl_params.pcsa,
        optimal_fiber_length=fpl_params.optimal_fiber_length,
        tendon_slack_length=0.1,
        tendon_csa=1e-5,
    )
    assert_allclose(big.max_isometric_force, 2 * thesis.FPL_MAX_ISOMETRIC_FORCE)
    assert_allclose(big.secf_stiffness_passive, 2 * fpl_params.secf_stiffness_passive)
    assert_allclose(big.max_shortening_velocity, fpl_params.max_shortening_velocity)


@pytest.mark.parametrize(
    "arg", ["pcsa", "optimal_fiber_length", "tendon_slack_length", "tendon_csa"]
)
def test_bad_morphometry_names_the_parameter(fpl_params, arg):
    kwargs = dict(pcsa=1e-4, optimal_fiber_length=0.05, tendon_slack_length=0.1, tendon_csa=1e-5)
    kwargs[arg] = -1.0
    with pytest.raises(ValueError, match=f"parameter {arg} must be a finite number > 0, got -1.0"):
        scale_muscle(fpl_params, name="x", **kwargs)


def test_unknown_muscle():
    with pytest.raises(
        ValueError, match="unknown muscle 'pl'; choose one of fpl, ecrb, ecrl, ecu, fcr, fcu"
    ):
        muscle("pl")
