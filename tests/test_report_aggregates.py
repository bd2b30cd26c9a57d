"""Aggregates over seeds and conditions (rampbench.report.aggregates, rliable) on cases
with known answers."""

import numpy as np
import pytest

from rampbench.report.aggregates import aggregate_estimates, improvement_estimates


def test_mean_and_iqm_with_their_intervals():
    rng = np.random.default_rng(0)
    flat = np.full((3, 4), 0.8)
    noisy = np.clip(0.6 + 0.1 * rng.standard_normal((5, 4)), 0, 1)
    out = aggregate_estimates({"flat": flat, "noisy": noisy})
    assert out["flat"] == pytest.approx(np.array([[0.8, 0.8, 0.8]] * 2))  # nothing to resample
    (mean, lo, hi), (iqm, iqm_lo, iqm_hi) = out["noisy"]
    assert mean == pytest.approx(noisy.mean()) and lo < mean < hi
    from scipy.stats import trim_mean

    assert iqm == pytest.approx(trim_mean(noisy, 0.25, axis=None)) and iqm_lo < iqm < iqm_hi
    again = aggregate_estimates({"flat": flat, "noisy": noisy})
    assert np.array_equal(again["noisy"], out["noisy"])  # a fixed random state


def test_probability_of_improvement():
    better, worse = np.full((3, 2), 0.9), np.full((3, 2), 0.5)
    out = improvement_estimates({"x > y": (better, worse), "y > x": (worse, better),
                                 "x > x": (better, better.copy())})  # fmt: skip
    assert out["x > y"] == pytest.approx((1.0, 1.0, 1.0))
    assert out["y > x"] == pytest.approx((0.0, 0.0, 0.0))
    assert out["x > x"] == pytest.approx((0.5, 0.5, 0.5))


def test_the_one_step_improvement_and_profile_are_rliables_own_floats():
    """The report's P(X > Y) (one Mann-Whitney call over all conditions) and score
    distribution (every threshold at once) equal rliable's own functions float for
    float, on scores with ties, equal columns and runs of unequal number."""
    from rliable import library as rly
    from rliable import metrics as rlm

    from rampbench.report.aggregates import probability_of_improvement, score_distribution

    rng = np.random.default_rng(7)
    taus = np.linspace(0.0, 1.0, 101)
    for _ in range(200):
        n, k, m = rng.integers(2, 8, 3)
        x = rng.integers(0, 6, (n, m)) / 5  # few values: ties within and across
        y = rng.integers(0, 6, (k, m)) / 5
        assert probability_of_improvement(x, y) == rlm.probability_of_improvement(x, y)
        same = y[:n] if k >= n else x
        assert probability_of_improvement(same, same.copy()) == 0.5
        mixed = np.where(rng.random((n, m)) < 0.5, x, rng.random((n, m)))
        assert np.array_equal(score_distribution(mixed, taus),
                              rly.score_distributions(mixed, taus))  # fmt: skip
