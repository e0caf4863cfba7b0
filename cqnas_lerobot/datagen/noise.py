"""Human-like corruption of a scripted expert's actions, for noisy-demonstration datasets.

The Meta-World experts are closed-loop, so i.i.d. noise barely hurts them (see sim_notes). A human
operator's errors are time-correlated: they drift, hesitate, overshoot and correct. `HumanNoise` adds, per
step and in this order:

- overshoot and correction: with probability `overshoot_prob` per step an overshoot starts; for
  `overshoot_steps` the motion dims get +v (v = (gain - 1) x the expert action at onset), then for
  `correction_steps` they get -v x overshoot/correction steps, so the net displacement error cancels;
- Ornstein-Uhlenbeck drift: x <- x - theta x + ou_sigma N(0, 1), added to the motion dims;
- Gaussian jitter (`jitter_std` on the motion dims, `grip_jitter_std` on the gripper);
- hesitation: with probability `hesitation_prob` per step the operator holds the last executed action for a
  random number of steps in [hesitation_steps[0], hesitation_steps[1]].

Each episode draws an operator skill s ~ U(skill_range); every magnitude and probability above is scaled by
(1 - s), so s = 1 is the expert and a dataset mixes good and poor demos. Everything is seeded numpy.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np


@dataclass
class NoiseConfig:
    """Noise of the worst operator (skill 0); a skill s operator gets (1 - s) x these.

    Args:
        skill_range: [low, high] of the per-episode operator skill, in [0, 1]. Most likely changed.
        jitter_std: Gaussian std on the motion dims (xyz), in action units ([-1, 1] box).
        grip_jitter_std: Gaussian std on the gripper dim.
        ou_theta: OU mean reversion per step (0..1); ou_sigma: OU noise std per step.
        hesitation_prob: Chance per step to start holding the last action; hesitation_steps: [min, max].
        overshoot_prob: Chance per step to start an overshoot; overshoot_gain: [min, max] multiplier
            of the expert motion at onset; overshoot_steps / correction_steps: [min, max] durations.
        motion_dims: How many leading action dims are motion (the rest, e.g. the gripper, only jitter).
        scale: Global multiplier on every magnitude and probability (for noise sweeps).
    """

    skill_range: list[float] = field(default_factory=lambda: [1.0, 1.0])
    jitter_std: float = 0.0
    grip_jitter_std: float = 0.0
    ou_theta: float = 0.15
    ou_sigma: float = 0.0
    hesitation_prob: float = 0.0
    hesitation_steps: list[int] = field(default_factory=lambda: [2, 8])
    overshoot_prob: float = 0.0
    overshoot_gain: list[float] = field(default_factory=lambda: [1.5, 2.5])
    overshoot_steps: list[int] = field(default_factory=lambda: [2, 5])
    correction_steps: list[int] = field(default_factory=lambda: [3, 8])
    motion_dims: int = 3
    scale: float = 1.0

    def __post_init__(self):
        lo, hi = self.skill_range
        if not 0.0 <= lo <= hi <= 1.0:
            raise ValueError(f"NoiseConfig.skill_range={self.skill_range}: need 0 <= low <= high <= 1")
        for name in ("hesitation_steps", "overshoot_steps", "correction_steps"):
            a, b = getattr(self, name)
            if not 1 <= a <= b:
                raise ValueError(f"NoiseConfig.{name}={getattr(self, name)}: need 1 <= min <= max")
        if not 0.0 <= self.ou_theta <= 1.0:
            raise ValueError(f"NoiseConfig.ou_theta={self.ou_theta} must be in [0, 1]")

    @property
    def is_clean(self) -> bool:
        return (
            self.scale == 0
            or self.skill_range[0] == 1.0
            or not any(
                (
                    self.jitter_std,
                    self.grip_jitter_std,
                    self.ou_sigma,
                    self.hesitation_prob,
                    self.overshoot_prob,
                )
            )
        )


PRESETS: dict[str, NoiseConfig] = {
    "clean": NoiseConfig(),
    "noisy": NoiseConfig(
        skill_range=[0.3, 1.0],
        jitter_std=0.3,
        grip_jitter_std=0.1,
        ou_sigma=0.15,
        hesitation_prob=0.04,
        overshoot_prob=0.04,
    ),
    "very_noisy": NoiseConfig(
        skill_range=[0.0, 0.6],
        jitter_std=0.5,
        grip_jitter_std=0.2,
        ou_sigma=0.25,
        hesitation_prob=0.06,
        hesitation_steps=[3, 12],
        overshoot_prob=0.06,
        overshoot_gain=[2.0, 3.5],
    ),
}


def get_preset(name: str, scale: float = 1.0) -> NoiseConfig:
    if name not in PRESETS:
        raise ValueError(f"unknown noise preset '{name}': use one of {sorted(PRESETS)}")
    return replace(PRESETS[name], scale=scale)


class HumanNoise:
    """Stateful per-episode noise process: `reset(rng)` at each episode start, then `__call__(expert_a)`."""

    def __init__(self, cfg: NoiseConfig, action_dim: int = 4, low: float = -1.0, high: float = 1.0):
        self.cfg, self.action_dim, self.low, self.high = cfg, action_dim, low, high
        self.motion = min(cfg.motion_dims, action_dim)
        self.rng = np.random.default_rng(0)
        self.skill = 1.0
        self._reset_state()

    def _reset_state(self):
        self._ou = np.zeros(self.motion)
        self._last: np.ndarray | None = None
        self._hold = 0
        self._over_left = self._corr_left = 0
        self._over_v = np.zeros(self.motion)
        self._corr_v = np.zeros(self.motion)

    def reset(self, rng: np.random.Generator) -> float:
        """Start an episode: draw the operator's skill from `rng` (kept for the episode). Returns the skill."""
        self.rng = rng
        lo, hi = self.cfg.skill_range
        self.skill = float(rng.uniform(lo, hi)) if hi > lo else float(lo)
        self._reset_state()
        return self.skill

    @property
    def intensity(self) -> float:
        return (1.0 - self.skill) * self.cfg.scale

    def __call__(self, expert_action: np.ndarray) -> np.ndarray:
        a = np.asarray(expert_action, dtype=np.float64).copy()
        k = self.intensity
        if k <= 0.0 or self.cfg.is_clean:
            self._last = a
            return a.astype(np.float32)
        cfg, rng, m = self.cfg, self.rng, self.motion
        if self._hold > 0 and self._last is not None:  # hesitating: repeat the last executed action
            self._hold -= 1
            return self._last.astype(np.float32)

        # overshoot then correction
        if self._over_left == 0 and self._corr_left == 0 and rng.random() < min(1.0, cfg.overshoot_prob * k):
            gain = rng.uniform(*cfg.overshoot_gain)
            n_over = int(rng.integers(cfg.overshoot_steps[0], cfg.overshoot_steps[1] + 1))
            n_corr = int(rng.integers(cfg.correction_steps[0], cfg.correction_steps[1] + 1))
            self._over_v = (gain - 1.0) * a[:m] * min(1.0, k * 2)
            self._corr_v = -self._over_v * n_over / n_corr
            self._over_left, self._corr_left = n_over, n_corr
        if self._over_left > 0:
            a[:m] += self._over_v
            self._over_left -= 1
        elif self._corr_left > 0:
            a[:m] += self._corr_v
            self._corr_left -= 1

        # time-correlated drift and jitter
        self._ou += -cfg.ou_theta * self._ou + cfg.ou_sigma * k * rng.standard_normal(m)
        a[:m] += self._ou + cfg.jitter_std * k * rng.standard_normal(m)
        if self.action_dim > m:
            a[m:] += cfg.grip_jitter_std * k * rng.standard_normal(self.action_dim - m)
        a = np.clip(a, self.low, self.high)

        if rng.random() < min(1.0, cfg.hesitation_prob * k):
            self._hold = int(rng.integers(cfg.hesitation_steps[0], cfg.hesitation_steps[1] + 1)) - 1
        self._last = a
        return a.astype(np.float32)


def action_jerk(actions: np.ndarray, motion_dims: int = 3) -> float:
    """Mean norm of the second difference of the motion dims (actions are velocity commands, so this is a
    jerk proxy): mean_t || a_{t+1} - 2 a_t + a_{t-1} ||. 0 for episodes shorter than 3 steps."""
    a = np.asarray(actions, dtype=np.float64)[:, :motion_dims]
    if len(a) < 3:
        return 0.0
    return float(np.linalg.norm(a[2:] - 2 * a[1:-1] + a[:-2], axis=1).mean())
