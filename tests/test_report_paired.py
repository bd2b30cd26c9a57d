"""Paired comparisons on common episodes (rampbench.report.paired) on cases with known
answers."""

import math

import numpy as np
import pytest

from rampbench.report.paired import detectable_difference, holm, paired_difference, seed_test


def test_a_method_against_itself_differs_by_nothing():
    """Seeds that agree: no difference and no interval; seeds that vary: no difference,
    an interval around it (each side's seeds are resampled on their own)."""
    rng = np.random.default_rng(3)
    same = np.tile(rng.random(50) < 0.7, (3, 1)).astype(float)
    assert paired_difference(same, same.copy()) == (0.0, 0.0, 0.0)
    a = (rng.random((3, 50)) < 0.7).astype(float)
    diff, lo, hi = paired_difference(a, a.copy())
    assert diff == 0.0 and lo < 0.0 < hi


def test_shared_episode_variation_cancels_and_seed_variation_stays():
    """B fails on the same hard episodes as A plus 10 % more: the paired interval is
    narrow around +10 points; the seeds' spread widens it."""
    hard = np.arange(100) < 40
    b = np.tile(~hard, (1, 1)).astype(float)  # a reference: one row
    b[0, 40:50] = 0.0
    a = np.tile(~hard, (3, 1)).astype(float)
    diff, lo, hi = paired_difference(a, b)
    assert diff == pytest.approx(10.0)
    assert 3.0 < lo < diff < hi < 17.0  # only the 10 episodes that differ vary
    spread = a.copy()
    spread[0, 50:60] = 0.0  # one seed worse on 10 episodes
    _, lo2, hi2 = paired_difference(spread, b)
    assert hi2 - lo2 > hi - lo


def test_the_detectable_difference_is_the_power_formula():
    a = np.array([[1.0] * 9 + [0.0], [1.0] * 8 + [0.0] * 2, [1.0] * 7 + [0.0] * 3])  # 90/80/70 %
    s = float(np.std([0.9, 0.8, 0.7], ddof=1))
    ref = np.ones((1, 10))
    assert detectable_difference(a, ref, 3) == pytest.approx(100 * 2.8 * s / math.sqrt(3))
    assert detectable_difference(a, a, 10) == pytest.approx(100 * 2.8 * s * math.sqrt(2 / 10))
    assert math.isnan(detectable_difference(ref, ref, 3))


def test_seed_tests_and_holm_give_the_textbook_answers():
    """Seeds as units: 90/80/70 % against a reference at 50 %: t = 5.20, 2 df, p = 0.0351;
    against seeds at 50/60/40 %: Welch t = 3.67, 4 df, p = 0.0213. Holm on (0.01, 0.04,
    0.03): 0.03, 0.06, 0.06 (the step-down's running maximum)."""
    a = np.array([[1.0] * 9 + [0.0], [1.0] * 8 + [0.0] * 2, [1.0] * 7 + [0.0] * 3])
    ref = np.array([[1.0] * 5 + [0.0] * 5])
    b = np.array([[1.0] * 5 + [0.0] * 5, [1.0] * 6 + [0.0] * 4, [1.0] * 4 + [0.0] * 6])
    assert seed_test(a, ref) == pytest.approx(0.0351, abs=1e-4)
    assert seed_test(a, b) == pytest.approx(0.0213, abs=1e-4)
    assert math.isnan(seed_test(ref, ref)) and math.isnan(seed_test(a[:1], a[:1]))
    assert holm([0.01, 0.04, 0.03]) == pytest.approx([0.03, 0.06, 0.06])
    adjusted = holm([0.01, math.nan, 0.04])
    assert adjusted[0] == pytest.approx(0.02) and math.isnan(adjusted[1])


def test_the_counted_bootstrap_is_the_indexed_one():
    """paired_difference sums each draw from how often it picks each seed and episode;
    the interval is the one indexing the matrices draw by draw gives, float for float."""
    from rampbench.report.paired import RESAMPLES

    def indexed(a, b, seed=0):
        rng = np.random.default_rng(seed)
        n_e = a.shape[1]
        draws = np.empty(RESAMPLES)
        for k in range(RESAMPLES):
            episodes = rng.integers(0, n_e, n_e)
            rows_a = rng.integers(0, len(a), len(a)) if len(a) > 1 else np.zeros(1, int)
            rows_b = rng.integers(0, len(b), len(b)) if len(b) > 1 else np.zeros(1, int)
            draws[k] = a[rows_a][:, episodes].mean() - b[rows_b][:, episodes].mean()
        lo, hi = np.percentile(100.0 * draws, [2.5, 97.5])
        return 100.0 * float(a.mean() - b.mean()), float(lo), float(hi)

    rng = np.random.default_rng(11)
    shapes = ((5, 5, 200), (3, 1, 37), (1, 4, 90), (1, 1, 20), (10, 10, 400))
    for seeds_a, seeds_b, episodes in shapes:
        a = (rng.random((seeds_a, episodes)) < 0.8).astype(float)
        b = (rng.random((seeds_b, episodes)) < 0.7).astype(float)
        assert paired_difference(a, b) == indexed(a, b)
