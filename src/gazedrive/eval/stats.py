"""Means with 95 % confidence intervals, and paired differences between models.

Seeds are the unit of replication: each trained seed of a model gives one number, and the
interval says how much that number moves between seeds. Paired differences compare models
trained with the same seed (same data order, same initialisation stream), which removes the
seed-to-seed variation the two share.

Paired differences use Student's t interval, ``mean ± t(0.975, n−1)·s/√n``: with the 3–5
seeds a study can afford, a percentile bootstrap has only a handful of distinct resamples
and comes out too narrow (at n = 3 it cannot be wider than the range of the values, where
the t interval is ±4.3 standard errors), so "the interval excludes 0" would be claimed too
often. Means of one model keep the percentile bootstrap (they are described, not tested).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Interval:
    mean: float
    low: float
    high: float
    n: int

    def __str__(self) -> str:
        return f"{self.mean:.5f} [{self.low:.5f}, {self.high:.5f}]"

    def as_dict(self) -> dict:
        return {"mean": self.mean, "low": self.low, "high": self.high, "n": self.n}


def _checked(values: np.ndarray, confidence: float, name: str) -> np.ndarray:
    values = np.asarray(values, dtype=np.float64).ravel()
    if values.size == 0:
        raise ValueError(f"{name} needs at least one value")
    if not np.all(np.isfinite(values)):
        raise ValueError(f"{name} got NaN or infinite values")
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    return values


def bootstrap_ci(
    values: np.ndarray, confidence: float = 0.95, resamples: int = 10_000, seed: int = 0
) -> Interval:
    """Percentile bootstrap interval of the mean. One value gives a zero-width interval."""
    values = _checked(values, confidence, "bootstrap_ci")
    mean = float(values.mean())
    if values.size == 1:
        return Interval(mean, mean, mean, 1)
    rng = np.random.default_rng(seed)
    picks = rng.integers(0, values.size, size=(resamples, values.size))
    means = values[picks].mean(axis=1)
    alpha = (1 - confidence) / 2
    low, high = np.quantile(means, [alpha, 1 - alpha])
    return Interval(mean, float(low), float(high), int(values.size))


def t_interval(values: np.ndarray, confidence: float = 0.95) -> Interval:
    """Student's t interval of the mean. One value gives a zero-width interval (n = 1)."""
    from scipy.stats import t

    values = _checked(values, confidence, "t_interval")
    mean = float(values.mean())
    if values.size == 1:
        return Interval(mean, mean, mean, 1)
    half = float(t.ppf((1 + confidence) / 2, values.size - 1)) * values.std(ddof=1)
    half /= np.sqrt(values.size)
    return Interval(mean, mean - half, mean + half, int(values.size))


def paired_difference(a: np.ndarray, b: np.ndarray, confidence: float = 0.95) -> Interval:
    """t interval of mean(a - b) over pairs (same seed): negative means ``a`` is lower."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a.shape != b.shape:
        raise ValueError(f"paired values need the same shape, got {a.shape} and {b.shape}")
    return t_interval(a - b, confidence)


def paired_p_value(a: np.ndarray, b: np.ndarray) -> float | None:
    """Two-sided p-value of the paired t test of mean(a - b) = 0 (``scipy.stats.ttest_rel``),
    the test :func:`paired_difference`'s interval inverts: p < 0.05 exactly when its 95 %
    interval excludes 0. None for fewer than 2 pairs (no test). Differences without spread
    have no t statistic: all zero gives p = 1 (no difference at all), a constant non-zero
    difference p = 0 (scipy returns NaN and ±inf's p there)."""
    from scipy.stats import t

    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a.shape != b.shape:
        raise ValueError(f"paired values need the same shape, got {a.shape} and {b.shape}")
    diff = _checked(a - b, 0.95, "paired_p_value")
    if diff.size < 2:
        return None
    mean, sd = float(diff.mean()), float(diff.std(ddof=1))
    if sd == 0.0:
        return 1.0 if mean == 0.0 else 0.0
    statistic = mean / (sd / np.sqrt(diff.size))
    return float(2 * t.sf(abs(statistic), diff.size - 1))


def holm(p_values: list[float]) -> list[float]:
    """Holm–Bonferroni adjusted p-values, in the order given: the k-th smallest of m is
    multiplied by (m − k + 1), then made non-decreasing in that order and capped at 1. A
    comparison is called at level α when its adjusted p is below α; the chance of calling
    any true null among the m is then at most α (Holm 1979), with no assumption on how the
    comparisons depend on each other (they share Model1's runs here)."""
    p = np.asarray(p_values, dtype=np.float64)
    if p.ndim != 1 or np.any(~np.isfinite(p)) or np.any((p < 0) | (p > 1)):
        raise ValueError(f"holm needs p-values in [0, 1], got {list(p_values)}")
    order = np.argsort(p, kind="stable")
    m = p.size
    scaled = np.minimum(1.0, (m - np.arange(m)) * p[order])
    adjusted = np.empty(m)
    adjusted[order] = np.maximum.accumulate(scaled)
    return [float(v) for v in adjusted]
