"""Jitter measures of an action trace [T, A]: second-difference jerk, high-frequency energy, noise level.

All three read the motion dims (the leading `motion_dims`, xyz for Meta-World) of one episode:

- `action_jerk` (cqnas_lerobot.datagen.noise): mean_t || a_{t+1} - 2 a_t + a_{t-1} ||;
- `high_frequency_energy`: the share of the (mean-removed) power spectrum above `cutoff` x Nyquist;
- `noise_std`: a robust estimate of the std of white noise on top of a smooth trace. For a = s + e with
  e ~ N(0, sigma^2) i.i.d. and s smooth, the second difference is d = Δ²s + (e_{t+1} - 2 e_t + e_{t-1}),
  whose noise part has variance 6 sigma^2; the median absolute deviation ignores the few large Δ²s of a
  scripted expert's mode switches: sigma = MAD(d) / 0.6745 / sqrt(6), averaged over the motion dims.
"""

from __future__ import annotations

import numpy as np

from cqnas_lerobot.datagen.noise import action_jerk

__all__ = ["action_jerk", "high_frequency_energy", "noise_std", "power_spectrum", "second_difference"]

MAD_TO_STD = 1.0 / 0.6744897501960817  # 1 / Phi^-1(3/4): MAD of a Gaussian -> its std


def second_difference(actions: np.ndarray, motion_dims: int = 3) -> np.ndarray:
    """a_{t+1} - 2 a_t + a_{t-1} of the motion dims, [T - 2, motion_dims]."""
    a = np.asarray(actions, dtype=np.float64)[:, :motion_dims]
    return a[2:] - 2.0 * a[1:-1] + a[:-2]


def power_spectrum(actions: np.ndarray, motion_dims: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """(frequencies as a fraction of Nyquist [F], power |X_f|^2 of the mean-removed motion dims [F, dims])."""
    a = np.asarray(actions, dtype=np.float64)[:, :motion_dims]
    a = a - a.mean(0, keepdims=True)
    power = np.abs(np.fft.rfft(a, axis=0)) ** 2
    freq = np.fft.rfftfreq(len(a)) * 2.0  # cycles/sample -> fraction of Nyquist (0.5 cycles/sample)
    return freq, power


def high_frequency_energy(actions: np.ndarray, cutoff: float = 0.25, motion_dims: int = 3) -> float:
    """Share (0..1) of the motion dims' spectral energy at frequencies above `cutoff` x Nyquist, after
    removing the mean. 0 for a constant trace or fewer than 3 steps. At 80 fps, cutoff 0.25 is 10 Hz."""
    if not 0.0 < cutoff < 1.0:
        raise ValueError(f"cutoff={cutoff} is a fraction of the Nyquist frequency: use 0 < cutoff < 1")
    if len(actions) < 3:
        return 0.0
    freq, power = power_spectrum(actions, motion_dims)
    total = power.sum()
    return float(power[freq > cutoff].sum() / total) if total > 0 else 0.0


def noise_std(actions: np.ndarray, motion_dims: int = 3) -> float:
    """Robust white-noise std of the motion dims (see the module docstring); 0 for fewer than 3 steps."""
    if len(actions) < 3:
        return 0.0
    d = second_difference(actions, motion_dims)
    mad = np.median(np.abs(d - np.median(d, axis=0)), axis=0)
    return float(np.mean(mad * MAD_TO_STD / np.sqrt(6.0)))
