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
