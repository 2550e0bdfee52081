"""Spearman's rank correlation of paired values, with a percentile bootstrap interval.

The fusion study asks whether offline MSE predicts closed-loop driving (issue 28.6): over
every trained run, does a lower MSE go with a higher reward? The relation need not be linear
(reward saturates at a finished lap), so the measure is Spearman's ρ: Pearson's correlation
of the ranks, ties given their average rank (as ``scipy.stats.spearmanr`` does). Its
interval is the percentile bootstrap over the pairs: resample the runs with replacement,
recompute ρ, take the 2.5 % and 97.5 % quantiles. A resample whose x or y values are all
equal has no ρ (its ranks do not vary); such resamples are dropped and counted.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

MIN_PAIRS = 3  # two points are always perfectly ranked: ρ = ±1 says nothing


@dataclass(frozen=True)
class RankCorrelation:
    rho: float | None  # None: fewer than MIN_PAIRS pairs, or x or y all equal
    low: float | None
    high: float | None
    n: int  # pairs
    resamples: int  # bootstrap resamples drawn
    dropped: int  # resamples without a ρ (constant x or y), left out of the quantiles

    def as_dict(self) -> dict:
        return asdict(self)


def _rank_pearson(x_ranks: np.ndarray, y_ranks: np.ndarray) -> np.ndarray:
    """Pearson's r along the last axis; NaN where either side does not vary."""
    xc = x_ranks - x_ranks.mean(-1, keepdims=True)
    yc = y_ranks - y_ranks.mean(-1, keepdims=True)
    norm = np.sqrt((xc * xc).sum(-1) * (yc * yc).sum(-1))
    with np.errstate(invalid="ignore", divide="ignore"):
        r = (xc * yc).sum(-1) / norm
    # Rounding can push a perfect ranking a hair past ±1.
    return np.where(norm > 0, np.clip(r, -1.0, 1.0), np.nan)


def spearman(x: np.ndarray, y: np.ndarray) -> float | None:
    """Spearman's ρ of the pairs (x[i], y[i]); None when x or y has no spread or n < 2."""
    x, y = _pairs(x, y)
    if x.size < 2:
        return None
    from scipy.stats import rankdata  # here: scipy.stats costs every CLI verb ~1 s to import

    r = float(_rank_pearson(rankdata(x), rankdata(y)))
    return None if np.isnan(r) else r


def spearman_bootstrap(
    x: np.ndarray,
    y: np.ndarray,
    confidence: float = 0.95,
    resamples: int = 10_000,
    seed: int = 0,
) -> RankCorrelation:
    """ρ and its percentile bootstrap interval over the pairs (seeded: the same numbers give
    the same interval). Fewer than ``MIN_PAIRS`` pairs, or no spread, give no ρ."""
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    if resamples < 1:
        raise ValueError(f"resamples must be ≥ 1, got {resamples}")
    x, y = _pairs(x, y)
    rho = spearman(x, y) if x.size >= MIN_PAIRS else None
    if rho is None:
        return RankCorrelation(None, None, None, int(x.size), 0, 0)
    from scipy.stats import rankdata

    picks = np.random.default_rng(seed).integers(0, x.size, size=(resamples, x.size))
    rhos = _rank_pearson(rankdata(x[picks], axis=1), rankdata(y[picks], axis=1))
    kept = rhos[~np.isnan(rhos)]
    low = high = None
    if kept.size:  # else every resample was degenerate: a ρ without an interval
        alpha = (1 - confidence) / 2
        low, high = (float(q) for q in np.quantile(kept, [alpha, 1 - alpha]))
    return RankCorrelation(rho, low, high, int(x.size), resamples, int(resamples - kept.size))


def _pairs(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    x, y = np.asarray(x, dtype=np.float64).ravel(), np.asarray(y, dtype=np.float64).ravel()
    if x.shape != y.shape:
        raise ValueError(f"paired values need the same length, got {x.size} and {y.size}")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        raise ValueError("rank correlation got NaN or infinite values")
    return x, y
