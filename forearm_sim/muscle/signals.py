"""EMG processing (the thesis's pipeline) and the built-in stimulation shapes.

Pipeline (ch.3 §2.5.1): full-wave rectification, 3 Hz 2nd-order dual-pass (zero-phase)
Butterworth low-pass, normalisation to the mean peak of the maximal contractions, giving
the stimulation u in [0, 1]. Arrays in, arrays out, sampling rate passed explicitly, as
``scipy.signal``.
"""

from __future__ import annotations

import enum

import numpy as np
from scipy import signal

from forearm_sim import thesis

# A raw EMG whose envelope peaks below this floor is no signal: a flat line leaves only
# rounding noise (~1e-17 V) after the mean is removed, which normalised by its own peak
# would read as a maximal contraction. Surface EMG envelopes are tens of µV and more.
EMG_FLOOR_V = 1e-6
# An amplifier's output range; larger raw values are in the wrong unit.
RAW_EMG_LIMIT_V = 10.0


def linear_envelope(raw, *, fs: float, cutoff: float = thesis.EMG_LOWPASS_HZ, order: int = 2):
    """Full-wave rectified, zero-phase low-passed EMG.

    Args:
        raw: Raw EMG, V, shape (n,). The mean is removed before rectification.
        fs: Sampling rate, Hz.
        cutoff: Low-pass cut-off, Hz (thesis: 3 Hz).
        order: Butterworth order of one pass (thesis: 2, applied forward and backward).

    Returns:
        Envelope, V, shape (n,); never negative (filter undershoot is clipped at 0).
    """
    raw = np.asarray(raw, dtype=float)
    if raw.ndim != 1 or raw.size < 16:
        raise ValueError(f"raw EMG must be 1-D with at least 16 samples, got shape {raw.shape}")
    if not np.all(np.isfinite(raw)):
        i = int(np.flatnonzero(~np.isfinite(raw))[0])
        raise ValueError(f"raw EMG sample {i} is not finite ({raw[i]!r})")
    if not (fs > 0 and cutoff > 0 and cutoff < fs / 2):
        raise ValueError(f"need 0 < cutoff < fs/2, got cutoff={cutoff!r} Hz, fs={fs!r} Hz")
    return _lowpass(np.abs(raw - raw.mean()), fs=fs, cutoff=cutoff, order=order)


def _lowpass(x, *, fs: float, cutoff: float, order: int):
    """The thesis's zero-phase Butterworth low-pass of a rectified signal (clipped at 0)."""
    sos = signal.butter(order, cutoff, btype="lowpass", fs=fs, output="sos")
    return np.maximum(signal.sosfiltfilt(sos, x), 0.0)


def twitch_stimulation(
    *,
    amplitude: float,
    burst: float = 0.1,
    onset: float = 0.2,
    duration: float = 1.0,
    fs: float = 2000.0,
):
    """A twitch-like contraction's processed EMG (synthetic; the thesis's is unpublished).

    The thesis set its activation constants on "a twitch-like contraction of FPL" (ch.3
    §2.2) and ran its sensitivity analysis on "a single isometric contraction" (appendix
    A). Reconstructed here as a brief burst of rectified EMG (constant envelope for
    ``burst`` s from ``onset``) through the thesis's 3 Hz 2nd-order dual-pass Butterworth,
    normalised to its peak and scaled to ``amplitude``: a smooth single bump about 0.2 s
    wide at half height.

    Returns:
        (time s, stimulation), each shape (n,), sampled at ``fs``.
    """
    if not 0 < amplitude <= 1:
        raise ValueError(f"amplitude must be in (0, 1], got {amplitude!r}")
    t = np.arange(0.0, duration, 1.0 / fs)
    rectified = ((t >= onset) & (t < onset + burst)).astype(float)
    env = _lowpass(rectified, fs=fs, cutoff=thesis.EMG_LOWPASS_HZ, order=2)
    return t, amplitude * env / env.max()


def stimulation_from_emg(raw, *, fs: float, maximum: float | None = None, **filter_kwargs):
    """Processed EMG as model stimulation in [0, 1].

    Args:
        raw: Raw EMG, V, shape (n,).
        fs: Sampling rate, Hz.
        maximum: Envelope value of a maximal contraction, V (the thesis used the mean peak
            of the maximal contractions). Default: this trace's own peak.
        **filter_kwargs: ``cutoff``, ``order`` for :func:`linear_envelope`.

    Returns:
        Stimulation, shape (n,).

    Raises:
        ValueError: If the envelope exceeds ``maximum`` (u would exceed 1) or peaks below
            :data:`EMG_FLOOR_V` (a flat trace).
    """
    env = linear_envelope(raw, fs=fs, **filter_kwargs)
    check_envelope_peak(float(env.max()))
    peak = float(env.max()) if maximum is None else float(maximum)
    if not (np.isfinite(peak) and peak > 0):
        raise ValueError(f"EMG maximum must be finite and > 0 V, got {peak!r}")
    u = env / peak
    if u.max() > 1.0 + 1e-12:
        raise ValueError(
            f"EMG envelope peak {env.max():.6g} V exceeds the given maximum {peak:.6g} V; "
            "stimulation would exceed 1"
        )
    return np.minimum(u, 1.0)


def check_envelope_peak(peak: float) -> float:
    """``peak`` (V), or a ValueError if it is below :data:`EMG_FLOOR_V` (a flat trace)."""
    if not peak >= EMG_FLOOR_V:
        raise ValueError(
            f"raw EMG is flat: its envelope peaks at {peak:.3g} V, below the "
            f"{EMG_FLOOR_V:g} V floor of a real signal"
        )
    return peak


class IsometricShape(str, enum.Enum):
    """Built-in stimulation shapes for the isometric evaluation (ch.3 §2.5.1)."""

    SLOW = "slow"
    FAST = "fast"


# Synthetic shapes (the thesis's EMG is not available): raised-cosine rise to a plateau,
# hold, raised-cosine fall. SLOW rises over 1.0 s, FAST over 0.1 s (the thesis's series
# differ only in rise time); both peak at 0.8 of maximum.
_SHAPES = {
    IsometricShape.SLOW: dict(onset=0.2, rise=1.0, hold=0.8, fall=0.6, peak=0.8, duration=3.0),
    IsometricShape.FAST: dict(onset=0.2, rise=0.1, hold=1.0, fall=0.3, peak=0.8, duration=2.0),
}


def isometric_stimulation(shape: IsometricShape | str, *, fs: float = 2000.0):
    """A built-in SLOW or FAST stimulation trace.

    Returns:
        (time s, stimulation), each shape (n,), sampled at ``fs``.
    """
    try:
        spec = _SHAPES[IsometricShape(shape)]
    except ValueError:
        raise ValueError(f"unknown stimulation preset {shape!r}; choose slow or fast") from None
    t = np.arange(0.0, spec["duration"], 1.0 / fs)
    return t, raised_cosine_pulse(t, **{k: v for k, v in spec.items() if k != "duration"})


def raised_cosine_pulse(t, *, onset, rise, hold, fall, peak):
    """Smooth pulse: 0 -> ``peak`` over ``rise`` s from ``onset``, held, back to 0 over ``fall``."""
    t = np.asarray(t, dtype=float)
    up = np.clip((t - onset) / rise, 0.0, 1.0)
    down = np.clip((t - onset - rise - hold) / fall, 0.0, 1.0)
    return peak * 0.5 * (1 - np.cos(np.pi * up)) * 0.5 * (1 + np.cos(np.pi * down))
