"""Feature statistics in LeRobot's form (min, max, mean, std, count, q01..q99), per episode and merged.

LeRobot (``lerobot/datasets/compute_stats.py``, layout v3.0) keeps one set of statistics per
episode in ``meta/episodes/`` and the whole dataset's in ``meta/stats.json``; its policies
normalise their inputs with them. The shapes follow LeRobot's: a vector feature of D values
has stats of shape (D,), a one-value feature (1,), an RGB image feature (3, 1, 1) per
channel with pixels scaled to [0, 1], and ``count`` is always (1,).

Our per-episode quantiles are exact (``np.quantile``), where LeRobot estimates them from
histograms. Merging follows LeRobot's ``aggregate_stats`` rule, so ``meta/stats.json`` is what
LeRobot itself would compute from the same episode stats: count-weighted mean, pooled
variance (both exact for the whole dataset), min of mins, max of maxes, and for quantiles a
bound, not an estimate: the smallest episode value for q01..q50, the largest for q90, q99.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)
QUANTILE_KEYS = tuple(f"q{round(q * 100):02d}" for q in QUANTILES)
# Frames per episode that an image feature's stats are computed from, evenly spaced (LeRobot
# samples about 100 too: neighbouring frames are near-copies, so more adds little).
IMAGE_STATS_FRAMES = 100

Stats = dict[str, np.ndarray]


def vector_stats(values: np.ndarray) -> Stats:
    """Stats of ``values`` (N,) or (N, D) over the N frames; a (N,) input gives (1,) shapes."""
    values = np.asarray(values, dtype=np.float64)
    table = values.reshape(len(values), -1)
    if not len(table):
        raise ValueError("vector_stats needs at least one value")
    stats = {
        "min": table.min(axis=0),
        "max": table.max(axis=0),
        "mean": table.mean(axis=0),
        "std": table.std(axis=0),
        "count": np.array([len(table)]),
    }
    for key, value in zip(QUANTILE_KEYS, np.quantile(table, QUANTILES, axis=0), strict=True):
        stats[key] = value
    return stats


def sample_indices(length: int, most: int = IMAGE_STATS_FRAMES) -> np.ndarray:
    """At most ``most`` frame indices, evenly spaced over ``length`` frames, first and last
    included."""
    if length <= most:
        return np.arange(length)
    return np.unique(np.round(np.linspace(0, length - 1, most)).astype(np.int64))


def image_stats(frames: np.ndarray) -> Stats:
    """Per-channel stats of uint8 RGB ``frames`` (N, H, W, 3), pixels scaled to [0, 1], over
    :func:`sample_indices` of them; shapes (3, 1, 1), ``count`` = frames used."""
    picked = frames[sample_indices(len(frames))]
    pixels = picked.reshape(-1, picked.shape[-1]).astype(np.float64) / 255.0
    stats = vector_stats(pixels)
    stats = {k: (v if k == "count" else v.reshape(-1, 1, 1)) for k, v in stats.items()}
    stats["count"] = np.array([len(picked)])
    return stats


def merge_stats(episodes: Sequence[Stats]) -> Stats:
    """One feature's dataset stats from its episodes' (LeRobot's aggregate rule, module
    docstring)."""
    if not episodes:
        raise ValueError("merge_stats needs the stats of at least one episode")
    counts = np.array([s["count"][0] for s in episodes], dtype=np.float64)
    means = np.stack([s["mean"] for s in episodes])
    variances = np.stack([s["std"] for s in episodes]) ** 2
    weights = (counts / counts.sum()).reshape(-1, *([1] * (means.ndim - 1)))
    mean = (means * weights).sum(axis=0)
    variance = ((variances + (means - mean) ** 2) * weights).sum(axis=0)
    merged = {
        "min": np.min(np.stack([s["min"] for s in episodes]), axis=0),
        "max": np.max(np.stack([s["max"] for s in episodes]), axis=0),
        "mean": mean,
        "std": np.sqrt(variance),
        "count": np.array([int(counts.sum())]),
    }
    for key, q in zip(QUANTILE_KEYS, QUANTILES, strict=True):
        values = np.stack([s[key] for s in episodes])
        merged[key] = values.min(axis=0) if q <= 0.5 else values.max(axis=0)
    return merged


def as_json(stats: dict[str, Stats]) -> dict[str, dict[str, list]]:
    """``{feature: {stat: nested list}}``, as ``meta/stats.json`` and the episodes' ``stats/``
    columns store them."""
    return {key: {k: v.tolist() for k, v in s.items()} for key, s in stats.items()}
