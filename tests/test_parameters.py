"""Stated and derived FPL/ECRB parameters, provenance, and parameter validation."""

import dataclasses
import math

import pytest
from numpy.testing import assert_allclose

from forearm_sim.muscle.parameters import (
    ActivationParameters,
    Provenance,
    activation_preset,
    fpl,
)


def test_fpl_values_agree_with_the_thesis_relations_between_them(fpl_params):
    # Not the constants read back: the relations the thesis states between its numbers.
    p = fpl_params
    assert_allclose(p.max_isometric_force * 8.6e-3, 1.39, rtol=3e-3)  # Po = 1.39 N m / 8.6 mm
    assert_allclose(p.max_isometric_force / p.pcsa, 51.4e4, rtol=1e-12)  # 51.4 N/cm^2
    assert_allclose(p.pcsa, 3.14e-4, rtol=2e-3)  # the PCSA in cm^2 of ch.2
    assert_allclose(p.optimal_fiber_length * 2.91, 78.6e-3, rtol=1e-12)  # ECRB Lo / 2.91
    assert_allclose(p.hill_b * p.max_isometric_force / p.hill_a, 0.346, atol=5e-4)  # Vmax
    # The line fit's stiffness (fitted over 30 N..Po) is the Rack & Ross law scaled to the
    # MRI tendon, 0.7026 x 39.06 (F^0.3 - 1) N/mm, at the middle of that range, within 5 %.
    k_line = p.tendon_line_modulus * p.tendon_csa / p.tendon_slack_length
    k_law = 0.7026 * 39.06e3 * (((30.0 + 161.3) / 2) ** 0.30 - 1)
    assert_allclose(k_line, k_law, rtol=0.05)


def test_fpl_vmax_is_b_po_over_a(fpl_params):
    assert_allclose(fpl_params.max_shortening_velocity, 0.30 * 161.3 / 140.0, rtol=1e-12)
    assert_allclose(fpl_params.max_shortening_velocity, 0.346, atol=5e-4)


def test_secf_stiffness_stated_values(fpl_params):
    # 17.32 Po/m = 2.79 N/mm passive; (17.32 + 157.82) Po/m = 28.2 N/mm at activation 1.
    assert_allclose(fpl_params.secf_stiffness_passive, 2.79e3, rtol=2e-3)
    assert_allclose(fpl_params.secf_stiffness_max, 28.2e3, rtol=2e-3)


def test_every_numeric_field_has_a_note(fpl_params, ecrb_params):
    for p in (fpl_params, ecrb_params):
        info = p.info()
        for name, q in info.items():
            assert q["unit"] is not None
            assert q["provenance"] in {v.value for v in Provenance}, name
            assert q["source"], f"{p.name}.{name} has no source"


@pytest.mark.parametrize(
    "field, value",
    [
        ("max_isometric_force", 0.0),
        ("max_isometric_force", -1.0),
        ("hill_a", math.nan),
        ("optimal_fiber_length", -0.01),
        ("tendon_slack_length", math.inf),
    ],
)
def test_impossible_parameters_name_the_parameter(fpl_params, field, value):
    with pytest.raises(ValueError, match=rf"parameter {field} must be"):
        dataclasses.replace(fpl_params, **{field: value})


def test_saturation_must_exceed_one(fpl_params):
    with pytest.raises(ValueError, match=r"eccentric_saturation \(Ps/Po\) must be > 1, got 0.9"):
        fpl_params.replace(eccentric_saturation=0.9)


def test_activation_presets():
    m = activation_preset("methods")
    assert (m.tau_rise, m.tau_fall, m.delay) == (0.045, 0.090, 0.050)
    i = activation_preset("isometric")
    assert (i.tau_rise, i.tau_fall) == (0.030, 0.180)
    with pytest.raises(ValueError, match="unknown activation preset 'bogus'"):
        activation_preset("bogus")


@pytest.mark.parametrize(
    "kwargs, name",
    [
        (dict(tau_rise=0.0, tau_fall=0.1, delay=0.0), "tau_rise"),
        (dict(tau_rise=0.1, tau_fall=-1.0, delay=0.0), "tau_fall"),
        (dict(tau_rise=0.1, tau_fall=0.1, delay=-0.01), "delay"),
    ],
)
def test_bad_activation_parameters(kwargs, name):
    with pytest.raises(ValueError, match=f"parameter {name} must be"):
        ActivationParameters(**kwargs)


def test_parameters_change_only_through_validated_copies():
    p = fpl()
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.hill_a = 1.0
    with pytest.raises(ValueError, match="parameter hill_a must be > 0"):
        p.replace(hill_a=-1.0)  # a copy is validated like a new muscle
    assert p.replace(hill_a=150.0).hill_a == 150.0 and p.hill_a == 140.0
