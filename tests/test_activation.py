"""Activation dynamics: rise and fall times, delay, stimulation rule."""

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from forearm_sim.muscle.activation import activation_step, check_stimulation, response
from forearm_sim.muscle.parameters import activation_preset


def crossing(t, y, level):
    i = int(np.flatnonzero(y >= level)[0]) if y[-1] > y[0] else int(np.flatnonzero(y <= level)[0])
    return (
        np.interp(level, [y[i - 1], y[i]], [t[i - 1], t[i]])
        if y[-1] > y[0]
        else np.interp(level, [y[i], y[i - 1]], [t[i], t[i - 1]])
    )


@pytest.mark.parametrize("preset", ["methods", "isometric"])
def test_rise_and_fall_times(preset):
    p = activation_preset(preset)
    dt = 1e-5
    t = np.arange(0, 1.0, dt)
    a_rise = response(t, np.ones_like(t), p.__class__(p.tau_rise, p.tau_fall, 0.0))
    rise = crossing(t, a_rise, 0.9) - crossing(t, a_rise, 0.1)
    assert_allclose(rise, p.tau_rise * math.log(9), rtol=1e-3)
    a_fall = response(t, np.zeros_like(t), p.__class__(p.tau_rise, p.tau_fall, 0.0), a0=1.0)
    fall = crossing(t, a_fall, 0.1) - crossing(t, a_fall, 0.9)
    assert_allclose(fall, p.tau_fall * math.log(9), rtol=1e-3)


def test_delay_shifts_the_response():
    p = activation_preset("methods")
    t = np.arange(0, 0.5, 1e-4)
    u = (t >= 0.1).astype(float)
    a = response(t, u, p)
    assert np.all(a[t < 0.1 + p.delay - 1e-4] == 0.0)
    assert a[-1] > 0.99


def test_step_is_exact_for_constant_stimulation():
    a1 = activation_step(0.2, 0.7, 0.01, 0.045, 0.09)
    two = activation_step(activation_step(0.2, 0.7, 0.005, 0.045, 0.09), 0.7, 0.005, 0.045, 0.09)
    assert_allclose(a1, two, rtol=1e-14)


@pytest.mark.parametrize("bad, shown", [(1.2, "1.2"), (-0.1, "-0.1"), (math.nan, "nan")])
def test_stimulation_rule(bad, shown):
    with pytest.raises(
        ValueError,
        match=rf"stimulation must be finite and within \[0, 1\].*got "
        rf"{shown} at index 2",
    ):
        check_stimulation([0.0, 0.5, bad])
