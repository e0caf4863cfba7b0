import numpy as np
from scipy.stats import trim_mean

from cqnas_lerobot.stats import iqm, stratified_bootstrap_ci


def test_iqm_is_the_mean_of_the_middle_half():
    rng = np.random.default_rng(0)
    for n in (4, 8, 12, 20):
        x = rng.normal(size=n)
        s = np.sort(x)
        assert np.isclose(iqm(x), s[n // 4 : n - n // 4].mean())


def test_bootstrap_matches_a_plain_loop_and_covers_the_iqm():
    rng = np.random.default_rng(1)
    scores = rng.uniform(size=(3, 5))
    point, low, high = stratified_bootstrap_ci(scores, n_boot=500, seed=7)
    # brute force with the same random draws
    draws = np.random.default_rng(7).integers(0, 5, size=(500, 3, 5))
    boots = [trim_mean(np.concatenate([scores[t, draws[b, t]] for t in range(3)]), 0.25) for b in range(500)]
    assert np.isclose(low, np.quantile(boots, 0.025)) and np.isclose(high, np.quantile(boots, 0.975))
    assert low <= point <= high and point == iqm(scores)


def test_constant_scores_have_a_zero_width_interval():
    np.testing.assert_allclose(stratified_bootstrap_ci(np.full((2, 5), 0.4)), (0.4, 0.4, 0.4))
