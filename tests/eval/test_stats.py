"""Bootstrap intervals and paired differences."""

from __future__ import annotations

import numpy as np
import pytest

from gazedrive.eval.stats import (
    bootstrap_ci,
    holm,
    paired_difference,
    paired_p_value,
    t_interval,
)


def test_interval_contains_the_mean_and_shrinks_with_n():
    rng = np.random.default_rng(0)
    small = bootstrap_ci(rng.normal(1.0, 1.0, 5))
    large = bootstrap_ci(rng.normal(1.0, 1.0, 500))
    assert small.low <= small.mean <= small.high
    assert (large.high - large.low) < (small.high - small.low)
    assert large.low < 1.0 < large.high
    # The percentile bootstrap of a mean is close to mean ± 1.96 s/√n for large n.
    assert large.high - large.low == pytest.approx(2 * 1.96 / np.sqrt(500), rel=0.15)


def test_single_value_and_bad_input():
    one = bootstrap_ci([0.25])
    assert (one.mean, one.low, one.high) == (0.25, 0.25, 0.25)
    with pytest.raises(ValueError, match="at least one"):
        bootstrap_ci([])
    with pytest.raises(ValueError, match="NaN"):
        bootstrap_ci([1.0, np.nan])


def test_paired_difference_removes_shared_variation():
    seeds_effect = np.array([0.0, 5.0, -3.0, 2.0, 8.0])
    a, b = seeds_effect + 1.0, seeds_effect + 1.2
    diff = paired_difference(a, b)
    assert diff.mean == pytest.approx(-0.2)
    assert diff.high - diff.low == pytest.approx(0.0, abs=1e-12)
    assert bootstrap_ci(a).high - bootstrap_ci(a).low > 1.0
    with pytest.raises(ValueError, match="same shape"):
        paired_difference([1.0], [1.0, 2.0])


def test_t_interval_worked_example():
    # Differences 0.1, 0.3, 0.2: mean 0.2, s = 0.1, t(0.975, 2) = 4.302653, half = 0.248414.
    d = t_interval([0.1, 0.3, 0.2])
    assert d.mean == pytest.approx(0.2)
    assert d.high - d.mean == pytest.approx(4.302653 * 0.1 / np.sqrt(3), rel=1e-6)
    assert d.low == pytest.approx(0.2 - 0.248414, abs=1e-6) and d.n == 3
    # The bootstrap of the same three values cannot reach beyond their range: too narrow.
    boot = bootstrap_ci([0.1, 0.3, 0.2])
    assert boot.low >= 0.1 and d.low < 0 < boot.low
    assert paired_difference([1.1, 1.3, 1.2], [1.0, 1.0, 1.0]).as_dict() == pytest.approx(
        {"mean": 0.2, "low": d.low, "high": d.high, "n": 3}
    )


def test_the_paired_p_value_is_scipys_ttest_rel_and_matches_the_interval():
    from scipy.stats import ttest_rel

    rng = np.random.default_rng(3)
    for n in (2, 3, 5, 12):
        a, b = rng.normal(0.0, 1.0, n), rng.normal(0.4, 1.0, n)
        assert paired_p_value(a, b) == pytest.approx(ttest_rel(a, b).pvalue, rel=1e-10)
        # The test the 95 % interval inverts: p < 0.05 exactly when 0 is outside it.
        diff = paired_difference(a, b)
        assert (paired_p_value(a, b) < 0.05) == (not diff.low <= 0 <= diff.high)
    # Differences 0.1, 0.3, 0.2: t = 0.2 / (0.1/√3) = 3.4641, two-sided p(2 df) = 0.07418.
    assert paired_p_value([1.1, 1.3, 1.2], [1.0, 1.0, 1.0]) == pytest.approx(0.07418, abs=1e-5)
    assert paired_p_value([1.0], [0.0]) is None  # one pair: no test
    assert paired_p_value([1.0, 2.0], [1.0, 2.0]) == 1.0  # no difference at all
    assert paired_p_value([2.0, 3.0, 4.0], [1.0, 2.0, 3.0]) == 0.0  # a constant one
    with pytest.raises(ValueError, match="same shape"):
        paired_p_value([1.0, 2.0], [1.0])


def test_holm_by_hand():
    # Sorted 0.01, 0.03, 0.04 → × 3, 2, 1 = 0.03, 0.06, 0.04 → non-decreasing 0.03, 0.06, 0.06.
    assert holm([0.01, 0.04, 0.03]) == pytest.approx([0.03, 0.06, 0.06])
    assert holm([0.5, 0.001]) == pytest.approx([0.5, 0.002])
    assert holm([0.6, 0.9]) == pytest.approx([1.0, 1.0])  # capped at 1
    assert holm([0.02]) == [0.02] and holm([]) == []
    # Never below the raw p, never above Bonferroni's m·p.
    p = np.random.default_rng(0).uniform(0, 0.2, 9)
    adjusted = np.array(holm(list(p)))
    assert np.all(adjusted >= p) and np.all(adjusted <= np.minimum(1, 9 * p) + 1e-15)
    with pytest.raises(ValueError, match="p-values"):
        holm([0.2, 1.5])
