"""The thesis's EMG pipeline and the built-in stimulation shapes."""

import numpy as np
import pytest
from numpy.testing import assert_allclose

from forearm_sim.muscle import signals


def test_envelope_recovers_slow_amplitude_modulation():
    fs = 2000.0
    t = np.arange(0, 4.0, 1 / fs)
    rng = np.random.default_rng(0)
    amplitude = 0.5 + 0.4 * np.sin(2 * np.pi * 0.5 * t)  # well below the 3 Hz cut-off
    raw = amplitude * rng.standard_normal(t.size)
    env = signals.linear_envelope(raw, fs=fs)
    # E|x| of a Gaussian is sqrt(2/pi) sigma.
    expected = np.sqrt(2 / np.pi) * amplitude
    core = slice(int(0.5 * fs), int(3.5 * fs))
    assert np.max(np.abs(env[core] - expected[core])) < 0.06


def test_zero_phase_filter_does_not_shift_a_burst():
    fs = 2000.0
    t = np.arange(0, 3.0, 1 / fs)
    raw = np.random.default_rng(1).standard_normal(t.size) * np.exp(-(((t - 1.5) / 0.2) ** 2))
    env = signals.linear_envelope(raw, fs=fs)
    assert abs(t[np.argmax(env)] - 1.5) < 0.03


def test_stimulation_is_normalised_and_checked():
    fs = 1000.0
    raw = np.random.default_rng(2).standard_normal(2000)
    u = signals.stimulation_from_emg(raw, fs=fs)
    assert_allclose(u.max(), 1.0)
    assert u.min() >= 0
    with pytest.raises(ValueError, match="exceeds the given maximum"):
        signals.stimulation_from_emg(raw, fs=fs, maximum=0.01)
    with pytest.raises(ValueError, match="raw EMG sample 3 is not finite"):
        bad = raw.copy()
        bad[3] = np.nan
        signals.linear_envelope(bad, fs=fs)


@pytest.mark.parametrize("shape, rise", [("slow", 1.0), ("fast", 0.1)])
def test_builtin_shapes(shape, rise):
    t, u = signals.isometric_stimulation(shape)
    assert u.min() == 0.0 and u.max() == pytest.approx(0.8)
    above = t[u > 0.4]
    assert above[0] == pytest.approx(0.2 + rise / 2, abs=2e-3)
    with pytest.raises(ValueError, match="unknown stimulation preset 'medium'"):
        signals.isometric_stimulation("medium")
