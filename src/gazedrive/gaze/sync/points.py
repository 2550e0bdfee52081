"""One gaze point per frame from samples on the simulator clock (sync steps 2-7), vectorised.

The steps are described in gazedrive.gaze.sync.dataset.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from gazedrive import constants
from gazedrive.gaze.sync.config import SyncConfig

FRAMES_PER_BLOCK = 1 << 16  # ÷ window: frames synced at once, bounding memory


def sync_points(
    sample_t: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    usable: np.ndarray,
    frame_t: np.ndarray,
    config: SyncConfig,
    width: int,
) -> pd.DataFrame:
    """One gaze point per frame; all times on the simulator clock. Vectorised, no loops
    over frames (blocks of frames bound the memory of long windows)."""
    usable = np.asarray(usable, dtype=bool)
    frame_t = np.asarray(frame_t, dtype=np.float64)
    n_frames = len(frame_t)
    good = np.flatnonzero(usable)
    pos = np.searchsorted(sample_t[good], frame_t, side="right") - 1
    has = pos >= 0
    ref = good[np.maximum(pos, 0)] if len(good) else np.zeros(n_frames, dtype=np.int64)
    has &= len(good) > 0
    if len(good):
        has &= frame_t - sample_t[ref] <= config.max_age_s
    gx, gy = np.full(n_frames, np.nan), np.full(n_frames, np.nan)
    count = np.zeros(n_frames, dtype=np.int64)
    block = max(1, FRAMES_PER_BLOCK // config.window)
    for start in range(0, n_frames, block):
        part = slice(start, start + block)
        gx[part], gy[part], count[part] = _window_means(
            ref[part], has[part], x, y, usable, config, config.outlier_radius_frac * width
        )
    return pd.DataFrame(
        {
            constants.FRAME_INDEX: np.arange(n_frames, dtype=np.int32),
            "x": gx.astype(np.float32),
            "y": gy.astype(np.float32),
            "valid": has,
            "n_samples": count.astype(np.int8),
        }
    )


def _window_means(
    ref: np.ndarray,
    has: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    usable: np.ndarray,
    config: SyncConfig,
    radius: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Weighted mean of each frame's window (steps 4-6): x, y (NaN without gaze), count."""
    idx = ref[:, None] - np.arange(config.window)[None, :]  # (frames, window); 0 = reference
    use = (idx >= 0) & has[:, None]
    idx = np.maximum(idx, 0)
    use &= usable[idx]
    xs, ys = x[idx].astype(np.float64), y[idx].astype(np.float64)
    use = _drop_outliers(xs, ys, use, radius)
    w = np.where(use, config.weights[None, :], 0.0)
    total = w.sum(1)
    with np.errstate(invalid="ignore", divide="ignore"):
        gx = (np.where(use, xs, 0.0) * w).sum(1) / total
        gy = (np.where(use, ys, 0.0) * w).sum(1) / total
    gx[~has], gy[~has] = np.nan, np.nan
    return gx, gy, use.sum(1)


def _drop_outliers(xs: np.ndarray, ys: np.ndarray, use: np.ndarray, radius: float) -> np.ndarray:
    """Step 5: keep the window samples within ``radius`` of the reference, unless the
    reference is the lone outlier; then keep those within it of the newest other sample."""
    rows = np.arange(len(use))

    def near(anchor: np.ndarray) -> np.ndarray:
        dist = np.hypot(xs - xs[rows, anchor][:, None], ys - ys[rows, anchor][:, None])
        return use & (np.where(use, dist, np.inf) <= radius)

    by_reference = near(np.zeros(len(use), dtype=np.int64))
    others = use.copy()
    others[:, 0] = False
    by_other = near(np.argmax(others, axis=1)) & others  # anchor: newest usable non-reference
    lone = ~by_reference[:, 1:].any(1) & (2 * by_other.sum(1) > use.sum(1))
    return np.where(lone[:, None], by_other, by_reference)
