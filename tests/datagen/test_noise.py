"""The human-like noise model: seeded, clean = expert, each effect does what it says."""

import numpy as np
import pytest

from cqnas_lerobot.datagen.noise import PRESETS, HumanNoise, NoiseConfig, action_jerk, get_preset


def smooth_expert(T=150):
    t = np.arange(T)[:, None]
    return np.concatenate([0.4 * np.sin(t / 20 + np.arange(3)), np.where(t > 60, 1.0, -1.0)], axis=1)


def run(cfg, seed, expert):
    noise = HumanNoise(cfg)
    skill = noise.reset(np.random.default_rng(seed))
    return skill, np.stack([noise(a) for a in expert])


def test_clean_preset_is_the_expert():
    expert = smooth_expert()
    _, out = run(PRESETS["clean"], 0, expert)
    np.testing.assert_array_equal(out, expert.astype(np.float32))
    _, out = run(get_preset("very_noisy", scale=0.0), 0, expert)
    np.testing.assert_array_equal(out, expert.astype(np.float32))


@pytest.mark.parametrize("preset", ["noisy", "very_noisy"])
def test_seeded_determinism_and_bounds(preset):
    expert = smooth_expert()
    s1, a1 = run(PRESETS[preset], 3, expert)
    s2, a2 = run(PRESETS[preset], 3, expert)
    _, a3 = run(PRESETS[preset], 4, expert)
    assert s1 == s2 and np.array_equal(a1, a2) and not np.array_equal(a1, a3)
    lo, hi = PRESETS[preset].skill_range
    assert lo <= s1 <= hi
    assert a1.dtype == np.float32 and np.all(np.abs(a1) <= 1.0)


def test_skill_mixes_good_and_poor_operators():
    expert = smooth_expert()
    errs = {}
    for seed in range(20):
        skill, out = run(PRESETS["noisy"], seed, expert)
        errs[skill] = np.abs(out - expert).mean()
    skills = np.array(sorted(errs))
    assert skills.min() < 0.5 < skills.max()
    assert errs[skills.max()] < errs[skills.min()]  # the best operator is closer to the expert
    assert action_jerk(run(PRESETS["very_noisy"], 0, expert)[1]) > 5 * action_jerk(expert)


def test_hesitation_holds_the_last_action():
    cfg = NoiseConfig(skill_range=[0.0, 0.0], jitter_std=0.1, hesitation_prob=1.0, hesitation_steps=[4, 4])
    _, out = run(cfg, 0, smooth_expert(40))
    # a fresh action, then held for 3 more steps, repeatedly
    for start in range(0, 36, 4):
        assert np.all(out[start + 1 : start + 4] == out[start])
    assert not np.array_equal(out[0], out[4])


def test_overshoot_then_correction_cancels():
    cfg = NoiseConfig(
        skill_range=[0.0, 0.0],
        overshoot_prob=1.0,
        overshoot_gain=[2.0, 2.0],
        overshoot_steps=[3, 3],
        correction_steps=[6, 6],
        ou_sigma=0.0,
    )
    expert = np.tile([0.2, -0.1, 0.05, 1.0], (9, 1))
    _, out = run(cfg, 0, expert)
    dev = out[:, :3] - expert[:, :3]
    np.testing.assert_allclose(dev[:3], np.tile([0.2, -0.1, 0.05], (3, 1)), atol=1e-6)  # gain 2: +100 %
    np.testing.assert_allclose(dev.sum(0), 0.0, atol=1e-6)  # the correction undoes it
    np.testing.assert_array_equal(out[:, 3], 1.0)  # gripper untouched


def test_ou_drift_is_time_correlated():
    cfg = NoiseConfig(skill_range=[0.0, 0.0], ou_sigma=0.1, ou_theta=0.05)
    expert = np.zeros((400, 4))
    _, out = run(cfg, 1, expert)
    x = out[:, 0] - out[:, 0].mean()
    assert np.corrcoef(x[:-1], x[1:])[0, 1] > 0.8


def test_bad_configs():
    with pytest.raises(ValueError, match="skill_range"):
        NoiseConfig(skill_range=[0.8, 0.2])
    with pytest.raises(ValueError, match="unknown noise preset"):
        get_preset("loud")
