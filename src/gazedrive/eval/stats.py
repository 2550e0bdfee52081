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
