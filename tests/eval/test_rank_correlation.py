"""Spearman's ρ and its bootstrap interval (issue 28.6): by hand with ties, against
``scipy.stats.spearmanr``, and the vectorised bootstrap against a plain loop."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import spearmanr

from gazedrive.eval.rank_correlation import spearman, spearman_bootstrap


def test_spearman_by_hand_with_a_tie():
    # x = [1, 2, 2, 3] ranks [1, 2.5, 2.5, 4] (the tie shares ranks 2 and 3); y = [1, 3, 2, 4]
    # ranks [1, 3, 2, 4]. Centred (mean 2.5): [-1.5, 0, 0, 1.5] and [-1.5, 0.5, -0.5, 1.5];
    # Σxy = 2.25 + 2.25 = 4.5, Σx² = 4.5, Σy² = 5 → ρ = 4.5 / √22.5 = √0.9 = 0.948683.
    assert spearman([1, 2, 2, 3], [1, 3, 2, 4]) == pytest.approx(math.sqrt(0.9), rel=1e-12)
    assert spearman([1, 2, 3], [30, 20, 10]) == pytest.approx(-1.0)
    # No spread on one side: no ranking to correlate.
    assert spearman([1, 1, 1], [1, 2, 3]) is None
    with pytest.raises(ValueError, match="same length"):
        spearman([1, 2], [1, 2, 3])
    with pytest.raises(ValueError, match="NaN"):
        spearman([1, np.nan, 3], [1, 2, 3])


@pytest.mark.parametrize("seed", range(4))
def test_spearman_matches_scipy_with_ties(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(5, 40))
    x = np.round(rng.normal(size=n), 1)  # rounding makes ties
    y = np.round(0.5 * x + rng.normal(size=n), 1)
    assert spearman(x, y) == pytest.approx(spearmanr(x, y).statistic, abs=1e-12)


def test_the_bootstrap_is_the_loop_over_resampled_runs():
    rng = np.random.default_rng(7)
    x = np.round(rng.normal(size=12), 1)
    y = np.round(-x + rng.normal(size=12), 1)
    got = spearman_bootstrap(x, y, resamples=300, seed=3)
    # The same resamples, one at a time with scipy; constant resamples have no ρ.
    picks = np.random.default_rng(3).integers(0, 12, size=(300, 12))
    rhos = [spearmanr(x[p], y[p]).statistic for p in picks if np.ptp(x[p]) > 0 and np.ptp(y[p]) > 0]
    assert got.rho == pytest.approx(spearmanr(x, y).statistic, abs=1e-12)
    assert (got.low, got.high) == pytest.approx(tuple(np.quantile(rhos, [0.025, 0.975])))
    assert got.n == 12 and got.resamples == 300 and got.dropped == 300 - len(rhos)
    assert got.low <= got.rho <= got.high < 0
    assert spearman_bootstrap(x, y, resamples=300, seed=3) == got  # seeded


def test_too_few_runs_give_no_rho():
    two = spearman_bootstrap([0.1, 0.2], [5.0, 1.0])
    assert (two.rho, two.low, two.high, two.n) == (None, None, None, 2)
    flat = spearman_bootstrap([0.1, 0.1, 0.1], [5.0, 1.0, 3.0])
    assert flat.rho is None and flat.resamples == 0
    # Three distinct runs: most resamples repeat one, yet every kept ρ is a real number.
    three = spearman_bootstrap([0.1, 0.2, 0.3], [9.0, 5.0, 1.0], resamples=500)
    assert three.rho == pytest.approx(-1.0)
    assert three.low == pytest.approx(-1.0) and three.high == pytest.approx(-1.0)
    assert 0 < three.dropped < 500  # all-one-run resamples (3 of 27 picks) are dropped
    with pytest.raises(ValueError, match="confidence"):
        spearman_bootstrap([1, 2, 3], [1, 2, 3], confidence=1.0)
