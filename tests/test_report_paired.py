"""Paired comparisons on common episodes (rampbench.report.paired) on cases with known
answers."""

import math

import numpy as np
import pytest

from rampbench.report.paired import detectable_difference, paired_difference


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
