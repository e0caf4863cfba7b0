"""cqnas_lerobot.stats (rliable underneath) against brute-force loops on random scores."""

import numpy as np
from scipy.stats import trim_mean

from cqnas_lerobot.stats import (
    iqm,
    iqm_difference_ci,
    paired_iqm_difference_ci,
    performance_profiles,
    probability_of_improvement_ci,
    stratified_bootstrap_ci,
)


def _bootstrap_loop(scores, stat, reps, seed):
    """Seeds resampled with replacement within each task ([tasks, seeds, ...]), a plain loop."""
    rng = np.random.default_rng(seed)
    tasks, seeds = scores.shape[:2]
    return np.array([stat(np.stack([scores[t, rng.integers(0, seeds, seeds)] for t in range(tasks)]))
                     for _ in range(reps)])  # fmt: skip


def _trimmed(s):
    return trim_mean(s.ravel(), 0.25)


def test_iqm_is_the_mean_of_the_middle_half():
    rng = np.random.default_rng(0)
    for n in (4, 8, 12, 20):
        x = rng.normal(size=n)
        s = np.sort(x)
        assert np.isclose(iqm(x), s[n // 4 : n - n // 4].mean())


def test_bootstrap_ci_matches_a_plain_loop():
    scores = np.random.default_rng(1).uniform(size=(3, 5))
    point, low, high = stratified_bootstrap_ci(scores, n_boot=300, seed=7)
    boots = _bootstrap_loop(scores, _trimmed, 2000, 3)
    assert point == iqm(scores) and low <= point <= high
    assert abs(low - np.quantile(boots, 0.025)) < 0.05 and abs(high - np.quantile(boots, 0.975)) < 0.05
    # stratified by task: two tasks far apart with little seed spread give a narrow interval
    tasks = np.array([[0.0, 0.05, 0.1, 0.05, 0.0, 0.1], [0.9, 1.0, 0.95, 1.0, 0.9, 0.95]])
    _, low, high = stratified_bootstrap_ci(tasks, n_boot=300)
    assert high - low < 0.15


def test_iqm_difference_and_probability_of_improvement_match_loops():
    rng = np.random.default_rng(2)
    a, b = rng.uniform(0.3, 1.0, size=(2, 6)), rng.uniform(0.0, 0.7, size=(2, 6))
    point, low, high = iqm_difference_ci(a, b, n_boot=300, seed=1)
    boots = _bootstrap_loop(a, _trimmed, 2000, 5) - _bootstrap_loop(b, _trimmed, 2000, 6)
    assert np.isclose(point, iqm(a) - iqm(b))
    assert abs(low - np.quantile(boots, 0.025)) < 0.05 and abs(high - np.quantile(boots, 0.975)) < 0.05
    p, p_low, p_high = probability_of_improvement_ci(a, b, n_boot=50)
    by_task = [np.mean([(x > y) + 0.5 * (x == y) for x in a[t] for y in b[t]]) for t in range(2)]
    assert np.isclose(p, np.mean(by_task)) and p_low <= p <= p_high


def test_paired_difference_matches_a_joint_loop_and_is_tighter_than_unpaired():
    """Two modes of the same 6 policies: the run-to-run spread is shared, the mode effect is small."""
    rng = np.random.default_rng(4)
    a = rng.uniform(0.0, 1.0, size=(2, 6))
    b = np.clip(a - 0.05 + rng.normal(0, 0.03, size=a.shape), 0, 1)
    point, low, high = paired_iqm_difference_ci(a, b, n_boot=400, seed=2)
    both = np.stack([a, b], axis=-1)  # [tasks, seeds, 2]: the loop draws one set of runs for a and b
    boots = _bootstrap_loop(both, lambda s: _trimmed(s[..., 0]) - _trimmed(s[..., 1]), 2000, 8)
    assert np.isclose(point, iqm(a) - iqm(b)) and low <= point <= high
    assert abs(low - np.quantile(boots, 0.025)) < 0.02 and abs(high - np.quantile(boots, 0.975)) < 0.02
    _, u_low, u_high = iqm_difference_ci(a, b, n_boot=400, seed=2)
    assert high - low < 0.5 * (u_high - u_low)


def test_constant_scores_and_profiles():
    np.testing.assert_allclose(stratified_bootstrap_ci(np.full((2, 5), 0.4)), (0.4, 0.4, 0.4))
    taus = np.linspace(0, 1, 5)
    profiles, _ = performance_profiles({"m": np.array([[0.1, 0.5, 0.9, 1.0]])}, taus, n_boot=50)
    np.testing.assert_allclose(profiles["m"], [1.0, 0.75, 0.5, 0.5, 0.0])  # fraction of runs > tau


def test_intervals_depend_on_their_seed_only():
    """rliable resamples with numpy's global RNG: an interval must not change with the draws made before it
    (a report that adds a task must not move another task's CI), and it leaves the global RNG as it was."""
    rng = np.random.default_rng(3)
    a, b = rng.uniform(size=(1, 5)), rng.uniform(size=(1, 5))
    first = iqm_difference_ci(a, b, n_boot=200), stratified_bootstrap_ci(a, n_boot=200)
    np.random.seed(123)
    np.random.rand(17)
    state = np.random.get_state()[1].copy()
    again = iqm_difference_ci(a, b, n_boot=200), stratified_bootstrap_ci(a, n_boot=200)
    assert again == first
    np.testing.assert_array_equal(np.random.get_state()[1], state)
    assert iqm_difference_ci(a, b, n_boot=200, seed=1) != first[0]  # the seed does choose the resamples
