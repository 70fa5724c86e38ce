"""Activation dynamics: rise and fall times, delay, stimulation rule."""

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from forearm_sim.muscle.activation import DelayLine, activation_step, check_stimulation, response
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
    # Short arrays (a task's action) and long ones (a trace) are checked two ways: a bad
    # value is found at every position of either (Python's min and max would pass
    # [0.1, nan]).
    for n in (1, 2, 5, 16, 17, 40):
        for k in range(n):
            u = np.full(n, 0.4)
            u[k] = bad
            with pytest.raises(ValueError, match=rf"got {shown} at index {k}$"):
                check_stimulation(u)


def test_the_delay_line_gives_u_t_minus_delay_for_traces_and_for_held_inputs():
    line = DelayLine(0.02)
    t = np.arange(0.0, 0.2, 0.005)  # the delay is 4 sample intervals
    u = np.random.default_rng(0).uniform(0, 1, t.size)
    assert_allclose(line.delayed(t, u), np.interp(t - 0.02, t, u), rtol=0, atol=0)
    assert np.all(line.delayed(t, u)[t < 0.02] == u[0])  # the first sample held before t0
    # A schedule asked for many times at once gives the numbers it gives one at a time.
    s = line.schedule(t, u)
    times = np.linspace(0.0, 0.25, 101)
    np.testing.assert_array_equal(s(times), [s(float(x)) for x in times])
    # Inputs held over control steps of 5 ms: the line returns each one 4 steps later.
    # Three lines of 4, 0 and 2 entries in one array (as a physics' act holds them), with
    # other values around them that must stay.
    lines = DelayLine.pusher([(3, line.entries(0.005)), (0, 0), (8, 2)])
    act = np.full(11, 7.0)
    act[3:7] = act[8:10] = 0.0
    inputs = np.stack([u, u[::-1], 1 - u], axis=1)
    out = np.array([lines(act, x) for x in inputs])
    np.testing.assert_array_equal(out[4:, 0], u[:-4])
    np.testing.assert_array_equal(out[:4, 0], 0.0)
    np.testing.assert_array_equal(out[:, 1], u[::-1])  # no delay: the input itself
    np.testing.assert_array_equal(out[2:, 2], 1 - u[:-2])
    np.testing.assert_array_equal(act[[0, 1, 2, 7, 10]], 7.0)
    np.testing.assert_array_equal(act[3:7], u[-4:])  # oldest first


def test_the_delay_line_refuses_delays_it_cannot_hold():
    with pytest.raises(ValueError, match=r"delay must be a finite number >= 0 s, got -0.01"):
        DelayLine(-0.01)
    with pytest.raises(
        ValueError, match=r"delay 0.012 s is not a whole number of control steps of 0.005 s"
    ):
        DelayLine(0.012).entries(0.005)
