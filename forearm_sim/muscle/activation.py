"""Activation dynamics: neural stimulation u(t) -> active state a(t).

Pandy et al. (1992) first-order form, nonlinear in u:

    da/dt = (u - a) * (u / tau_rise + (1 - u) / tau_fall)

With u held over a step (the delayed stimulation at the step's end in muscle-only runs,
at its middle in MuJoCo runs, which makes the coupled step second order) the equation is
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

import dataclasses
import math

import numpy as np
from numba import njit

from forearm_sim import _numba_cache  # noqa: F401  (the cache locators, first)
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
    # A NaN fails every comparison, so it is found below. A task's few stimulations a
    # step are checked value by value (half the cost of numpy's min and max on five;
    # not Python's min and max, whose result with a NaN depends on where it is).
    if arr.size <= 16:
        ok = arr.size and all(0.0 <= v <= 1.0 for v in arr.ravel().tolist())
    else:
        ok = arr.min() >= 0.0 and arr.max() <= 1.0
    if ok:
        return arr
    bad = ~np.isfinite(arr) | (arr < 0.0) | (arr > 1.0)
    if np.any(bad):
        index = int(np.flatnonzero(bad.ravel())[0])
        raise ValueError(
            STIMULATION_RANGE_MESSAGE.format(
                name=name, value=float(arr.ravel()[index]), index=index
            )
        )
    return arr


@dataclasses.dataclass(frozen=True)
class Schedule:
    """The stimulation a muscle sees as a function of time: linear between delayed
    samples, held at the ends (see :meth:`DelayLine.schedule`).

    Attributes:
        time: Sample times, s, shape (n,).
        stimulation: The delayed stimulation at ``time``, shape (n,).
    """

    time: np.ndarray
    stimulation: np.ndarray

    def __call__(self, t):
        """u at time(s) ``t``: a float for a float, an array of the shape of an array
        (elementwise the same numbers)."""
        u = np.interp(t, self.time, self.stimulation)
        return float(u) if np.ndim(t) == 0 else u


@dataclasses.dataclass(frozen=True)
class DelayLine:
    """The electromechanical delay: the muscle sees the stimulation u(t - delay).

    The one implementation of the delay (the muscle's ``ActivationParameters.delay``;
    :class:`forearm_sim.muscle.musculotendon.Musculotendon` carries its line), for the
    two forms a stimulation takes:

    * a sampled trace (muscle simulations, MuJoCo experiments, the backhand replay):
      :meth:`delayed` gives u(t_i - delay) at the trace's samples t_i (linear between
      samples, the first sample held before the trace starts); :meth:`schedule` the
      same for a run loop at any time (linear between the delayed samples — exactly
      u(t - delay) where the delay is a whole number of sample intervals);
    * inputs held over control steps of a fixed length (the dm-control tasks): a line of
      :meth:`entries` stimulations in flight, oldest first, that a :class:`Pusher`
      (:meth:`pusher`) advances by one control step, every muscle's line at once. The
      caller owns the lines' array: the tasks keep it in the physics state (``act``), so
      checkpoints and copies carry it.

    For an input held over control steps both forms give u(t - delay).

    Attributes:
        delay: s, finite and >= 0.
    """

    delay: float

    def __post_init__(self):
        if not (math.isfinite(self.delay) and self.delay >= 0):
            raise ValueError(f"delay must be a finite number >= 0 s, got {self.delay!r}")

    @classmethod
    def of(cls, params: ActivationParameters) -> DelayLine:
        return cls(params.delay)

    def delayed(self, time, stimulation) -> np.ndarray:
        """The stimulation the muscle sees at the samples of a trace.

        Args:
            time: Sample times, s, shape (n,), increasing.
            stimulation: Samples, shape (n,).

        Returns:
            u(time - delay), shape (n,).
        """
        return np.interp(np.asarray(time) - self.delay, time, stimulation)

    def schedule(self, time, stimulation) -> Schedule:
        """:meth:`delayed` as a function of time, for a loop that asks at step ends."""
        time = np.asarray(time, dtype=float)
        return Schedule(time, self.delayed(time, stimulation))

    def entries(self, step: float) -> int:
        """Length of the line for inputs held over control steps of ``step`` s.

        Raises:
            ValueError: the delay is not a whole number of control steps.
        """
        n = int(round(self.delay / step))
        if abs(n * step - self.delay) > 1e-9:
            raise ValueError(
                f"delay {self.delay!r} s is not a whole number of control steps of {step!r} s"
            )
        return n

    @staticmethod
    def pusher(spans) -> Pusher:
        """A :class:`Pusher` of several lines kept in one array: ``spans`` the (address,
        entries) of each, in the order of the inputs it will push."""
        return Pusher(spans)


class Pusher:
    """Advances several delay lines, kept in one array (a physics' ``act``), by one
    control step: each line's input goes in at its end, the input that has waited out its
    delay comes out of its head (the input itself for a line without entries).

    Args:
        spans: (address, entries) of each line in the array, in input order.
    """

    def __init__(self, spans):
        self.spans = tuple((int(a), int(n)) for a, n in spans)
        lined = [(a, n) for a, n in self.spans if n > 0]
        self._lined = np.array([i for i, (_, n) in enumerate(self.spans) if n > 0], np.intp)
        self._heads = np.array([a for a, _ in lined], np.intp)
        self._tails = np.array([a + n - 1 for a, n in lined], np.intp)
        self._dst = np.array([i for a, n in lined for i in range(a, a + n - 1)], np.intp)
        self._src = self._dst + 1

    def __call__(self, array: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Pushes ``u`` (one input per line) into ``array``; returns the inputs that come
        out, shape (lines,)."""
        out = np.array(u, dtype=float)
        out[self._lined] = array[self._heads]
        array[self._dst] = array[self._src]  # the fancy read copies before the write
        array[self._tails] = u[self._lined]
        return out


def response(
    time: np.ndarray, stimulation: np.ndarray, params: ActivationParameters, *, a0: float = 0.0
) -> np.ndarray:
    """Activation over time for a stimulation trace (delay applied), shape (n,)."""
    u = DelayLine.of(params).delayed(time, check_stimulation(stimulation))
    a = np.empty_like(u)
    a[0] = a0
    for i in range(1, len(u)):
        a[i] = activation_step(
            a[i - 1], u[i], time[i] - time[i - 1], params.tau_rise, params.tau_fall
        )
    return a
