"""CarRacing's HUD: the bottom rows of its frames show speed, steering and wheel indicators
(the action itself), so they are zeroed before any model sees a frame. Numpy only: the
camera that draws them and the simulator's Gymnasium env read it without importing torch.
A dataset's ``hud_rows`` (meta/info.json) says how many rows that is; hood frames have none.
"""

from __future__ import annotations

import numpy as np

HUD_FRACTION = 12 / 96  # CarRacing's bottom rows carry speed / steering indicators


def hud_rows(height: int) -> int:
    """CarRacing's HUD rows at a frame height (12 of 96)."""
    return round(height * HUD_FRACTION)


def mask_hud(frames: np.ndarray, rows: int | None = None) -> np.ndarray:
    """Zero the HUD rows (speed, steering and wheel indicators show the action itself).

    Works on one frame (H, W, C) or a batch (..., H, W, C); returns a copy. ``rows`` is the
    dataset's ``hud_rows`` (0 for hood frames, which have no HUD); by default CarRacing's.
    """
    if frames.ndim < 3:
        raise ValueError(f"expected frames shaped (..., H, W, C), got {frames.shape}")
    out = np.array(frames, copy=True)
    rows = hud_rows(frames.shape[-3]) if rows is None else rows
    if rows:
        out[..., -rows:, :, :] = 0
    return out
