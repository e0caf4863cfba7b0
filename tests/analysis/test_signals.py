"""Jitter measures against closed forms and synthetic traces with known noise."""

import numpy as np
import pytest

from cqnas_lerobot.analysis.signals import (
    action_jerk,
    high_frequency_energy,
    noise_std,
    power_spectrum,
    second_difference,
)


def _smooth(t_len=2000, dims=4, seed=0):
    """Slow sines (a few periods over the trace) with a random phase per dim."""
    t = np.arange(t_len)[:, None]
    phase = np.random.default_rng(seed).uniform(0, 2 * np.pi, dims)
    return 0.5 * np.sin(2 * np.pi * t / 400 + phase)


def test_second_difference_and_jerk_closed_forms():
    t = np.arange(20, dtype=float)[:, None]
    ramp = np.hstack([t, -2 * t, 3 * t, t**3])  # the 4th dim is not a motion dim
    np.testing.assert_allclose(second_difference(ramp), 0.0)
    assert action_jerk(ramp) == pytest.approx(0.0)
    quad = np.hstack([t**2, 2 * t**2, 0 * t, t])  # second difference (2, 4, 0): norm sqrt(20)
    np.testing.assert_allclose(second_difference(quad), np.tile([2.0, 4.0, 0.0], (18, 1)))
    assert action_jerk(quad) == pytest.approx(np.sqrt(20))
    assert action_jerk(quad, motion_dims=1) == pytest.approx(2.0)


def test_power_spectrum_peaks_at_the_sine_frequency():
    t = np.arange(64)
    a = np.stack([np.sin(2 * np.pi * 8 * t / 64)] * 3, 1)  # 8 cycles in 64 samples: 0.25 x Nyquist
    freq, power = power_spectrum(a)
    assert freq[0] == 0 and freq[-1] == pytest.approx(1.0) and power.shape == (33, 3)
    assert freq[power[:, 0].argmax()] == pytest.approx(0.25)


def test_high_frequency_energy_references():
    t = np.arange(400)
    slow = np.stack([np.sin(2 * np.pi * t / 200)] * 3, 1)
    alternating = np.stack([(-1.0) ** t] * 3, 1)
    assert high_frequency_energy(slow) == pytest.approx(0.0, abs=1e-6)
    assert high_frequency_energy(alternating) == pytest.approx(1.0)
    white = np.random.default_rng(0).normal(size=(20000, 3))
    assert high_frequency_energy(white, cutoff=0.25) == pytest.approx(0.75, abs=0.01)
    assert high_frequency_energy(white, cutoff=0.5) == pytest.approx(0.5, abs=0.01)
    assert high_frequency_energy(np.ones((50, 4))) == 0.0  # no energy after removing the mean
    assert high_frequency_energy(np.ones((2, 4))) == 0.0
    with pytest.raises(ValueError, match="cutoff"):
        high_frequency_energy(white, cutoff=1.0)


@pytest.mark.parametrize("sigma", [0.02, 0.1, 0.3])
def test_noise_std_recovers_white_noise_on_a_smooth_trace(sigma):
    rng = np.random.default_rng(1)
    clean = _smooth()
    noisy = clean + sigma * rng.normal(size=clean.shape)
    assert noise_std(clean) < 1e-3
    assert noise_std(noisy) == pytest.approx(sigma, rel=0.06)
    # a scripted expert's mode switches (a few jumps) barely move the robust estimate
    jumps = (
        noisy
        + np.where(np.arange(len(noisy))[:, None] > 1000, 0.8, 0.0)
        + np.where(np.arange(len(noisy))[:, None] > 1500, -0.5, 0.0)
    )
    assert noise_std(jumps) == pytest.approx(sigma, rel=0.06)
    # only the motion dims are read
    noisy[:, 3] += rng.normal(size=len(noisy))
    assert noise_std(noisy) == pytest.approx(sigma, rel=0.06)
    assert noise_std(noisy[:2]) == 0.0
