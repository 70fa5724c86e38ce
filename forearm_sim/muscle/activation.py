"""Activation dynamics: neural stimulation u(t) -> active state a(t).

Pandy et al. (1992) first-order form, nonlinear in u:

    da/dt = (u - a) * (u / tau_rise + (1 - u) / tau_fall)

With u held over a step (u is the delayed stimulation at the step's end) the equation is
linear in a, so a step is integrated exactly: a_{n+1} = u + (a_n - u) exp(-λ dt),
λ = u/tau_rise + (1 - u)/tau_fall. This is unconditionally stable and keeps a in [0, 1].
A step of u from 0 to 1 gives a 10-90 % rise of tau_rise ln 9; a step from 1 to 0 a
90-10 % fall of tau_fall ln 9.

Stimulation rule: u must be finite and within [0, 1] (processed EMG normalised to the
maximal contraction); anything else is rejected, never clipped silently.

References:
    Pandy, M. G., Anderson, F. C. & Hull, D. G. (1992). J. Biomech. Eng. 114, 450-460.
    Riek, S. (1996), PhD thesis, SFU, chapter 3 §2.2.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from forearm_sim.muscle.parameters import ActivationParameters

STIMULATION_RANGE_MESSAGE = (
    "{name} must be finite and within [0, 1] (processed EMG normalised to maximum); "
    "got {value!r} at index {index}"
)


@njit(cache=True)
def activation_step(a, u, dt, tau_rise, tau_fall):
    """Exact activation update over ``dt`` with stimulation ``u`` held constant.

    Args:
        a: Activation at the start of the step, in [0, 1].
        u: (Delayed) stimulation over the step, in [0, 1].
        dt: Step, s.
        tau_rise, tau_fall: Time constants, s.

    Returns:
        Activation at the end of the step.
    """
    rate = u / tau_rise + (1.0 - u) / tau_fall
    return u + (a - u) * math.exp(-rate * dt)


def check_stimulation(u, name: str = "stimulation") -> np.ndarray:
    """Validates stimulation samples against the rule above; returns a float array."""
    arr = np.asarray(u, dtype=float)
    bad = ~np.isfinite(arr) | (arr < 0.0) | (arr > 1.0)
    if np.any(bad):
        index = int(np.flatnonzero(bad.ravel())[0])
        raise ValueError(
            STIMULATION_RANGE_MESSAGE.format(
                name=name, value=float(arr.ravel()[index]), index=index
            )
        )
    return arr


def delayed(time: np.ndarray, stimulation: np.ndarray, delay: float) -> np.ndarray:
    """Stimulation seen by the muscle, u(t - delay), linearly interpolated.

    Before the first sample the first value is held.

    Args:
        time: Sample times, s, shape (n,), increasing.
        stimulation: Samples, shape (n,).
        delay: Electromechanical delay, s.

    Returns:
        Delayed stimulation at ``time``, shape (n,).
    """
    return np.interp(np.asarray(time) - delay, time, stimulation)


def response(
    time: np.ndarray, stimulation: np.ndarray, params: ActivationParameters, *, a0: float = 0.0
) -> np.ndarray:
    """Activation over time for a stimulation trace (delay applied), shape (n,)."""
    u = delayed(time, check_stimulation(stimulation), params.delay)
    a = np.empty_like(u)
    a[0] = a0
    for i in range(1, len(u)):
        a[i] = activation_step(
            a[i - 1], u[i], time[i] - time[i - 1], params.tau_rise, params.tau_fall
        )
    return a
